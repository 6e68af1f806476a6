"""SSP 1.0 system descriptions: read (with XSD validation) and write.

Reading (:func:`read_ssp`): a ``.ssp`` zip, its unpacked folder, or a ``.ssd`` file.
``SystemStructure.ssd`` is validated against the SSP 1.0 XSDs that fmpy ships
(``fmpy/ssp/schema``) with lxml; FMUs are resolved inside the archive (zip slip is
refused); parameter values come from ``ssd:ParameterBindings`` on the components
(a ``.ssv`` file or inline ``ssv:ParameterValues``) and, with dotted names
``component.parameter``, on the system.  Every problem raises
:class:`~heactv.system.engine.errors.SystemDescriptionError` naming the file and element.

Writing (:func:`export_ssp`): our dialect, which libcosim and ecos load (see docs/ssp.md):
``ssd:``/``ssc:``/``ssv:`` prefixes, ``version="1.0"``, every component's
``ssd:Connectors`` lists its connected variables (and bound parameters) with ``kind``,
parameter values bound on the component with one ``.ssv`` per component, and
``DefaultExperiment`` start/stop.  The base step and stop condition travel in an
annotation of type ``org.heactv.experiment``.
"""
from __future__ import annotations

import os
import posixpath
import threading
import urllib.parse
import zipfile
from pathlib import Path
from typing import Any

from .description import ALGORITHMS, EXTRAPOLATIONS, OUTPUT_SAMPLINGS, Component, Connection, System
from .errors import FMUFileError, SystemDescriptionError

__all__ = ["read_ssp", "export_ssp", "SSD_NAME", "NS"]

SSD_NAME = "SystemStructure.ssd"
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
}
HEACTV_NS = "https://heactv.example.org/ssp-annotations"
ANNOTATION_TYPE = "org.heactv.experiment"

_SCHEMAS: dict[str, Any] = {}
_LOCK = threading.Lock()


def _schema(name: str):
    from lxml import etree
    import fmpy
    with _LOCK:
        if name not in _SCHEMAS:
            path = Path(fmpy.__file__).parent / "ssp" / "schema" / name
            _SCHEMAS[name] = etree.XMLSchema(etree.parse(str(path)))
        return _SCHEMAS[name]


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _parse(path: Path, schema: str, what: str, display: str | None = None):
    from lxml import etree
    shown = display or str(path)
    try:
        tree = etree.parse(str(path))
    except etree.XMLSyntaxError as exc:
        raise SystemDescriptionError(f"{shown}: malformed XML ({what}): {exc}") from None
    except OSError as exc:
        raise SystemDescriptionError(f"{shown}: cannot read {what}: {exc}") from None
    xsd = _schema(schema)
    if not xsd.validate(tree):
        err = xsd.error_log.filter_from_errors()[0] if xsd.error_log.filter_from_errors() else xsd.error_log.last_error
        raise SystemDescriptionError(f"{shown}:{err.line}: {what} does not conform to the SSP 1.0 schema: "
                                     f"{err.message}")
    return tree


def _source_uri(member: str) -> str:
    """The ``source`` attribute (a URI reference, SSP 1.0) of the archive member ``member``:
    percent-encoded, so a ``%`` or a space in a file name survives a reader that decodes."""
    return urllib.parse.quote(member, safe="/")


def _source_member(src: str | None) -> str | None:
    """The archive member a ``source`` attribute names (as :func:`_inside` resolves it against
    the archive's top folder), or None for a URL, an absolute path or one outside."""
    if not src:
        return None
    src = urllib.parse.unquote(src)
    if src.startswith("file:"):
        src = src[5:].lstrip("/") if src.startswith("file:///") is False else src[7:]
    if "://" in src or src.startswith(("/", "\\")):
        return None
    n = posixpath.normpath(src)
    return None if n in (".", "..") or n.startswith("../") else n


def _referenced_members(ssd: Path, names: set[str]) -> list[str]:
    """The members of the archive that ``SystemStructure.ssd`` references: every ``source``
    attribute (FMUs, .ssv, .ssm, .ssb files).  A malformed SSD references nothing (the
    reader reports it)."""
    from lxml import etree
    try:
        tree = etree.parse(str(ssd), etree.XMLParser(resolve_entities=False, no_network=True))
    except (etree.XMLSyntaxError, OSError):
        return []
    out = []
    for el in tree.iter():
        if not isinstance(el.tag, str):
            continue
        n = _source_member(el.get("source"))
        if n is not None and n in names and n != SSD_NAME and n not in out:
            out.append(n)
    return out


def _fill(a, folder: Path) -> None:
    """Extract ``SystemStructure.ssd`` and the members it references into ``folder``."""
    path = a.path
    if SSD_NAME not in a.members:
        first = min((i.header_offset for i in a.infos), default=0)
        if first > 0:
            # the zip directory found at the end starts `first` bytes in: the file ends
            # with a zip of its own (a stored FMU), i.e. the SSP was cut off after it
            raise SystemDescriptionError(
                f"{path}: not an SSP archive: the file is truncated or corrupt (its last zip "
                f"directory belongs to an archive starting at byte {first}, e.g. a member FMU, "
                f"and lists no {SSD_NAME})")
        raise SystemDescriptionError(f"{path}: the archive has no {SSD_NAME}")
    a.extract(folder, [SSD_NAME])
    a.extract(folder, _referenced_members(folder / SSD_NAME, set(a.names)))


def _unpack(path: Path) -> Path:
    """The folder holding what the SSP archive ``path`` uses (``SystemStructure.ssd`` and the
    files it references; nothing else), unpacked once per content into the cache
    (``~/.cache/heactv/ssp/<sha256>/``) within the archive limits (:mod:`.archive`)."""
    from . import archive
    return archive.extract_cached(path, section="ssp", fill=_fill, check=lambda d: None,
                                  error=SystemDescriptionError, kind="an SSP archive")[1]


_SSV_TYPES = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String",
              "Enumeration": "Enumeration"}


def _ssv_parameters(pset_el, where: str) -> dict[str, tuple[str, Any]]:
    """``{name: (type, value)}`` from an ``ssv:ParameterSet`` element."""
    out: dict[str, tuple[str, Any]] = {}
    params = pset_el.find(_q("ssv", "Parameters"))
    if params is None:
        return out
    for p in params.findall(_q("ssv", "Parameter")):
        name = p.get("name")
        for child in p:
            if not isinstance(child.tag, str):
                continue
            tag = child.tag.split("}")[-1]
            if tag in _SSV_TYPES:
                raw = child.get("value")
                try:
                    if tag == "Real":
                        val: Any = float(raw)
                    elif tag == "Integer":
                        val = int(raw)
                    elif tag == "Boolean":
                        if raw not in ("true", "false", "1", "0"):
                            raise ValueError
                        val = raw in ("true", "1")
                    else:
                        val = raw
                except (TypeError, ValueError):
                    raise SystemDescriptionError(f"{where}:{child.sourceline}: parameter {name!r}: "
                                                 f"{raw!r} is not a valid {tag}") from None
                out[name] = (tag, val)
                break
    return out


def _bindings(el, base: Path, root: Path, where: str) -> list[tuple[str, dict[str, tuple[str, Any]], int]]:
    """Parameter sets bound on an element: list of (prefix, {name: (type, value)}, line)."""
    out = []
    pb = el.find(_q("ssd", "ParameterBindings"))
    if pb is None:
        return out
    for b in pb.findall(_q("ssd", "ParameterBinding")):
        prefix = b.get("prefix", "")
        src = b.get("source")
        if src:
            p = _inside(base, src, root, where, b.sourceline, "parameter set")
            shown = where.split("!")[0] + "!" + p.relative_to(root.resolve()).as_posix() \
                if "!" in where else str(p)
            tree = _parse(p, "SystemStructureParameterValues.xsd", "parameter values (.ssv)", shown)
            out.append((prefix, _ssv_parameters(tree.getroot(), shown), b.sourceline))
        else:
            pv = b.find(_q("ssd", "ParameterValues"))
            if pv is not None:
                ps = pv.find(_q("ssv", "ParameterSet"))
                if ps is not None:
                    out.append((prefix, _ssv_parameters(ps, where), b.sourceline))
    return out


def _inside(base: Path, src: str, root: Path, where: str, line: int | None, what: str) -> Path:
    src = urllib.parse.unquote(src)  # a URI reference (SSP 1.0): "%20" is a space, "%25" a "%"
    if src.startswith("file:"):
        src = src[5:].lstrip("/") if src.startswith("file:///") is False else src[7:]
    if "://" in src:
        raise SystemDescriptionError(f"{where}:{line}: {what} source {src!r}: only relative paths are supported")
    p = (base / src).resolve()
    r = root.resolve()
    if r not in p.parents and p != r:
        raise SystemDescriptionError(f"{where}:{line}: {what} source {src!r} points outside the SSP")
    if not p.is_file():
        raise SystemDescriptionError(f"{where}:{line}: {what} {src!r} not found in the SSP")
    return p


def read_ssp(path: str | os.PathLike, *, check_fmus: bool = True) -> System:
    """Read an SSP 1.0 system (``.ssp`` zip, unpacked folder, or ``.ssd``).

    With ``check_fmus`` (default) every FMU is opened to check the connections and the
    parameter names/types against its variables.
    """
    p = Path(path)
    if not p.exists():
        raise SystemDescriptionError(f"{p}: no such file or folder")
    if p.is_dir():
        root = p
        ssd = p / SSD_NAME
        if not ssd.is_file():
            raise SystemDescriptionError(f"{p}: folder has no {SSD_NAME}")
    elif p.suffix.lower() == ".ssd":
        root, ssd = p.parent, p
    else:
        root = _unpack(p)
        ssd = root / SSD_NAME
    where = str(p) if p.suffix.lower() == ".ssd" else f"{p}!{SSD_NAME}"
    tree = _parse(ssd, "SystemStructureDescription.xsd", "system structure", where)
    top = tree.getroot()
    sysel = top.find(_q("ssd", "System"))
    system = System(name=top.get("name") or sysel.get("name"), source=str(p))
    de = top.find(_q("ssd", "DefaultExperiment"))
    if de is not None:
        if de.get("startTime") is not None:
            system.experiment.start_time = float(de.get("startTime"))
        if de.get("stopTime") is not None:
            system.experiment.stop_time = float(de.get("stopTime"))
    for ann in top.iter(_q("ssc", "Annotation")):
        if ann.get("type") == ANNOTATION_TYPE:
            for e in ann:
                if isinstance(e.tag, str) and e.tag.endswith("Experiment"):
                    _read_experiment_annotation(system, e, where)
    _check_experiment(system, where)
    elements = sysel.find(_q("ssd", "Elements"))
    comp_lines: dict[str, int] = {}
    if elements is not None:
        for el in elements:
            if not isinstance(el.tag, str):
                continue
            tag = el.tag.split("}")[-1]
            if tag == "System":
                raise SystemDescriptionError(f"{where}:{el.sourceline}: nested systems are not supported")
            if tag != "Component":
                continue
            name = el.get("name")
            if name in system.components:
                raise SystemDescriptionError(f"{where}:{el.sourceline}: duplicate component name {name!r} "
                                             f"(first at line {comp_lines[name]})")
            ctype = el.get("type", "application/x-fmu-sharedlibrary")
            if ctype != "application/x-fmu-sharedlibrary":
                raise SystemDescriptionError(f"{where}:{el.sourceline}: component {name!r}: type {ctype!r} "
                                             f"is not supported (FMUs only)")
            fmu = _inside(ssd.parent, el.get("source"), root, where, el.sourceline, f"component {name!r}: FMU")
            comp = Component(name, fmu)
            cons = el.find(_q("ssd", "Connectors"))
            for ce in (cons.findall(_q("ssd", "Connector")) if cons is not None else []):
                ctype = next((ch.tag.split("}")[-1] for ch in ce if isinstance(ch.tag, str)
                              and ch.tag.split("}")[-1] in _SSV_TYPES), None)
                comp.__dict__.setdefault("_connectors", {})[ce.get("name")] = (
                    ce.get("kind"), ctype, ce.sourceline)
            for prefix, values, line in _bindings(el, ssd.parent, root, where):
                for pname, (ptype, val) in values.items():
                    if prefix and pname.startswith(prefix):
                        pname = pname[len(prefix):]
                    comp.parameters[pname] = val
                    comp.__dict__.setdefault("_ssv_types", {})[pname] = (ptype, line)
            comp_lines[name] = el.sourceline
            system.components[name] = comp
    # system-level bindings with component.parameter names (libcosim/ecos ignore these)
    for prefix, values, line in _bindings(sysel, ssd.parent, root, where):
        for pname, (ptype, val) in values.items():
            full = pname[len(prefix):] if prefix and pname.startswith(prefix) else pname
            cname, dot, var = full.partition(".")
            if not dot or cname not in system.components:
                raise SystemDescriptionError(f"{where}:{line}: system parameter {pname!r} does not name "
                                             f"a component.parameter")
            system.components[cname].parameters[var] = val
            system.components[cname].__dict__.setdefault("_ssv_types", {})[var] = (ptype, line)
    conns = sysel.find(_q("ssd", "Connections"))
    if conns is not None:
        for c in conns.findall(_q("ssd", "Connection")):
            a, b = c.get("startElement"), c.get("endElement")
            text = f"{a}.{c.get('startConnector')} -> {b}.{c.get('endConnector')}"
            for e in (a, b):
                if e is None:
                    raise SystemDescriptionError(f"{where}:{c.sourceline}: connection {text}: connections to "
                                                 f"system connectors are not supported")
                if e not in system.components:
                    raise SystemDescriptionError(f"{where}:{c.sourceline}: connection {text}: unknown "
                                                 f"component {e!r}")
            conn = Connection(a, c.get("startConnector"), b, c.get("endConnector"))
            conn_line = c.sourceline
            system.connections.append(conn)
            system.metadata.setdefault("_conn_lines", {})[conn] = conn_line
    if check_fmus:
        _check_against_fmus(system, where)
    return system


#: the heactv experiment annotation: attribute -> (Experiment field, parser); docs/ssp.md
def _annotation_number(text: str) -> float:
    import math
    v = float(text)
    if not math.isfinite(v):
        raise ValueError
    return v


def _annotation_choice(choices):
    def parse(text: str) -> str:
        if text not in choices:
            raise ValueError
        return text
    parse.choices = choices
    return parse


def _annotation_bool(text: str) -> bool:
    if text not in ("true", "false"):
        raise ValueError
    return text == "true"


_EXPERIMENT_ATTRIBUTES = {
    "step": ("step", _annotation_number, "a finite number"),
    "stopCondition": ("stop_condition", str, "text"),
    "iterateLoops": ("iterate_loops", _annotation_bool, "true or false"),
    "algorithm": ("algorithm", _annotation_choice(ALGORITHMS), " or ".join(ALGORITHMS)),
    "outputSampling": ("output_sampling", _annotation_choice(OUTPUT_SAMPLINGS), " or ".join(OUTPUT_SAMPLINGS)),
    "tolerance": ("tolerance", _annotation_number, "a finite number"),
    "extrapolation": ("extrapolation", _annotation_choice(EXTRAPOLATIONS), " or ".join(EXTRAPOLATIONS)),
}


def _read_experiment_annotation(system: System, e, where: str) -> None:
    """The ``<heactv:Experiment>`` attributes into ``system.experiment``, each checked, with the
    file and line of a bad one."""
    changes = {}
    for attr, text in e.attrib.items():
        attr = attr.split("}")[-1]
        spec = _EXPERIMENT_ATTRIBUTES.get(attr)
        if spec is None:
            raise SystemDescriptionError(f"{where}:{e.sourceline}: experiment annotation: unknown attribute "
                                         f"{attr!r} (known: {', '.join(_EXPERIMENT_ATTRIBUTES)})")
        field_name, parse, expected = spec
        try:
            changes[field_name] = parse(text.strip())
        except ValueError:
            raise SystemDescriptionError(f"{where}:{e.sourceline}: experiment annotation: {attr}={text!r} "
                                         f"is not {expected}") from None
    system.experiment = system.experiment.replace(**changes)
    if "iterate_loops" in changes:  # replace() skips only None; False is a value
        system.experiment.iterate_loops = changes["iterate_loops"]


def _check_experiment(system: System, where: str) -> None:
    """DefaultExperiment and the heactv annotation: stop > start, step > 0 dividing the
    run, a stop condition of the form ``component.variable OP value``."""
    import math
    from .errors import UsageError
    from .master import StopCondition
    start, stop, step = system.experiment.start_time, system.experiment.stop_time, system.experiment.step
    if not (math.isfinite(start) and math.isfinite(stop) and stop > start):
        raise SystemDescriptionError(f"{where}: DefaultExperiment: stop time {stop!r} must be greater "
                                     f"than start time {start!r}")
    if step is not None:
        if not (math.isfinite(step) and step > 0):
            raise SystemDescriptionError(f"{where}: experiment annotation: step size must be > 0, "
                                         f"got {step!r}")
        try:
            system.experiment.check(f"{where}: experiment annotation")
        except UsageError as exc:
            raise SystemDescriptionError(str(exc)) from None
        n = (stop - start) / step
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise SystemDescriptionError(f"{where}: experiment annotation: stop - start = "
                                         f"{stop - start!r} s is not a whole multiple of the step {step!r} s")
    cond = system.experiment.stop_condition
    if cond is not None:
        try:
            StopCondition.parse(cond)
        except UsageError as exc:
            raise SystemDescriptionError(f"{where}: experiment annotation: {exc}") from None


def _check_against_fmus(system: System, where: str) -> None:
    from .fmu import load_system_fmus
    try:
        fmus = load_system_fmus(system)
    except FMUFileError as exc:   # "component 'name': ..."
        raise SystemDescriptionError(f"{where}: {exc}") from None
    lines = system.metadata.get("_conn_lines", {})
    for c in system.connections:
        for comp, var in ((c.src_component, c.src_variable), (c.dst_component, c.dst_variable)):
            if var not in fmus[comp].variables:
                raise SystemDescriptionError(f"{where}:{lines.get(c)}: connection {c}: component {comp!r} "
                                             f"({fmus[comp].path.name}) has no variable {var!r}")
    for name, comp in system.components.items():
        for cname, (kind, ctype, line) in comp.__dict__.get("_connectors", {}).items():
            v = fmus[name].variables.get(cname)
            if v is None:
                raise SystemDescriptionError(f"{where}:{line}: component {name!r}: connector {cname!r}: "
                                             f"the FMU ({fmus[name].path.name}) has no such variable")
            if ctype is not None and ctype != v.type and not (ctype == "Integer" and v.type == "Enumeration"):
                raise SystemDescriptionError(f"{where}:{line}: component {name!r}: connector {cname!r} "
                                             f"is declared {ctype}, the FMU's variable is {v.type} "
                                             f"(type mismatch)")
            if kind in ("input", "output") and v.causality in ("input", "output") and kind != v.causality:
                raise SystemDescriptionError(f"{where}:{line}: component {name!r}: connector {cname!r} "
                                             f"has kind {kind!r}, the FMU's variable has causality "
                                             f"{v.causality!r}")
    for name, comp in system.components.items():
        types = comp.__dict__.get("_ssv_types", {})
        for pname, value in comp.parameters.items():
            v = fmus[name].variables.get(pname)
            ptype, line = types.get(pname, (None, None))
            if v is None:
                raise SystemDescriptionError(f"{where}:{line}: component {name!r}: unknown parameter {pname!r}")
            if ptype is not None and ptype != v.type and not (ptype == "Integer" and v.type == "Real"):
                raise SystemDescriptionError(f"{where}:{line}: component {name!r}: parameter {pname!r} is "
                                             f"{v.type} in the FMU, the parameter set gives a {ptype} "
                                             f"({value!r})")


# ----------------------------------------------------------------------------------------
# writing
# ----------------------------------------------------------------------------------------
def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _ssv(name: str, values: dict[str, tuple[str, Any]]):
    from lxml import etree
    E = etree.Element
    ps = E(_q("ssv", "ParameterSet"), nsmap={"ssv": NS["ssv"], "ssc": NS["ssc"]}, version="1.0", name=name)
    params = etree.SubElement(ps, _q("ssv", "Parameters"))
    for pname, (ptype, val) in values.items():
        p = etree.SubElement(params, _q("ssv", "Parameter"), name=pname)
        etree.SubElement(p, _q("ssv", ptype), value=_fmt(val))
    return ps


def export_ssp(system: System, path: str | os.PathLike, *, osp: bool = False,
               inline_parameters: bool = False, parameter_set: str = "default") -> Path:
    """Write ``system`` as an SSP 1.0 archive (``.ssp`` zip) at ``path``.

    FMUs are copied into ``resources/`` (one copy per distinct FMU file), parameters
    bound on each component (``resources/<component>.ssv``, or inline with
    ``inline_parameters=True``).  Every component's parameter set has the same name
    ``parameter_set`` (ecos applies only the parameter sets of the name given to
    ``init(parameter_set=...)``; libcosim applies the first set).  With ``osp=True`` an ``OspSystemStructure.xml``
    (libcosim's own format) is written beside the archive as well.
    """
    from lxml import etree
    from .checks import convert_value
    from .fmu import load_fmu

    out = Path(path)
    fmus = {n: load_fmu(c.fmu) for n, c in system.components.items()}
    # resource names of the FMUs
    res_names: dict[Path, str] = {}
    used: set[str] = set()
    for c in system.components.values():
        fp = Path(c.fmu).resolve()
        if fp in res_names:
            continue
        base, i = fp.name, 1
        while base in used:
            base = f"{fp.stem}_{i}{fp.suffix}"
            i += 1
        used.add(base)
        res_names[fp] = base

    nsmap = {"ssd": NS["ssd"], "ssc": NS["ssc"], "ssv": NS["ssv"]}
    top = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=nsmap, version="1.0", name=system.name)
    sysel = etree.SubElement(top, _q("ssd", "System"), name=system.name)
    elements = etree.SubElement(sysel, _q("ssd", "Elements"))
    connected: dict[str, list[str]] = {n: [] for n in system.components}
    for c in system.connections:
        for comp, var in ((c.src_component, c.src_variable), (c.dst_component, c.dst_variable)):
            if var not in connected.setdefault(comp, []):
                connected[comp].append(var)
    units_used: dict[str, Any] = {}
    ssv_files: dict[str, bytes] = {}
    for name, comp in system.components.items():
        fmu = fmus[name]
        el = etree.SubElement(elements, _q("ssd", "Component"), name=name,
                              type="application/x-fmu-sharedlibrary",
                              source=_source_uri(f"resources/{res_names[Path(comp.fmu).resolve()]}"))
        conn_vars = list(connected.get(name, []))
        for pname in comp.parameters:
            if pname not in conn_vars:
                conn_vars.append(pname)
        if conn_vars:
            cons = etree.SubElement(el, _q("ssd", "Connectors"))
            for var in conn_vars:
                v = fmu.variables.get(var)
                if v is None:
                    raise SystemDescriptionError(f"component {name!r} ({fmu.path.name}) has no variable {var!r}")
                kind = v.causality if v.causality in ("input", "output", "parameter",
                                                       "calculatedParameter") else "parameter"
                ce = etree.SubElement(cons, _q("ssd", "Connector"), name=var, kind=kind)
                typ = v.type if v.type in ("Real", "Integer", "Boolean", "String") else "Integer"
                te = etree.SubElement(ce, _q("ssc", typ))
                if typ == "Real" and v.unit:
                    te.set("unit", v.unit)
                    units_used.setdefault(v.unit, fmu)
        if comp.parameters:
            values = {}
            for pname, val in comp.parameters.items():
                v = fmu.variables[pname]
                val = convert_value(val, v.type, f"{name}.{pname}")
                values[pname] = ("Integer" if v.type == "Enumeration" else v.type, val)
            pb = etree.SubElement(el, _q("ssd", "ParameterBindings"))
            if inline_parameters:
                b = etree.SubElement(pb, _q("ssd", "ParameterBinding"))
                pv = etree.SubElement(b, _q("ssd", "ParameterValues"))
                pv.append(_ssv(parameter_set, values))
            else:
                etree.SubElement(pb, _q("ssd", "ParameterBinding"), source=_source_uri(f"resources/{name}.ssv"))
                ssv_files[f"resources/{name}.ssv"] = etree.tostring(
                    _ssv(parameter_set, values), xml_declaration=True, encoding="UTF-8", pretty_print=True)
    if system.connections:
        conns = etree.SubElement(sysel, _q("ssd", "Connections"))
        for c in system.connections:
            etree.SubElement(conns, _q("ssd", "Connection"), startElement=c.src_component,
                             startConnector=c.src_variable, endElement=c.dst_component,
                             endConnector=c.dst_variable)
    if units_used:
        units = etree.SubElement(top, _q("ssd", "Units"))
        for uname, fmu in sorted(units_used.items()):
            ue = etree.SubElement(units, _q("ssc", "Unit"), name=uname)
            attrs = {}
            for ud in getattr(fmu.model_description, "unitDefinitions", []) or []:
                if ud.name == uname and ud.baseUnit is not None:
                    bu = ud.baseUnit
                    for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
                        val = getattr(bu, k, 0)
                        if val:
                            attrs[k] = str(val)
                    if getattr(bu, "factor", 1.0) not in (1.0, None):
                        attrs["factor"] = repr(float(bu.factor))
                    if getattr(bu, "offset", 0.0) not in (0.0, None):
                        attrs["offset"] = repr(float(bu.offset))
            etree.SubElement(ue, _q("ssc", "BaseUnit"), **attrs)
    etree.SubElement(top, _q("ssd", "DefaultExperiment"), startTime=repr(float(system.experiment.start_time)),
                     stopTime=repr(float(system.experiment.stop_time)))
    # the whole experiment, so that `heactv run exported.ssp` runs what the exporter ran
    ex = system.experiment
    anns = etree.SubElement(top, _q("ssd", "Annotations"))
    ann = etree.SubElement(anns, _q("ssc", "Annotation"), type=ANNOTATION_TYPE)
    exp = etree.SubElement(ann, f"{{{HEACTV_NS}}}Experiment", nsmap={"heactv": HEACTV_NS})
    if ex.step:
        exp.set("step", repr(float(ex.step)))
    exp.set("algorithm", ex.algorithm)
    exp.set("outputSampling", ex.output_sampling)
    if ex.stop_condition:
        exp.set("stopCondition", str(ex.stop_condition))
    exp.set("iterateLoops", "true" if ex.iterate_loops else "false")
    if ex.tolerance is not None:
        exp.set("tolerance", repr(float(ex.tolerance)))
    if ex.extrapolation != "none":   # written only when on: the default files stay as they were
        exp.set("extrapolation", ex.extrapolation)
    ssd_bytes = etree.tostring(top, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    # validate what we write
    xsd = _schema("SystemStructureDescription.xsd")
    if not xsd.validate(etree.fromstring(ssd_bytes).getroottree()):
        raise SystemDescriptionError(f"internal: the SSD written for {out} does not validate: "
                                     f"{xsd.error_log.last_error}")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(SSD_NAME, ssd_bytes)
        for fp, rname in res_names.items():
            z.write(fp, f"resources/{rname}")
        for arc, data in ssv_files.items():
            z.writestr(arc, data)
    os.replace(tmp, out)
    if osp:
        write_osp_config(system, out.with_name("OspSystemStructure.xml"), res_names)
    return out


def write_osp_config(system: System, path: Path, res_names: dict[Path, str] | None = None) -> Path:
    """libcosim's own ``OspSystemStructure.xml`` (FMU paths relative to it, absolute if needed)."""
    from lxml import etree
    from .fmu import load_fmu
    ns = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
    root = etree.Element(f"{{{ns}}}OspSystemStructure", nsmap={None: ns}, version="0.1")
    etree.SubElement(root, f"{{{ns}}}StartTime").text = repr(float(system.experiment.start_time))
    if system.experiment.step:
        etree.SubElement(root, f"{{{ns}}}BaseStepSize").text = repr(float(system.experiment.step))
    etree.SubElement(root, f"{{{ns}}}Algorithm").text = "fixedStep"
    sims = etree.SubElement(root, f"{{{ns}}}Simulators")
    for name, comp in system.components.items():
        fmu = load_fmu(comp.fmu)
        src = os.path.relpath(Path(comp.fmu).resolve(), path.parent.resolve())
        s = etree.SubElement(sims, f"{{{ns}}}Simulator", name=name, source=src)
        if comp.rate != 1 and system.experiment.step:
            s.set("stepSize", repr(comp.rate * system.experiment.step))
        if comp.parameters:
            iv = etree.SubElement(s, f"{{{ns}}}InitialValues")
            for pname, val in comp.parameters.items():
                v = fmu.variables[pname]
                e = etree.SubElement(iv, f"{{{ns}}}InitialValue", variable=pname)
                typ = "Integer" if v.type == "Enumeration" else v.type
                etree.SubElement(e, f"{{{ns}}}{typ}", value=_fmt(val if typ != "Real" else float(val)))
    conns = etree.SubElement(root, f"{{{ns}}}Connections")
    for c in system.connections:
        vc = etree.SubElement(conns, f"{{{ns}}}VariableConnection")
        etree.SubElement(vc, f"{{{ns}}}Variable", simulator=c.src_component, name=c.src_variable)
        etree.SubElement(vc, f"{{{ns}}}Variable", simulator=c.dst_component, name=c.dst_variable)
    path.write_bytes(etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True))
    return path
