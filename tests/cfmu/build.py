"""Build heactv's C test FMUs (FMI 2.0 co-simulation) with the machine's C compiler.

Two FMUs of our own source, for checking our master and other hosts against FMUs that are
*not* pythonfmu FMUs:

* ``first_order``: dx/dt = (K u - x)/tau, y = x, integrated exactly for a held input;
* ``propeller_c``: components/propeller.py in C, with the interface of our propeller FMU
  (same variable names, value references, causality, variability, units, start values).

Each FMU is made of ``fmu_common.c`` (every fmi2 function, the call-sequence checks, the FMU
state) and one model file.  The variable table below is the single source of both the
``modelDescription.xml`` and the generated C header ``model_vars.h`` (value references,
start values), so the two cannot disagree.  The FMU carries its sources (``sources/``).

Used by the tests (``build_all(tmp_path)``) and by hand::

    python tests/cfmu/build.py OUT_DIR
"""
from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import sys
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree as ET

__all__ = ["Var", "FmuSpec", "FIRST_ORDER", "PROPELLER_C", "SPECS", "CompileError", "compiler",
           "fmi_headers", "unsupported_reason", "build_fmu", "build_all", "compile_executable", "CFLAGS"]

HERE = Path(__file__).resolve().parent

#: flags for every compilation: strict ISO C99, warnings as errors, no FMA contraction
#: (so that a*b + c rounds twice, as in Python)
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-ffp-contract=off")


class CompileError(RuntimeError):
    """The C compiler failed (the message carries its command line and output)."""


@dataclass(frozen=True)
class Var:
    """One Real variable of a C FMU (value reference = position in the spec)."""
    name: str
    causality: str                 # parameter | input | output
    variability: str               # fixed | continuous
    unit: str                      # "" or "1": dimensionless (no unit attribute)
    description: str
    start: float | None = 0.0      # None: no start value (a calculated output)
    initial: str | None = None     # exact | calculated | None (not written)


@dataclass(frozen=True)
class FmuSpec:
    """What build_fmu needs for one FMU."""
    name: str                      # file name stem of the .fmu
    model_identifier: str
    model_name: str
    description: str
    model_source: str              # the model's C file in this folder
    variables: tuple[Var, ...]
    n_states: int
    #: output -> the inputs it depends on directly (ModelStructure/Outputs)
    dependencies: dict[str, tuple[str, ...]] = field(default_factory=dict)
    #: calculated output -> what its initial value depends on (ModelStructure/InitialUnknowns)
    initial_dependencies: dict[str, tuple[str, ...]] = field(default_factory=dict)


def _p(name, unit, start, description):
    return Var(name, "parameter", "fixed", unit, f"{description} [{unit or '1'}]", start)


def _in(name, unit, description):
    return Var(name, "input", "continuous", unit, f"{description} [{unit or '1'}]", 0.0)


def _out(name, unit, description):
    return Var(name, "output", "continuous", unit, f"{description} [{unit or '1'}]", 0.0, "exact")


FIRST_ORDER = FmuSpec(
    name="first_order", model_identifier="first_order", model_name="FirstOrder",
    description="First-order lag dx/dt = (K u - x)/tau, y = x, integrated exactly for a held input",
    model_source="first_order.c",
    variables=(
        _p("K", "", 2.0, "static gain"),
        _p("tau", "s", 0.5, "time constant"),
        _p("x0", "", 1.0, "initial state"),
        _in("u", "", "input, held over each communication step"),
        Var("y", "output", "continuous", "", "output y = x [1]", None, "calculated"),
    ),
    n_states=1,
    dependencies={"y": ()},
    initial_dependencies={"y": ("x0",)},
)

#: the defaults of components/propeller.py PropellerParams (written here, not imported:
#: the C FMU is an independent implementation; a test compares the two interfaces)
PROPELLER_C = FmuSpec(
    name="propeller_c", model_identifier="propeller_c", model_name="PropellerC",
    description="Propeller on a DC motor, actuator-disc momentum theory with figure of merit (C)",
    model_source="propeller_c.c",
    variables=(
        _p("D", "m", 1.1, "propeller diameter"),
        _p("FM", "1", 0.72, "figure of merit (static ideal / shaft power)"),
        _p("k_T", "N.s2/rad2", 150.0 / 180.0 ** 2, "thrust coefficient, T = k_T omega^2"),
        _p("J", "kg.m2", 0.3, "rotor + motor inertia"),
        _p("R_a", "Ohm", 0.0085, "armature resistance"),
        _p("K_e", "V.s/rad", 0.058, "back-emf constant = torque constant"),
        _p("b", "N.m.s/rad", 1e-3, "viscous loss coefficient"),
        _p("rho", "kg/m3", 1.20, "air density"),
        _p("v_max", "V", 12.8, "largest motor voltage the ESC delivers"),
        _p("omega0", "rad/s", 0.0, "initial speed"),
        _p("i_max", "A", 255.0, "current limit of the motor controller"),
        _in("voltage_cmd", "V", "motor terminal voltage command (clipped to [0, v_max])"),
        _in("v_air", "m/s", "axial inflow speed (vehicle speed)"),
        _out("thrust", "N", "propeller thrust k_T omega^2"),
        _out("omega", "rad/s", "propeller speed"),
        _out("P_shaft", "W", "aerodynamic shaft power T V + T v_i / FM"),
        _out("P_ideal", "W", "momentum-theory ideal power T (V + v_i)"),
        _out("P_electric", "W", "motor electrical input V_m i (>= 0, no regeneration)"),
        _out("current", "A", "motor current"),
        _out("torque", "N.m", "motor torque K_t i"),
    ),
    n_states=1,
    dependencies={"thrust": (), "omega": (), "P_shaft": ("v_air",), "P_ideal": ("v_air",),
                  "P_electric": ("voltage_cmd",), "current": ("voltage_cmd",), "torque": ("voltage_cmd",)},
)

SPECS: dict[str, FmuSpec] = {s.name: s for s in (FIRST_ORDER, PROPELLER_C)}

#: SI base-unit exponents of the units used (FMI 2.0 <BaseUnit> attributes)
BASE_UNITS: dict[str, dict[str, int]] = {
    "s": {"s": 1}, "m": {"m": 1}, "A": {"A": 1}, "m/s": {"m": 1, "s": -1},
    "rad/s": {"s": -1, "rad": 1}, "N": {"kg": 1, "m": 1, "s": -2}, "N.m": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3}, "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2}, "kg.m2": {"kg": 1, "m": 2}, "kg/m3": {"kg": 1, "m": -3},
    "N.s2/rad2": {"kg": 1, "m": 1, "rad": -2}, "V.s/rad": {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}
LOG_CATEGORIES = (("logEvents", "Instantiation and initialization events."),
                  ("logStatusDiscard", "Steps rejected with fmi2Discard."),
                  ("logStatusError", "Errors (always reported): illegal calls, invalid values."))

_CAUSALITY = {"parameter": "CAUSALITY_PARAMETER", "input": "CAUSALITY_INPUT", "output": "CAUSALITY_OUTPUT"}
_VARIABILITY = {"fixed": "VARIABILITY_FIXED", "continuous": "VARIABILITY_CONTINUOUS"}
_INITIAL = {None: "INITIAL_NONE", "exact": "INITIAL_EXACT", "calculated": "INITIAL_CALCULATED"}


# -- toolchain ---------------------------------------------------------------------------
def compiler() -> str | None:
    """Path of the C compiler: ``$CC``, else ``cc``, else ``gcc``; None if there is none."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and (path := shutil.which(name)):
            return path
    return None


def fmi_headers() -> Path:
    """The FMI 2.0 C headers fmpy ships (fmpy/c-code)."""
    import fmpy
    return Path(fmpy.__file__).resolve().parent / "c-code"


def unsupported_reason() -> str | None:
    """Why C FMUs cannot be built and run here (None if they can): a reason for pytest.skip."""
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        return f"C test FMUs are built for linux64 only, not {platform.system()} {platform.machine()}"
    if compiler() is None:
        return "no C compiler: neither $CC nor cc nor gcc is on PATH"
    if not (fmi_headers() / "fmi2Functions.h").is_file():
        return f"fmpy ships no FMI 2.0 headers at {fmi_headers()}"
    return None


def _run_compiler(args: list[str]) -> None:
    cc = compiler()
    if cc is None:
        raise CompileError("no C compiler (cc/gcc) on PATH")
    cmd = [cc, *args]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or proc.stderr.strip():
        raise CompileError(f"{' '.join(cmd)}\nexit {proc.returncode}\n{proc.stderr}")


def compile_executable(sources: list[Path], out: Path, *, libs: tuple[str, ...] = ("-ldl",)) -> Path:
    """Compile a C program (e.g. tests/chost/host.c) against the FMI 2.0 headers."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    _run_compiler([*CFLAGS, f"-I{fmi_headers()}", *map(str, sources), "-o", str(out), *libs])
    return out


# -- modelDescription.xml and model_vars.h -------------------------------------------------
def _guid(spec: FmuSpec) -> str:
    """A GUID that changes whenever the variables or the C sources change."""
    h = hashlib.sha256(repr(spec).encode())
    for f in ("fmu_common.h", "fmu_common.c", spec.model_source):
        h.update((HERE / f).read_bytes())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16], version=4)) + "}"


def model_description(spec: FmuSpec, guid: str) -> bytes:
    """modelDescription.xml of ``spec``."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": spec.model_name, "guid": guid, "description": spec.description,
        "generationTool": "heactv tests/cfmu/build.py", "variableNamingConvention": "flat",
        "numberOfEventIndicators": "0"})
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": spec.model_identifier, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "false",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
        "providesDirectionalDerivative": "false"})
    files = ET.SubElement(cs, "SourceFiles")
    for f in ("fmu_common.c", spec.model_source):
        ET.SubElement(files, "File", name=f)
    units = sorted({v.unit for v in spec.variables if v.unit not in ("", "1")})
    if units:
        ud = ET.SubElement(root, "UnitDefinitions")
        for u in units:
            ET.SubElement(ET.SubElement(ud, "Unit", name=u), "BaseUnit",
                          {k: str(e) for k, e in BASE_UNITS[u].items()})
    cats = ET.SubElement(root, "LogCategories")
    for name, text in LOG_CATEGORIES:
        ET.SubElement(cats, "Category", name=name, description=text)
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="1.0", stepSize="0.01")
    mv = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(spec.variables):
        attrs = {"name": v.name, "valueReference": str(vr), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.initial:
            attrs["initial"] = v.initial
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        real = {}
        if v.start is not None:
            real["start"] = repr(float(v.start))
        if v.unit not in ("", "1"):
            real["unit"] = v.unit
        ET.SubElement(sv, "Real", real)
    index = {v.name: i + 1 for i, v in enumerate(spec.variables)}
    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    for v in spec.variables:
        if v.causality == "output":
            deps = spec.dependencies[v.name]
            attrs = {"index": str(index[v.name]), "dependencies": " ".join(str(index[d]) for d in deps)}
            if deps:
                attrs["dependenciesKind"] = " ".join("dependent" for _ in deps)
            ET.SubElement(outs, "Unknown", attrs)
    if spec.initial_dependencies:
        iu = ET.SubElement(ms, "InitialUnknowns")
        for name, deps in spec.initial_dependencies.items():
            attrs = {"index": str(index[name]), "dependencies": " ".join(str(index[d]) for d in deps)}
            if deps:
                attrs["dependenciesKind"] = " ".join("dependent" for _ in deps)
            ET.SubElement(iu, "Unknown", attrs)
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def model_vars_header(spec: FmuSpec, guid: str) -> str:
    """The generated C header: GUID, sizes, VR_<name> constants and the variable table."""
    lines = [f"/* model_vars.h for {spec.model_identifier}: generated by tests/cfmu/build.py from the",
             " * same table as modelDescription.xml.  Do not edit. */",
             "#ifndef MODEL_VARS_H", "#define MODEL_VARS_H", "",
             f'#define MODEL_GUID "{guid}"', f"#define N_VARIABLES {len(spec.variables)}",
             f"#define N_STATES {spec.n_states}", "", "/* value references */", "enum {"]
    lines += [f"    VR_{v.name} = {vr}," for vr, v in enumerate(spec.variables)]
    lines += ["};", "", "static const VariableInfo model_variables[N_VARIABLES] = {"]
    for v in spec.variables:
        start = repr(float(v.start)) if v.start is not None else "0.0"
        lines.append(f'    {{"{v.name}", {_CAUSALITY[v.causality]}, {_VARIABILITY[v.variability]}, '
                     f"{_INITIAL[v.initial]}, {start}}},")
    lines += ["};", "", "#endif /* MODEL_VARS_H */", ""]
    return "\n".join(lines)


# -- build ---------------------------------------------------------------------------------
def build_fmu(spec: FmuSpec, out_dir: str | os.PathLike) -> Path:
    """Compile ``spec`` into ``out_dir/<name>.fmu`` (staging in ``out_dir/<name>.build/``)."""
    out = Path(out_dir)
    stage = out / f"{spec.name}.build"
    if stage.exists():
        shutil.rmtree(stage)
    src = stage / "sources"
    lib = stage / "binaries" / "linux64" / f"{spec.model_identifier}.so"
    src.mkdir(parents=True)
    lib.parent.mkdir(parents=True)
    guid = _guid(spec)
    for f in ("fmu_common.h", "fmu_common.c", spec.model_source):
        shutil.copy2(HERE / f, src / f)
    (src / "model_vars.h").write_text(model_vars_header(spec, guid))
    (stage / "modelDescription.xml").write_bytes(model_description(spec, guid))
    _run_compiler([*CFLAGS, "-fPIC", "-shared", "-fvisibility=hidden", f"-I{src}", f"-I{fmi_headers()}",
                   str(src / "fmu_common.c"), str(src / spec.model_source), "-o", str(lib), "-lm"])
    fmu = out / f"{spec.name}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        for p in sorted(stage.rglob("*")):
            if p.is_file():
                z.write(p, p.relative_to(stage).as_posix())
    return fmu


def build_all(out_dir: str | os.PathLike) -> dict[str, Path]:
    """Build every C test FMU into ``out_dir``: ``{name: path of the .fmu}``."""
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    return {name: build_fmu(spec, out_dir) for name, spec in SPECS.items()}


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python tests/cfmu/build.py OUT_DIR")
    reason = unsupported_reason()
    if reason:
        sys.exit(reason)
    for path in build_all(sys.argv[1]).values():
        print(path)
