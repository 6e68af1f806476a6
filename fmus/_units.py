"""FMI 2.0 unit definitions for the unit strings heactv uses.

A unit string is a product/quotient of known symbols with integer powers, e.g.
``"N.s/m"``, ``"kg/m3"``, ``"m/s2"``.  :func:`base_units` returns the SI base
exponents and factor needed for an FMI ``<BaseUnit>`` element.
"""
from __future__ import annotations

import math
import re

from ..components.errors import HeactvError

__all__ = ["base_units", "BASE_NAMES"]

BASE_NAMES = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

# symbol -> (exponents over BASE_NAMES, factor to SI)
_SYMBOLS: dict[str, tuple[tuple[int, ...], float]] = {
    "kg": ((1, 0, 0, 0, 0, 0, 0, 0), 1.0),
    "g": ((1, 0, 0, 0, 0, 0, 0, 0), 1e-3),
    "m": ((0, 1, 0, 0, 0, 0, 0, 0), 1.0),
    "mm": ((0, 1, 0, 0, 0, 0, 0, 0), 1e-3),
    "km": ((0, 1, 0, 0, 0, 0, 0, 0), 1e3),
    "s": ((0, 0, 1, 0, 0, 0, 0, 0), 1.0),
    "h": ((0, 0, 1, 0, 0, 0, 0, 0), 3600.0),
    "A": ((0, 0, 0, 1, 0, 0, 0, 0), 1.0),
    "K": ((0, 0, 0, 0, 1, 0, 0, 0), 1.0),
    "rad": ((0, 0, 0, 0, 0, 0, 0, 1), 1.0),
    "deg": ((0, 0, 0, 0, 0, 0, 0, 1), math.pi / 180.0),
    "N": ((1, 1, -2, 0, 0, 0, 0, 0), 1.0),
    "Pa": ((1, -1, -2, 0, 0, 0, 0, 0), 1.0),
    "J": ((1, 2, -2, 0, 0, 0, 0, 0), 1.0),
    "W": ((1, 2, -3, 0, 0, 0, 0, 0), 1.0),
    "Wh": ((1, 2, -2, 0, 0, 0, 0, 0), 3600.0),
    "V": ((1, 2, -3, -1, 0, 0, 0, 0), 1.0),
    "Ohm": ((1, 2, -3, -2, 0, 0, 0, 0), 1.0),
    "F": ((-1, -2, 4, 2, 0, 0, 0, 0), 1.0),
    "C": ((0, 0, 1, 1, 0, 0, 0, 0), 1.0),
    "Ah": ((0, 0, 1, 1, 0, 0, 0, 0), 3600.0),
    "Hz": ((0, 0, -1, 0, 0, 0, 0, 0), 1.0),
    "1": ((0, 0, 0, 0, 0, 0, 0, 0), 1.0),
    "%": ((0, 0, 0, 0, 0, 0, 0, 0), 0.01),
}

_TOKEN = re.compile(r"([A-Za-z%]+|1)(-?\d+)?$")


def base_units(unit: str) -> tuple[dict[str, int], float]:
    """SI base exponents (non-zero only) and factor of a unit string.

    Raises
    ------
    HeactvError
        For a symbol this table does not know.
    """
    exps = [0] * len(BASE_NAMES)
    factor = 1.0
    num, _, den = unit.partition("/")
    for part, sign in ((num, 1), (den, -1)):
        if not part:
            continue
        for tok in part.split("."):
            m = _TOKEN.match(tok)
            if not m or m.group(1) not in _SYMBOLS:
                raise HeactvError(f"unknown unit symbol {tok!r} in unit {unit!r}")
            e, f = _SYMBOLS[m.group(1)]
            p = int(m.group(2) or 1) * sign
            exps = [a + p * b for a, b in zip(exps, e)]
            factor *= f ** p
    return {n: e for n, e in zip(BASE_NAMES, exps) if e}, factor
