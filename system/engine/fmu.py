"""Loading FMUs and a thin typed instance layer on fmpy's ``FMU2Slave``.

Two runtime facts shape this module (see docs/master.md):

* fmpy's ``FMU2Slave.freeInstance()`` calls ``fmi2FreeInstance`` *and then dlcloses the
  shared library*.  pythonfmu binaries do not survive being unloaded and loaded again
  (segfault at the next instantiate).  So :meth:`Instance.free` calls only
  ``fmi2FreeInstance`` and the library is never unloaded.
* An FMU is extracted once per *content* into a cache folder named by its SHA-256
  (:mod:`.archive`: ``~/.cache/heactv/fmus/<sha256>/``, reused by later runs), and only what
  is used (``modelDescription.xml``, ``binaries/<platform>/``, ``resources/``) within the
  archive limits.  Two copies of the same bytes, whatever their names, share one folder, so
  their library is loaded once.  The folder's path never depends on the file name, and it
  is one pythonfmu can read back from its resource URI (:func:`.archive.uri_safe`).

Values are exchanged through preallocated ctypes arrays (:class:`RealPort`), calling the
raw FMI functions, which is several times faster than fmpy's convenience wrappers.
"""
from __future__ import annotations

import atexit
import ctypes
import math
import os
import threading
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from . import archive
from .description import System
from .errors import FMUFileError, FMUInstantiationError, SimulationError, UsageError

__all__ = ["Variable", "FMUFile", "load_fmu", "load_system_fmus", "Instance", "RealPort", "STATUS_NAMES",
           "instance_counts"]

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


#: (path, mtime, size, inode) -> FMUFile: the fast path of repeated loads of one file
_CACHE: dict[tuple[str, int, int, int], FMUFile] = {}
#: (path, sha256) -> FMUFile: the same file with the same bytes is the same FMUFile
_BY_CONTENT: dict[tuple[str, str], FMUFile] = {}
_CACHE_LOCK = threading.Lock()
#: logger callbacks handed to FMUs: kept for the life of the process, since an FMU may
#: call its logger after fmi2FreeInstance returns (pythonfmu flushes queued messages late)
_KEEP_ALIVE: list[Any] = []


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


def _extract_fmu(a: archive.Archive, folder: Path) -> None:
    """Extract the members heactv uses: ``modelDescription.xml``, ``binaries/<platform>/``,
    ``resources/`` (not the documentation, the sources or other platforms' binaries)."""
    from fmpy import platform as fmpy_platform
    if "modelDescription.xml" not in a.members:
        raise FMUFileError(f"{a.path}: not an FMU (no modelDescription.xml in the archive)")
    prefix = f"binaries/{fmpy_platform}/"
    a.extract(folder, a.select(lambda n: n == "modelDescription.xml" or n.startswith(prefix)
                               or n.startswith("resources/")))


def _read_extracted(p: Path, folder: Path) -> tuple[Any, dict[str, Variable], dict[str, list[str] | None],
                                                    dict[str, Any]]:
    """Model description, variables, dependencies and capabilities of the FMU extracted in
    ``folder`` (no path inside: shared by every copy of the same bytes)."""
    from fmpy import platform as fmpy_platform
    from fmpy import read_model_description

    md_path = os.path.join(folder, "modelDescription.xml")
    _check_fmi_version(p, md_path)
    try:
        md = read_model_description(md_path)
    except Exception as exc:
        raise FMUFileError(f"{p}: invalid modelDescription.xml: {' '.join(str(exc).split())}") from None
    if md.fmiVersion != "2.0":
        raise FMUFileError(f"{p}: FMI version {md.fmiVersion}, only FMI 2.0 is supported")
    if md.coSimulation is None:
        raise FMUFileError(f"{p}: the FMU supports model exchange only; heactv takes "
                           f"FMI 2.0 co-simulation FMUs")
    lib = Path(folder, "binaries", fmpy_platform,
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
    return md, variables, deps, caps


def load_fmu(path: str | os.PathLike) -> FMUFile:
    """Extract (once per content, into the cache of :mod:`.archive`) and parse an FMU.

    The same file loaded again is the same :class:`FMUFile` (also after it was rewritten with
    the same bytes); a copy of the same bytes under another name is another FMUFile (its own
    ``path``, for messages) with the same ``unzip_dir`` and model description.

    Raises
    ------
    FMUFileError
        Missing file, not a zip, no modelDescription.xml, an archive refused by the limits
        (size, member count, compression ratio, encrypted member, unsupported compression,
        member outside the archive), not FMI 2.0 co-simulation, or no binary for this platform.
    """
    p = Path(path).resolve()
    if not p.is_file():
        raise FMUFileError(f"FMU file not found: {p}")
    st = p.stat()
    key = (str(p), st.st_mtime_ns, st.st_size, st.st_ino)
    with _CACHE_LOCK:
        fmu = _CACHE.get(key)
        if fmu is not None and fmu.unzip_dir.is_dir():
            return fmu
        digest, folder, (md, variables, deps, caps) = archive.extract_cached(
            p, section="fmus", fill=_extract_fmu, check=lambda d: _read_extracted(p, d),
            error=FMUFileError, kind="an FMU")
        fmu = _BY_CONTENT.get((str(p), digest))
        if fmu is None or fmu.unzip_dir != folder:
            fmu = FMUFile(path=p, unzip_dir=folder, model_description=md, variables=variables,
                          dependencies=deps, capabilities=caps)
            _BY_CONTENT[(str(p), digest)] = fmu
        _CACHE[key] = fmu
        return fmu


def load_system_fmus(system: System) -> dict[str, FMUFile]:
    """Load (extract once, parse) every component's FMU."""
    out = {}
    for name, comp in system.components.items():
        try:
            out[name] = load_fmu(comp.fmu)
        except FMUFileError as exc:
            raise FMUFileError(f"component {name!r}: {exc}") from None
    return out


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


#: FMI 2.0's status categories (section 2.1.5): the ones switched on by default when the FMU
#: declares them, so that warnings and failures reach the run's error message
STATUS_CATEGORIES = ("logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal",
                     "logStatusPending")


def declared_log_categories(fmu: FMUFile) -> list[str]:
    """The ``<LogCategories>`` an FMU declares, in its order."""
    return [c.name for c in (fmu.model_description.logCategories or [])]


def log_categories_for(fmu: FMUFile, fmi_log: Sequence[str] | None) -> tuple[list[str], bool]:
    """``(categories, loggingOn)`` for :class:`Instance`.

    ``fmi_log=None`` (the default): debug logging off, and only the status categories the FMU
    declares (:data:`STATUS_CATEGORIES`) switched on; none when it declares none.  An empty
    sequence: every category (``nCategories = 0``).  Names: exactly those, each of which the FMU
    must declare (:class:`~.errors.UsageError` otherwise).
    """
    declared = declared_log_categories(fmu)
    if fmi_log is None:
        return [c for c in declared if c in STATUS_CATEGORIES], False
    wanted = list(dict.fromkeys(fmi_log))
    unknown = [c for c in wanted if c not in declared]
    if unknown:
        raise UsageError(f"--fmi-log: {fmu.path.name} declares no log categor{'y' if len(unknown) == 1 else 'ies'} "
                         f"{', '.join(unknown)}; it declares: {', '.join(declared) or '(none)'}")
    return wanted, True


class RealPort:
    """Preallocated value-reference and value arrays for one group of Real variables."""

    __slots__ = ("names", "n", "vrs", "values")

    def __init__(self, names: Sequence[str], vrs: Sequence[int]):
        self.names = list(names)
        self.n = len(vrs)
        self.vrs = (ctypes.c_uint * max(1, self.n))(*vrs)
        self.values = (ctypes.c_double * max(1, self.n))()


class Instance:
    """One FMU instance (fmpy ``FMU2Slave`` underneath) with captured log messages.

    :meth:`acquire` gives an idle instance of the same FMU and name back (after ``fmi2Reset``)
    when an earlier run released one (:meth:`release`), so repeated runs in one process do not
    instantiate again (see :class:`_Pool`); ``Instance(...)`` always instantiates.
    """

    def __init__(self, fmu: FMUFile, name: str, *, log_size: int = 50,
                 fmi_log: Sequence[str] | None = None):
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
        from fmpy import calloc, free

        self.fmu = fmu
        self.name = name
        self.log: deque[str] = deque(maxlen=log_size)
        self._freed = False
        #: set by :meth:`acquire`: the pool this instance goes back to on :meth:`release`
        self._pool_key: tuple | None = None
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
        categories, logging_on = log_categories_for(fmu, fmi_log)
        try:
            self.slave.instantiate(callbacks=cb, loggingOn=logging_on)
        except Exception as exc:
            why = _diagnose_python_fmu(fmu.unzip_dir)
            raise FMUInstantiationError(f"{fmu.path}: fmi2Instantiate failed for instance {name!r}: {exc}"
                               + (f"; {why}" if why else "") + "".join(f"; {m}" for m in self.log)) from None
        self.component = self.slave.component
        _COUNTS["instantiated"] += 1
        self._log_categories = categories, logging_on
        self._apply_logging()
        f = self.slave._functions
        self.fmi2DoStep = f["fmi2DoStep"]
        self.fmi2GetReal = f["fmi2GetReal"]
        self.fmi2SetReal = f["fmi2SetReal"]
        self.fmi2GetInteger = f["fmi2GetInteger"]
        self.fmi2SetInteger = f["fmi2SetInteger"]
        self.fmi2GetBoolean = f["fmi2GetBoolean"]
        self.fmi2SetBoolean = f["fmi2SetBoolean"]

    def _apply_logging(self) -> None:
        categories, logging_on = self._log_categories
        if categories:
            # only categories the FMU declares (FMI 2.0, fmi2SetDebugLogging): a standard FMU
            # answers any other with fmi2Error and refuses every later call
            self._call("fmi2SetDebugLogging", self.slave.setDebugLogging, True, categories)
        elif logging_on:  # every category: nCategories = 0
            self._call("fmi2SetDebugLogging", self.slave.setDebugLogging, True, [])

    @classmethod
    def acquire(cls, fmu: FMUFile, name: str, *, fmi_log: Sequence[str] | None = None) -> "Instance":
        """An idle instance of ``fmu`` named ``name`` that a finished run released (already
        reset), or a new one.  ``HEACTV_REUSE_INSTANCES=0`` switches reuse off."""
        key = _Pool.key(fmu, name, fmi_log)
        inst = _POOL.take(key)
        if inst is None:
            inst = cls(fmu, name, fmi_log=fmi_log)
            inst._pool_key = key
        else:
            _COUNTS["reused"] += 1
        return inst

    # -- helpers ------------------------------------------------------------------------
    def var(self, name: str) -> Variable:
        try:
            return self.fmu.variables[name]
        except KeyError:
            raise SimulationError(f"FMU {self.name!r} ({self.fmu.path.name}) has no variable {name!r}") from None

    def port(self, names: Iterable[str]) -> RealPort:
        names = list(names)
        return RealPort(names, [self.var(n).vr for n in names])

    def check_status(self, what: str, status: int, time: float | None = None) -> None:
        """Raise SimulationError (with the FMU's last log messages) for a status Discard or worse."""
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
            self.check_status(what, exc.status, time)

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
            self.check_status("fmi2ExitInitializationMode", self.worst_logged)

    def terminate(self):
        self._call("fmi2Terminate", self.slave.terminate)

    def release(self) -> None:
        """Give the instance back after a run that ended in good order (terminated): with
        ``fmi2Reset`` it is as after ``fmi2Instantiate``, and :meth:`acquire` hands it to the
        next run of the same FMU and name.  Freed instead when the reset fails, when it was not
        made by :meth:`acquire`, or when reuse is off."""
        key = self._pool_key
        if key is None or self._freed or self.component is None or not _Pool.enabled():
            self.free()
            return
        try:
            st = self.slave.fmi2Reset(self.component)
        except Exception:
            st = 3
        if st > 1:
            self.free()
            return
        self.log.clear()
        self.worst_logged = 0
        try:
            self._apply_logging()  # the logging state after a reset is not specified by FMI 2.0
        except SimulationError:
            self.free()
            return
        _POOL.put(key, self)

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
        st = self.fmi2GetReal(self.component, port.vrs, port.n, port.values)
        if st > 1:
            self.check_status(f"fmi2GetReal({', '.join(port.names)})", st, time)
        return port.values

    def set_port(self, port: RealPort, time: float | None = None) -> None:
        st = self.fmi2SetReal(self.component, port.vrs, port.n, port.values)
        if st > 1:
            self.check_status(f"fmi2SetReal({', '.join(port.names)})", st, time)

    def do_step(self, t: float, h: float) -> int:
        """fmi2DoStep status (0 OK, 1 Warning, 2 Discard, 3 Error, 4 Fatal).

        A Discard whose call logged a message at status Error or Fatal is returned as
        that status: pythonfmu FMUs (ours) can only return OK/Discard safely and say
        "error"/"fatal" through the logger (docs/fmus.md, "Status mapping")."""
        self.worst_logged = 0
        st = self.fmi2DoStep(self.component, t, h, 1)
        if st == 2 and self.worst_logged > 2:
            return self.worst_logged
        return st

    def get(self, name: str) -> Any:
        v = self.var(name)
        vr = (ctypes.c_uint * 1)(v.vr)
        if v.type == "Real":
            val = (ctypes.c_double * 1)()
            st = self.fmi2GetReal(self.component, vr, 1, val)
            out: Any = val[0]
        elif v.type in ("Integer", "Enumeration"):
            val = (ctypes.c_int * 1)()
            st = self.fmi2GetInteger(self.component, vr, 1, val)
            out = val[0]
        elif v.type == "Boolean":
            val = (ctypes.c_int * 1)()
            st = self.fmi2GetBoolean(self.component, vr, 1, val)
            out = bool(val[0])
        else:
            return self.slave.getString([v.vr])[0].decode()
        self.check_status(f"fmi2Get{v.type}({name})", st)
        return out

    def set(self, name: str, value: Any) -> None:
        """Set a variable, converting ``value`` to its FMI type."""
        v = self.var(name)
        vr = (ctypes.c_uint * 1)(v.vr)
        if v.type == "Real":
            st = self.fmi2SetReal(self.component, vr, 1, (ctypes.c_double * 1)(float(value)))
        elif v.type in ("Integer", "Enumeration"):
            st = self.fmi2SetInteger(self.component, vr, 1, (ctypes.c_int * 1)(int(value)))
        elif v.type == "Boolean":
            st = self.fmi2SetBoolean(self.component, vr, 1, (ctypes.c_int * 1)(1 if value else 0))
        else:
            self.slave.setString([v.vr], [str(value).encode()])
            return
        self.check_status(f"fmi2Set{v.type}({name}={value!r})", st)

    # -- FMU state ----------------------------------------------------------------------
    def get_state(self):
        from fmpy.fmi1 import FMICallException
        try:
            return self.slave.getFMUstate()
        except FMICallException as exc:
            self.check_status("fmi2GetFMUstate", exc.status)

    def set_state(self, state) -> None:
        self._call("fmi2SetFMUstate", self.slave.setFMUstate, state)

    def free_state(self, state) -> None:
        self._call("fmi2FreeFMUstate", self.slave.freeFMUstate, state)

    def serialize_state(self, state) -> bytes:
        from fmpy.fmi1 import FMICallException
        try:
            return bytes(self.slave.serializeFMUstate(state))
        except FMICallException as exc:
            self.check_status("fmi2SerializeFMUstate", exc.status)

    def deserialize_state(self, data: bytes):
        from fmpy.fmi1 import FMICallException
        try:
            return self.slave.deSerializeFMUstate(bytes(data))
        except FMICallException as exc:
            self.check_status("fmi2DeSerializeFMUstate", exc.status)


class _Pool:
    """Idle instances by (FMU, instance name, logging), for :meth:`Instance.acquire`.

    Why: every ``fmi2Instantiate`` of a pythonfmu FMU executes the FMU's Python module again,
    and pythonfmu keeps a reference to each class it made (about 8 KiB an instance that
    ``fmi2FreeInstance`` does not give back), so repeated runs in one process grew by about
    0.07 MiB a run.  A reset instance costs nothing to keep.  At most :attr:`per_key` idle
    instances of one key and :attr:`total` in all; the oldest are freed beyond that, and all
    at the interpreter's exit.
    """
    per_key = 4
    total = 64

    def __init__(self):
        self._idle: dict[tuple, list[Instance]] = {}
        self._order: list[tuple] = []  # keys in release order, oldest first
        self._lock = threading.Lock()

    @staticmethod
    def enabled() -> bool:
        return os.environ.get("HEACTV_REUSE_INSTANCES", "1").strip().lower() not in ("0", "false", "no", "off")

    @staticmethod
    def key(fmu: FMUFile, name: str, fmi_log: Sequence[str] | None) -> tuple:
        return (id(fmu), name, None if fmi_log is None else tuple(fmi_log))

    def take(self, key: tuple) -> Instance | None:
        if not self.enabled():
            return None
        with self._lock:
            idle = self._idle.get(key)
            if not idle:
                return None
            inst = idle.pop()
            self._order.remove(key)
            return inst

    def put(self, key: tuple, inst: Instance) -> None:
        evicted = []
        with self._lock:
            self._idle.setdefault(key, []).append(inst)
            self._order.append(key)
            while len(self._idle[key]) > self.per_key or len(self._order) > self.total:
                old_key = key if len(self._idle[key]) > self.per_key else self._order[0]
                evicted.append(self._idle[old_key].pop(0))
                self._order.remove(old_key)
        for old in evicted:
            old.free()

    def free_all(self) -> None:
        with self._lock:
            idle = [i for insts in self._idle.values() for i in insts]
            self._idle.clear()
            self._order.clear()
        for inst in idle:
            inst.free()


_POOL = _Pool()
atexit.register(_POOL.free_all)
#: fmi2Instantiate calls that succeeded and instances handed back by the pool, in this process
_COUNTS = {"instantiated": 0, "reused": 0}


def instance_counts() -> dict[str, int]:
    """``{"instantiated": n, "reused": m}``: this process's successful ``fmi2Instantiate``
    calls and the instances :meth:`Instance.acquire` took from the pool instead."""
    return dict(_COUNTS)


def is_finite_all(values, n: int) -> bool:
    return all(math.isfinite(values[i]) for i in range(n))
