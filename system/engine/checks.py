"""Checks before a run: value conversion to FMI types, the system, a replacement FMU.

Each check raises one error naming the file, component, variable and value concerned.
"""
from __future__ import annotations

import logging
import math
import warnings
from pathlib import Path
from typing import Any

from .description import Connection, System
from .errors import SystemDescriptionError, UsageError
from .fmu import FMUFile, load_fmu, load_system_fmus
from .graph import find_algebraic_loops, loop_text

__all__ = ["convert_value", "check_system", "check_replacement", "assign_value"]

log = logging.getLogger("heactv.system.engine.checks")


#: the FMI Integer range (fmi2Integer is a 32-bit int)
INTEGER_MIN, INTEGER_MAX = -2**31, 2**31 - 1
#: the one Boolean vocabulary (XML Schema's xs:boolean, as in SSP and FMI files): a value
#: given as text (the command line, a .ssv, a sweep SPEC) must be one of these
BOOLEAN_WORDS = {"true": True, "false": False, "1": True, "0": False}


def convert_value(value: Any, var_type: str, where: str) -> Any:
    """``value`` converted to the FMI type ``var_type`` ("Real", "Integer", "Enumeration",
    "Boolean", "String"); text is parsed (a number, or a word of :data:`BOOLEAN_WORDS`).

    Raises
    ------
    SystemDescriptionError
        ``{where}: value ... is not ...`` naming the value as given: not a number, not a whole
        number, outside the FMI Integer range [-2147483648, 2147483647], not a Boolean.
    """
    given = value.strip() if isinstance(value, str) else value
    if var_type == "Real":
        if isinstance(given, str):
            try:
                return float(given)
            except ValueError:
                raise SystemDescriptionError(f"{where}: value {value!r} is not a number (a Real)") from None
        try:
            return float(given)
        except (TypeError, ValueError, OverflowError):
            raise SystemDescriptionError(f"{where}: value {value!r} is not a number (a Real)") from None
    if var_type in ("Integer", "Enumeration"):
        v: Any = None
        if isinstance(given, bool):
            v = int(given)
        elif isinstance(given, int):
            v = given
        elif isinstance(given, str):
            try:
                v = int(given, 10)
            except ValueError:
                try:
                    f = float(given)
                except ValueError:
                    raise SystemDescriptionError(f"{where}: value {value!r} is not a whole number "
                                                 f"(an {var_type})") from None
                v = f
        else:
            try:
                v = float(given)
            except (TypeError, ValueError, OverflowError):
                raise SystemDescriptionError(f"{where}: value {value!r} is not a whole number "
                                             f"(an {var_type})") from None
        if isinstance(v, float):
            if not math.isfinite(v) or v != math.floor(v):
                raise SystemDescriptionError(f"{where}: value {value!r} is not a whole number (an {var_type})")
            v = int(v)
        if not INTEGER_MIN <= v <= INTEGER_MAX:
            raise SystemDescriptionError(f"{where}: value {value!r} is outside the FMI Integer range "
                                         f"[{INTEGER_MIN}, {INTEGER_MAX}] (an {var_type})")
        return v
    if var_type == "Boolean":
        if isinstance(given, str):
            if given in BOOLEAN_WORDS:
                return BOOLEAN_WORDS[given]
        elif isinstance(given, bool):
            return given
        elif isinstance(given, (int, float)) and not isinstance(given, bool) and given in (0, 1):
            return bool(given)
        raise SystemDescriptionError(f"{where}: value {value!r} is not a Boolean (true, false, 1 or 0)")
    return str(value)


def check_system(system: System, fmus: dict[str, FMUFile] | None = None, *,
                 iterate_loops: bool = False, warn: bool = True) -> list[str]:
    """Check the system before running; returns the warnings (also issued with ``warnings``).

    Raises
    ------
    SystemDescriptionError
        Unknown component/variable in a connection or parameter, wrong causality, type or
        unit of a connection, more than one source for an input, an algebraic loop
        (unless ``iterate_loops``), a value that does not convert to its variable's type.
    """
    fmus = fmus if fmus is not None else load_system_fmus(system)
    src = system.source or system.name
    msgs: list[str] = []
    sources: dict[tuple[str, str], Connection] = {}
    for c in system.connections:
        for comp in (c.src_component, c.dst_component):
            if comp not in fmus:
                raise SystemDescriptionError(f"{src}: connection {c}: unknown component {comp!r}")
        sv = fmus[c.src_component].variables.get(c.src_variable)
        dv = fmus[c.dst_component].variables.get(c.dst_variable)
        if sv is None:
            raise SystemDescriptionError(f"{src}: connection {c}: component {c.src_component!r} "
                                         f"has no variable {c.src_variable!r}")
        if dv is None:
            raise SystemDescriptionError(f"{src}: connection {c}: component {c.dst_component!r} "
                                         f"has no variable {c.dst_variable!r}")
        if sv.causality != "output":
            raise SystemDescriptionError(f"{src}: connection {c}: source {c.src} has causality "
                                         f"{sv.causality!r}, must be 'output'")
        if dv.causality != "input":
            raise SystemDescriptionError(f"{src}: connection {c}: target {c.dst} has causality "
                                         f"{dv.causality!r}, must be 'input'")
        if sv.type != dv.type:
            raise SystemDescriptionError(f"{src}: connection {c}: type mismatch {sv.type} -> {dv.type}")
        if sv.unit and dv.unit and sv.unit != dv.unit:
            raise SystemDescriptionError(f"{src}: connection {c}: unit mismatch {sv.unit!r} -> {dv.unit!r}")
        key = (c.dst_component, c.dst_variable)
        if key in sources:
            raise SystemDescriptionError(f"{src}: input {c.dst} has two sources: "
                                         f"{sources[key].src} and {c.src}")
        sources[key] = c
    for cname, comp in system.components.items():
        fmu = fmus[cname]
        if not isinstance(comp.rate, int) or comp.rate < 1:
            raise SystemDescriptionError(f"{src}: component {cname!r}: rate {comp.rate!r} must be a "
                                         f"whole number >= 1")
        for pname, value in comp.parameters.items():
            v = fmu.variables.get(pname)
            if v is None:
                raise SystemDescriptionError(f"{src}: component {cname!r} has no parameter {pname!r}")
            if v.causality not in ("parameter", "input", "calculatedParameter", "local") \
                    or v.causality == "calculatedParameter":
                raise SystemDescriptionError(f"{src}: {cname}.{pname} has causality {v.causality!r}, "
                                             f"cannot be given a value")
            convert_value(value, v.type, f"{src}: {cname}.{pname}")
        for sname, value in comp.start_values.items():
            v = fmu.variables.get(sname)
            if v is None:
                raise SystemDescriptionError(f"{src}: component {cname!r} has no variable {sname!r}")
            convert_value(value, v.type, f"{src}: {cname}.{sname}")
        for inp in fmu.inputs:
            if (cname, inp.name) not in sources and inp.name not in comp.start_values \
                    and inp.name not in comp.parameters:
                msgs.append(f"input {cname}.{inp.name} is not connected and has no value "
                            f"(uses its start value {inp.start!r})")
    loops = find_algebraic_loops(system, fmus)
    if loops and not iterate_loops:
        raise SystemDescriptionError(f"{src}: algebraic loop of direct feedthrough: "
                                     + "; ".join(loop_text(lp) for lp in loops)
                                     + " (break it, or let the experiment iterate loops: iterateLoops=\"true\" in the SSP, --iterate-loops on the command line)")
    if warn:
        for m in msgs:
            warnings.warn(m, stacklevel=3)
            log.warning(m)
    return msgs


def assign_value(system: System, name: str, value: Any, *, where: str = "value") -> None:
    """Set ``component.variable = value`` in ``system``: a parameter, or the start value of an
    input, converted once to the variable's FMI type (:func:`convert_value`).

    Raises
    ------
    UsageError
        Unknown component or variable, a variable that cannot be set (an output, a local,
        a calculated parameter), or a value that does not convert, each named with ``where``.
    """
    from .description import split_name
    comp, var = split_name(name, f"{where} name")
    try:
        c = system.component(comp)
    except UsageError as exc:
        raise UsageError(f"{where} {name}: {exc}") from None
    fmu = load_fmu(c.fmu)
    v = fmu.variables.get(var)
    if v is None:
        raise UsageError(f"{where} {name}: component {comp!r} ({fmu.path.name}) has no variable {var!r}")
    if v.causality not in ("parameter", "input"):
        raise UsageError(f"{where} {name}: {name} has causality {v.causality!r}; only parameters and "
                         f"inputs can be set")
    try:
        value = convert_value(value, v.type, f"{where} {name}")
    except SystemDescriptionError as exc:
        raise UsageError(str(exc)) from None
    if v.causality == "parameter":
        c.parameters[var] = value
    else:
        c.start_values[var] = value


def check_replacement(system: System, comp: str, new_fmu: str | Path) -> None:
    """Put ``new_fmu`` in place of component ``comp``'s FMU, after checking that it offers every
    connected variable of ``comp`` with the same type and causality (and unit when both declare
    one), and every parameter the system sets.

    Raises
    ------
    UsageError
        Naming the component, the file and the variable that does not fit.
    """
    try:
        c = system.component(comp)
    except UsageError as exc:
        raise UsageError(f"--replace {comp}={new_fmu}: {exc}") from None
    p = Path(new_fmu)
    if not p.is_file():
        raise UsageError(f"--replace {comp}: FMU file not found: {p}")
    old, new = load_fmu(c.fmu), load_fmu(p)
    names = []
    for conn in system.connections:
        if conn.src_component == comp:
            names.append(conn.src_variable)
        if conn.dst_component == comp:
            names.append(conn.dst_variable)
    for var in dict.fromkeys(names):
        a, b = old.variables.get(var), new.variables.get(var)
        if b is None:
            raise UsageError(f"--replace {comp}={p}: the new FMU has no variable {var!r} "
                             f"(connected in the system)")
        if a is not None:
            if a.type != b.type:
                raise UsageError(f"--replace {comp}={p}: variable {var!r} is {b.type}, the system "
                                 f"connects a {a.type}")
            if a.causality != b.causality:
                raise UsageError(f"--replace {comp}={p}: variable {var!r} has causality {b.causality!r}, "
                                 f"expected {a.causality!r}")
            if a.unit and b.unit and a.unit != b.unit:
                raise UsageError(f"--replace {comp}={p}: variable {var!r} has unit {b.unit!r}, "
                                 f"expected {a.unit!r}")
    for pname in c.parameters:
        if pname not in new.variables:
            raise UsageError(f"--replace {comp}={p}: the new FMU has no parameter {pname!r} "
                             f"(set by the system)")
    c.fmu = p
