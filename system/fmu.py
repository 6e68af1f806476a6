"""Loading FMUs and a thin typed instance layer on fmpy's ``FMU2Slave``.

Two runtime facts shape this module (see docs/master.md):

* fmpy's ``FMU2Slave.freeInstance()`` calls ``fmi2FreeInstance`` *and then dlcloses the
  shared library*.  pythonfmu binaries do not survive being unloaded and loaded again
  (segfault at the next instantiate).  So :meth:`Instance.free` calls only
  ``fmi2FreeInstance`` and the library is never unloaded.
* Each FMU file is extracted once per process (cache keyed by path, mtime and size);
  the extracted folders are removed at interpreter exit.

Values are exchanged through preallocated ctypes arrays (:class:`RealPort`), calling the
raw FMI functions, which is several times faster than fmpy's convenience wrappers.
"""
from __future__ import annotations

import atexit
import ctypes
import math
import os
import shutil
import tempfile
import threading
import zipfile
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from .errors import FMUFileError, SimulationError

__all__ = ["Variable", "FMUFile", "load_fmu", "Instance", "RealPort", "STATUS_NAMES"]

STATUS_NAMES = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]


@dataclass(frozen=True)
class Variable:
    """One model variable as the master sees it."""
    name: str
    vr: int
    type: str            # "Real", "Integer", "Boolean", "String", "Enumeration"
    causality: str       # "parameter", "input", "output", "local", ...
    variability: str
    unit: str | None
    start: Any
    description: str
    initial: str | None = None


@dataclass
class FMUFile:
    """A loaded (extracted, parsed) FMU file; shared by all instances of it."""
    path: Path
    unzip_dir: Path
    model_description: Any
    variables: dict[str, Variable]
    #: output name -> list of input names it depends on directly, or None ("all inputs")
    dependencies: dict[str, list[str] | None]
    capabilities: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.model_description.modelName

    def of_causality(self, causality: str) -> list[Variable]:
        return [v for v in self.variables.values() if v.causality == causality]

    @property
    def inputs(self) -> list[Variable]:
        return self.of_causality("input")

    @property
    def outputs(self) -> list[Variable]:
        return self.of_causality("output")

    @property
    def parameters(self) -> list[Variable]:
        return self.of_causality("parameter")

    def feedthrough_inputs(self, output: str) -> list[str]:
        """Inputs ``output`` depends on directly (all inputs when undeclared, FMI 2)."""
        deps = self.dependencies.get(output)
        if deps is None:
            return [v.name for v in self.inputs]
        return list(deps)


_CACHE: dict[tuple[str, int, int], FMUFile] = {}
_CACHE_LOCK = threading.Lock()
_TMP_DIRS: list[str] = []
#: logger callbacks handed to FMUs: kept for the life of the process, since an FMU may
#: call its logger after fmi2FreeInstance returns (pythonfmu flushes queued messages late)
_KEEP_ALIVE: list[Any] = []


@atexit.register
def _cleanup() -> None:  # pragma: no cover - at exit
    for d in _TMP_DIRS:
        shutil.rmtree(d, ignore_errors=True)


def _unit_of(v: Any) -> str | None:
    unit = getattr(v, "unit", None)
    if not unit and getattr(v, "declaredType", None) is not None:
        unit = getattr(v.declaredType, "unit", None)
    return unit or None


def _check_fmi_version(p: Path, md_path: str) -> None:
    """Well-formed XML with an fmiModelDescription root of fmiVersion 2.0 (checked before
    fmpy parses it, so FMI 1.0/3.0 get a plain message)."""
    import xml.etree.ElementTree as ET
    try:
        root = ET.parse(md_path).getroot()
    except ET.ParseError as exc:
        raise FMUFileError(f"{p}: modelDescription.xml is not well-formed XML: {exc}") from None
    if root.tag != "fmiModelDescription":
        raise FMUFileError(f"{p}: modelDescription.xml: root element <{root.tag}> is not "
                           f"<fmiModelDescription>")
    version = root.get("fmiVersion")
    if version != "2.0":
        raise FMUFileError(f"{p}: FMI version {version!r} is not supported; heactv takes "
                           f"FMI 2.0 co-simulation FMUs")
    if root.find("CoSimulation") is None:
        kind = "model exchange only" if root.find("ModelExchange") is not None else "no <CoSimulation>"
        raise FMUFileError(f"{p}: the FMU supports {kind}; heactv takes FMI 2.0 co-simulation FMUs")


def load_fmu(path: str | os.PathLike) -> FMUFile:
    """Extract (once per process and file version) and parse an FMU.

    Raises
    ------
    FMUFileError
        Missing file, not a zip, no modelDescription.xml, not FMI 2.0 co-simulation,
        or no binary for this platform.
    """
    from fmpy import platform as fmpy_platform
    from fmpy import read_model_description

    p = Path(path).resolve()
    if not p.is_file():
        raise FMUFileError(f"FMU file not found: {p}")
    st = p.stat()
    key = (str(p), st.st_mtime_ns, st.st_size)
    with _CACHE_LOCK:
        if key in _CACHE:
            return _CACHE[key]
        if not zipfile.is_zipfile(p):
            raise FMUFileError(f"{p}: not an FMU (not a zip archive)")
        try:
            with zipfile.ZipFile(p) as z:
                names = set(z.namelist())
                if "modelDescription.xml" not in names:
                    raise FMUFileError(f"{p}: not an FMU (no modelDescription.xml in the archive)")
                tmp = tempfile.mkdtemp(prefix=f"heactv_{p.stem}_")
                _TMP_DIRS.append(tmp)
                for n in names:
                    target = Path(tmp, n).resolve()
                    if not str(target).startswith(str(Path(tmp).resolve())):
                        raise FMUFileError(f"{p}: archive member {n!r} points outside the FMU")
                z.extractall(tmp)
        except zipfile.BadZipFile as exc:
            raise FMUFileError(f"{p}: not an FMU ({exc})") from None
        _check_fmi_version(p, os.path.join(tmp, "modelDescription.xml"))
        try:
            md = read_model_description(os.path.join(tmp, "modelDescription.xml"))
        except Exception as exc:
            raise FMUFileError(f"{p}: invalid modelDescription.xml: {' '.join(str(exc).split())}") from None
        if md.fmiVersion != "2.0":
            raise FMUFileError(f"{p}: FMI version {md.fmiVersion}, only FMI 2.0 is supported")
        if md.coSimulation is None:
            raise FMUFileError(f"{p}: the FMU supports model exchange only; heactv takes "
                               f"FMI 2.0 co-simulation FMUs")
        lib = Path(tmp, "binaries", fmpy_platform,
                   md.coSimulation.modelIdentifier + (".dll" if os.name == "nt" else ".so"))
        if not lib.is_file():
            raise FMUFileError(f"{p}: no binary for platform {fmpy_platform} ({lib.name})")
        variables: dict[str, Variable] = {}
        for v in md.modelVariables:
            variables[v.name] = Variable(
                name=v.name, vr=int(v.valueReference), type=v.type, causality=v.causality,
                variability=v.variability, unit=_unit_of(v), start=v.start,
                description=v.description or "", initial=getattr(v, "initial", None))
        deps: dict[str, list[str] | None] = {}
        for u in md.outputs:
            deps[u.variable.name] = None if u.dependencies is None else [d.name for d in u.dependencies]
        cs = md.coSimulation
        caps = {k: getattr(cs, k, None) for k in (
            "modelIdentifier", "needsExecutionTool", "canHandleVariableCommunicationStepSize",
            "canInterpolateInputs", "maxOutputDerivativeOrder", "canRunAsynchronuously",
            "canBeInstantiatedOnlyOncePerProcess", "canNotUseMemoryManagementFunctions",
            "canGetAndSetFMUstate", "canSerializeFMUstate", "providesDirectionalDerivative")}
        fmu = FMUFile(path=p, unzip_dir=Path(tmp), model_description=md, variables=variables,
                      dependencies=deps, capabilities=caps)
        _CACHE[key] = fmu
        return fmu


def _diagnose_python_fmu(unzip_dir: Path) -> str | None:
    """Why a pythonfmu FMU's script cannot be imported (e.g. a missing dependency), found
    by importing it in a child process (never in this one: pythonfmu's failure path leaves
    the host interpreter in a bad state)."""
    import subprocess
    import sys
    res = Path(unzip_dir, "resources")
    mod_file = res / "slavemodule.txt"
    if not mod_file.is_file():
        return None
    module = mod_file.read_text().strip()
    code = "import sys, importlib; sys.path.insert(0, sys.argv[1]); importlib.import_module(sys.argv[2])"
    try:
        proc = subprocess.run([sys.executable, "-c", code, str(res), module], capture_output=True,
                              text=True, timeout=120,
                              env=dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p)))
    except (OSError, subprocess.SubprocessError):
        return None
    if proc.returncode == 0:
        return None
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    return f"the FMU's Python script {module!r} cannot be imported: {lines[-1].strip()}" if lines else None


class RealPort:
    """Preallocated value-reference and value arrays for one group of Real variables."""

    __slots__ = ("names", "n", "vrs", "values")

    def __init__(self, names: Sequence[str], vrs: Sequence[int]):
        self.names = list(names)
        self.n = len(vrs)
        self.vrs = (ctypes.c_uint * max(1, self.n))(*vrs)
        self.values = (ctypes.c_double * max(1, self.n))()


class Instance:
    """One FMU instance (fmpy ``FMU2Slave`` underneath) with captured log messages."""

    def __init__(self, fmu: FMUFile, name: str, *, log_size: int = 50, debug_logging: bool = True):
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
        from fmpy import calloc, free

        self.fmu = fmu
        self.name = name
        self.log: deque[str] = deque(maxlen=log_size)
        self._freed = False
        self.component = None
        #: worst status the FMU logged since the last reset (see :meth:`do_step`)
        self.worst_logged = 0
        md = fmu.model_description
        try:
            self.slave = FMU2Slave(guid=md.guid, unzipDirectory=str(fmu.unzip_dir),
                                   modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        except Exception as exc:
            raise FMUFileError(f"{fmu.path}: cannot load the FMU's binary: {exc}") from None

        import weakref
        ref = weakref.ref(self)  # the callback outlives the instance: do not keep it alive

        def logger(env, instance_name, status, category, message):
            try:
                me = ref()
                if me is None:
                    return
                label = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
                text = (message or b"").decode("utf-8", "replace")
                me.log.append(f"[{label}] {text}")
                if status > me.worst_logged:
                    me.worst_logged = status
            except Exception:  # never let an exception cross the C boundary
                pass

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = cb
        _KEEP_ALIVE.append((cb, cb.logger, logger))
        try:
            self.slave.instantiate(callbacks=cb, loggingOn=debug_logging)
        except Exception as exc:
            why = _diagnose_python_fmu(fmu.unzip_dir)
            raise FMUFileError(f"{fmu.path}: fmi2Instantiate failed for instance {name!r}: {exc}"
                               + (f"; {why}" if why else "") + "".join(f"; {m}" for m in self.log)) from None
        self.component = self.slave.component
        if debug_logging:
            try:  # forward warnings and failures (pythonfmu queues them per category)
                self.slave.setDebugLogging(True, ["logStatusWarning", "logStatusDiscard",
                                                  "logStatusError", "logStatusFatal"])
            except Exception:
                pass
        f = self.slave._functions
        self._doStep = f["fmi2DoStep"]
        self._getReal = f["fmi2GetReal"]
        self._setReal = f["fmi2SetReal"]
        self._getInteger = f["fmi2GetInteger"]
        self._setInteger = f["fmi2SetInteger"]
        self._getBoolean = f["fmi2GetBoolean"]
        self._setBoolean = f["fmi2SetBoolean"]

    # -- helpers ------------------------------------------------------------------------
    def var(self, name: str) -> Variable:
        try:
            return self.fmu.variables[name]
        except KeyError:
            raise SimulationError(f"FMU {self.name!r} ({self.fmu.path.name}) has no variable {name!r}") from None

    def port(self, names: Iterable[str]) -> RealPort:
        names = list(names)
        return RealPort(names, [self.var(n).vr for n in names])

    def _check(self, what: str, status: int, time: float | None = None) -> None:
        if status > 1:
            at = f" at t={time!r} s" if time is not None else ""
            raise SimulationError(f"FMU {self.name!r}: {what} returned {STATUS_NAMES[status]}{at}",
                                  component=self.name, time=time, detail=STATUS_NAMES[status],
                                  log=list(self.log))

    def _call(self, what: str, fn, *args, time: float | None = None) -> None:
        from fmpy.fmi1 import FMICallException
        try:
            fn(*args)
        except FMICallException as exc:
            self._check(what, exc.status, time)

    # -- life cycle ---------------------------------------------------------------------
    def setup_experiment(self, start: float, stop: float | None = None, tolerance: float | None = None):
        self._call("fmi2SetupExperiment", self.slave.setupExperiment, tolerance, start, stop, time=start)

    def enter_initialization_mode(self):
        self._call("fmi2EnterInitializationMode", self.slave.enterInitializationMode)

    def exit_initialization_mode(self):
        # an FMU that logs at status Error/Fatal during the call has failed even if it
        # returns OK (heactv FMUs must: pythonfmu cannot return fmi2Error safely)
        self.worst_logged = 0
        self._call("fmi2ExitInitializationMode", self.slave.exitInitializationMode)
        if self.worst_logged >= 3:
            self._check("fmi2ExitInitializationMode", self.worst_logged)

    def terminate(self):
        self._call("fmi2Terminate", self.slave.terminate)

    def free(self) -> None:
        """fmi2FreeInstance only; the shared library stays loaded (see module doc)."""
        if not self._freed and self.component is not None:
            self._freed = True
            try:
                self.slave.fmi2FreeInstance(self.component)
            except Exception:  # pragma: no cover
                pass

    # -- values -------------------------------------------------------------------------
    def get_port(self, port: RealPort, time: float | None = None) -> Any:
        st = self._getReal(self.component, port.vrs, port.n, port.values)
        if st > 1:
            self._check(f"fmi2GetReal({', '.join(port.names)})", st, time)
        return port.values

    def set_port(self, port: RealPort, time: float | None = None) -> None:
        st = self._setReal(self.component, port.vrs, port.n, port.values)
        if st > 1:
            self._check(f"fmi2SetReal({', '.join(port.names)})", st, time)

    def do_step(self, t: float, h: float) -> int:
        """fmi2DoStep status (0 OK, 1 Warning, 2 Discard, 3 Error, 4 Fatal).

        A Discard whose call logged a message at status Error or Fatal is returned as
        that status: pythonfmu FMUs (ours) can only return OK/Discard safely and say
        "error"/"fatal" through the logger (docs/fmus.md, "Status mapping")."""
        self.worst_logged = 0
        st = self._doStep(self.component, t, h, 1)
        if st == 2 and self.worst_logged > 2:
            return self.worst_logged
        return st

    def get(self, name: str) -> Any:
        v = self.var(name)
        vr = (ctypes.c_uint * 1)(v.vr)
        if v.type == "Real":
            val = (ctypes.c_double * 1)()
            st = self._getReal(self.component, vr, 1, val)
            out: Any = val[0]
        elif v.type in ("Integer", "Enumeration"):
            val = (ctypes.c_int * 1)()
            st = self._getInteger(self.component, vr, 1, val)
            out = val[0]
        elif v.type == "Boolean":
            val = (ctypes.c_int * 1)()
            st = self._getBoolean(self.component, vr, 1, val)
            out = bool(val[0])
        else:
            return self.slave.getString([v.vr])[0].decode()
        self._check(f"fmi2Get{v.type}({name})", st)
        return out

    def set(self, name: str, value: Any) -> None:
        """Set a variable, converting ``value`` to its FMI type."""
        v = self.var(name)
        vr = (ctypes.c_uint * 1)(v.vr)
        if v.type == "Real":
            st = self._setReal(self.component, vr, 1, (ctypes.c_double * 1)(float(value)))
        elif v.type in ("Integer", "Enumeration"):
            st = self._setInteger(self.component, vr, 1, (ctypes.c_int * 1)(int(value)))
        elif v.type == "Boolean":
            st = self._setBoolean(self.component, vr, 1, (ctypes.c_int * 1)(1 if value else 0))
        else:
            self.slave.setString([v.vr], [str(value).encode()])
            return
        self._check(f"fmi2Set{v.type}({name}={value!r})", st)

    # -- FMU state ----------------------------------------------------------------------
    def get_state(self):
        from fmpy.fmi1 import FMICallException
        try:
            return self.slave.getFMUstate()
        except FMICallException as exc:
            self._check("fmi2GetFMUstate", exc.status)

    def set_state(self, state) -> None:
        self._call("fmi2SetFMUstate", self.slave.setFMUstate, state)

    def free_state(self, state) -> None:
        self._call("fmi2FreeFMUstate", self.slave.freeFMUstate, state)

    def serialize_state(self, state) -> bytes:
        from fmpy.fmi1 import FMICallException
        try:
            return bytes(self.slave.serializeFMUstate(state))
        except FMICallException as exc:
            self._check("fmi2SerializeFMUstate", exc.status)

    def deserialize_state(self, data: bytes):
        from fmpy.fmi1 import FMICallException
        try:
            return self.slave.deSerializeFMUstate(bytes(data))
        except FMICallException as exc:
            self._check("fmi2DeSerializeFMUstate", exc.status)


def is_finite_all(values, n: int) -> bool:
    return all(math.isfinite(values[i]) for i in range(n))
