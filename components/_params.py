"""Parameter declarations: every field carries its unit, its source and its valid range.

A subsystem's parameters are a frozen dataclass deriving from :class:`Parameters`;
each field is declared with :func:`param`::

    @dataclass(frozen=True)
    class TerrainParams(Parameters):
        k_p: float = param(59650.0, "N/m3", "P2 Table 1 (Sarawak)", low=0.0, low_open=True,
                           doc="underlying peat stiffness")

Construction validates every field and raises :class:`~heactv.components.errors.ParameterError`
naming the parameter, the value and the valid range.  Nested ``Parameters`` fields
(e.g. terrain patches) are flattened to dotted names (``patch1.k_p``) for FMI.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Iterator, Mapping

from .errors import ParameterError

__all__ = ["param", "Parameters", "ParamInfo"]


def param(default: Any, unit: str, source: str, *, low: float | None = None, high: float | None = None,
          low_open: bool = False, high_open: bool = False, choices: Mapping[int, str] | None = None,
          doc: str = "") -> Any:
    """Declare a parameter field with unit, source and valid range.

    Parameters
    ----------
    default : float, int or bool
        Default value (SI units).
    unit : str
        Unit of the value, e.g. ``"N/m3"``; ``"1"`` for dimensionless.
    source : str
        Where the default comes from: paper equation/table, datasheet, or "assumption: why".
    low, high : float, optional
        Bounds of the valid range; ``None`` means unbounded.
    low_open, high_open : bool
        Whether the bound itself is excluded.
    choices : mapping, optional
        For integer selectors: the allowed values and their meaning.
    doc : str
        One-line description.
    """
    meta = dict(unit=unit, source=source, low=low, high=high, low_open=low_open,
                high_open=high_open, choices=dict(choices) if choices else None, doc=doc)
    if isinstance(default, Parameters):
        return dataclasses.field(default_factory=lambda: default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@dataclass(frozen=True)
class ParamInfo:
    """What is known about one (flattened) parameter."""
    name: str
    default: Any
    unit: str
    source: str
    doc: str
    valid: str
    kind: type  # float, int or bool

    def description(self) -> str:
        """Text for an FMI variable description: meaning, unit, source and range."""
        return f"{self.doc} [{self.unit}]; valid {self.valid}; source: {self.source}"


def _range_text(meta: Mapping[str, Any], unit: str) -> str:
    if meta.get("choices"):
        return "one of " + ", ".join(f"{k} ({v})" for k, v in meta["choices"].items())
    low, high = meta.get("low"), meta.get("high")
    left = "(-inf" if low is None else ("(" if meta.get("low_open") else "[") + f"{low:g}"
    right = "inf)" if high is None else f"{high:g}" + (")" if meta.get("high_open") else "]")
    suffix = "" if unit in ("1", "") else f" {unit}"
    return f"{left}, {right}{suffix}"


def _check(owner: str, name: str, value: Any, meta: Mapping[str, Any], kind: type) -> None:
    full = f"{owner}.{name}"
    valid = _range_text(meta, meta["unit"])
    if kind is bool:
        if not isinstance(value, (bool, int)) or value not in (0, 1, True, False):
            raise ParameterError(full, value, "true or false")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(full, value, f"a number in {valid}")
    if kind is int and float(value) != int(value):
        raise ParameterError(full, value, f"an integer in {valid}")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(full, value, f"a finite number in {valid}")
    choices = meta.get("choices")
    if choices and int(v) not in choices:
        raise ParameterError(full, value, valid)
    low, high = meta.get("low"), meta.get("high")
    if low is not None and (v < low or (meta.get("low_open") and v == low)):
        raise ParameterError(full, value, valid)
    if high is not None and (v > high or (meta.get("high_open") and v == high)):
        raise ParameterError(full, value, valid)


@dataclass(frozen=True)
class Parameters:
    """Base of every subsystem's frozen parameter dataclass (validates on construction)."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Parameters):
                continue  # validated by its own __post_init__
            kind = type(f.default) if f.default is not dataclasses.MISSING else float
            if kind not in (bool, int, float):
                kind = float
            if kind is float and isinstance(value, int) and not isinstance(value, bool):
                object.__setattr__(self, f.name, float(value))
                value = float(value)
            _check(owner, f.name, value, f.metadata, kind)
        self.validate()

    def validate(self) -> None:
        """Cross-field checks; override and raise ParameterError. Default: none."""

    # -- introspection ---------------------------------------------------------------
    @classmethod
    def info(cls) -> list[ParamInfo]:
        """Flattened description of every parameter (dotted names for nested groups)."""
        return list(_iter_info(cls, cls(), ""))

    def flatten(self) -> dict[str, Any]:
        """Flattened ``{dotted name: value}`` of this parameter set."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Parameters):
                for k, v in value.flatten().items():
                    out[f"{f.name}.{k}"] = v
            else:
                out[f.name] = value
        return out

    @classmethod
    def from_flat(cls, values: Mapping[str, Any]):
        """Build (and validate) from a flattened mapping; missing names keep their defaults.

        Raises
        ------
        ParameterError
            For an unknown name or an invalid value.
        """
        known = {i.name for i in cls.info()}
        for name in values:
            if name not in known:
                raise ParameterError(f"{cls.__name__}.{name}", values[name],
                                     "a known parameter name (unknown parameter)")
        return _build(cls, dict(values), "")

    def replace(self, **changes: Any):
        """A validated copy with some fields changed (dotted names allowed)."""
        flat = self.flatten()
        flat.update(changes)
        return type(self).from_flat(flat)


def _iter_info(cls: type, instance: Parameters, prefix: str) -> Iterator[ParamInfo]:
    for f in dataclasses.fields(cls):
        value = getattr(instance, f.name)
        if isinstance(value, Parameters):
            yield from _iter_info(type(value), value, f"{prefix}{f.name}.")
            continue
        kind = type(f.default) if f.default is not dataclasses.MISSING else float
        if kind not in (bool, int, float):
            kind = float
        yield ParamInfo(name=prefix + f.name, default=value, unit=f.metadata.get("unit", "1"),
                        source=f.metadata.get("source", ""), doc=f.metadata.get("doc", ""),
                        valid=_range_text(f.metadata, f.metadata.get("unit", "1")), kind=kind)


def _build(cls: type, values: dict[str, Any], prefix: str):
    kwargs: dict[str, Any] = {}
    default = cls()
    for f in dataclasses.fields(cls):
        sub = getattr(default, f.name)
        if isinstance(sub, Parameters):
            sub_values = {k[len(f.name) + 1:]: v for k, v in values.items() if k.startswith(f.name + ".")}
            kwargs[f.name] = _build(type(sub), {**sub.flatten(), **sub_values}, prefix + f.name + ".")
        elif f.name in values:
            kwargs[f.name] = values[f.name]
    try:
        return cls(**kwargs)
    except ParameterError as exc:
        if prefix and not exc.parameter.startswith(prefix):
            # name the nested parameter by its full dotted path
            raise ParameterError(prefix + exc.parameter.split(".", 1)[-1], exc.value, exc.valid) from None
        raise
