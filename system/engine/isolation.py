"""Crash and hang isolation: an FMU instance in a child process, behind the
:class:`~.fmu.Instance` interface (docs/isolation.md).

:class:`IsolatedInstance` starts a fresh Python interpreter
(``python -m heactv.system.engine.isolation``) that loads the FMU with the ordinary
:class:`~.fmu.Instance`, from the folder the parent already extracted (no second
extraction), and serves the FMI calls over a pair of pipes, as libcosim's and ecos'
proxyfmu do.  The master cannot tell the proxy from an in-process instance: it has the
same methods and the same raw ``fmi2DoStep``/``fmi2GetReal``/``fmi2SetReal`` attributes
(Python callables with the ctypes signature, filling and reading the caller's ctypes
arrays) that the master's lean loops call directly.

Protocol (binary; both sides strictly alternate request and response)::

    request  = <B op> <I length> payload
    response = <i status> <i worst logged status> <I log bytes> <I length> logs payload

``fmi2DoStep`` is ``<ddi>`` (t, h, noSetPrior); ``fmi2GetReal``/``fmi2SetReal`` carry the
value references as ``uint32`` and the values as ``float64`` (one message per port);
the rare calls (setup, initialization, get/set by name, FMU states) are pickled.  Log
messages the FMU wrote during a call travel back with its response (NUL-separated);
status ``-1`` carries a pickled exception (e.g. the child's ``SimulationError``).

What the parent watches: every response is awaited with ``poll`` against the deadline
``timeout`` (every FMI call after ``fmi2Instantiate``; start and instantiation get at
least :data:`START_TIMEOUT`), in slices so that SIGINT/SIGTERM end a call the child is
stuck in (after :data:`SIGNAL_GRACE` s the child is killed and KeyboardInterrupt
raised).  A child that dies (segfault, ``exit``), overruns the deadline or breaks the
protocol is killed and reaped, and the call raises :class:`~.errors.SimulationError`
naming the component, the simulation time and the cause.  The child ignores SIGINT (a
terminal's Ctrl-C reaches the whole process group: the parent decides) and dies with
its parent (``PR_SET_PDEATHSIG``, and EOF on its request pipe).
"""
from __future__ import annotations

import atexit
import ctypes
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time as _time
import weakref
from collections import deque
from typing import Any, Iterable, Sequence

from ...components.errors import HeactvError
from .errors import FMUFileError, FMUInstantiationError, SimulationError, UsageError
from .fmu import FMUFile, Instance, RealPort

__all__ = ["IsolatedInstance", "isolated_call_us", "START_TIMEOUT", "SIGNAL_GRACE"]

#: the interpreter of the child processes (the parent's; tests replace it)
PYTHON = sys.executable
#: bound [s] on starting a child and its fmi2Instantiate (when ``timeout`` is smaller)
START_TIMEOUT = 120.0
#: bound [s] on fmi2FreeInstance and the child's exit when no ``timeout`` is given
FREE_TIMEOUT = 10.0
#: after SIGINT/SIGTERM, how long [s] a pending call may still complete before its child
#: is killed and KeyboardInterrupt raised
SIGNAL_GRACE = 1.0
#: poll slice [s]: how soon a signal is noticed while a call is pending
_SLICE = 0.1

OP_DOSTEP, OP_GETREAL, OP_SETREAL, OP_CALL, OP_INIT, OP_QUIT = range(1, 7)
_REQ = struct.Struct("<BI")
_RESP = struct.Struct("<iiII")
_STEP = struct.Struct("<ddi")
_N = struct.Struct("<I")
_EXC = -1
_DEFAULT = object()

#: FMI names of the pickled calls, for messages
_FMI_NAME = {"setup_experiment": "fmi2SetupExperiment", "enter_initialization_mode": "fmi2EnterInitializationMode",
             "exit_initialization_mode": "fmi2ExitInitializationMode", "terminate": "fmi2Terminate",
             "get": "fmi2Get", "set": "fmi2Set", "get_state": "fmi2GetFMUstate",
             "set_state": "fmi2SetFMUstate", "free_state": "fmi2FreeFMUstate",
             "serialize_state": "fmi2SerializeFMUstate", "deserialize_state": "fmi2DeSerializeFMUstate"}


# ----------------------------------------------------------------------------------------
# signals: count SIGINT/SIGTERM while children exist, so a pending call notices them
# ----------------------------------------------------------------------------------------
_SIGNALS = 0
_SIG_LOCK = threading.Lock()
_SIG_USERS = 0
_SIG_SAVED: dict[int, Any] = {}


def _counting_handler(prev):
    def handler(signum, frame):
        global _SIGNALS
        _SIGNALS += 1
        prev(signum, frame)
    handler.heactv_isolation_prev = prev
    return handler


def _signals_acquire() -> None:
    """While an isolated instance lives: wrap the Python-level SIGINT/SIGTERM handlers (the
    CLI's, or Python's KeyboardInterrupt) so that a signal is also counted.  Only in the main
    thread, and only over Python handlers (SIG_DFL/SIG_IGN stay: the process then dies or
    ignores as before, and the children die with it)."""
    global _SIG_USERS
    if threading.current_thread() is not threading.main_thread():
        return
    with _SIG_LOCK:
        _SIG_USERS += 1
        if _SIG_USERS > 1:
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                cur = signal.getsignal(sig)
                if callable(cur):
                    signal.signal(sig, _counting_handler(cur))
                    _SIG_SAVED[sig] = cur
            except (ValueError, OSError):  # pragma: no cover - not the main thread
                pass


def _signals_release() -> None:
    global _SIG_USERS
    if threading.current_thread() is not threading.main_thread():
        return
    with _SIG_LOCK:
        if _SIG_USERS == 0:
            return
        _SIG_USERS -= 1
        if _SIG_USERS:
            return
        for sig, prev in list(_SIG_SAVED.items()):
            try:
                cur = signal.getsignal(sig)
                # the CLI's handler may have been replaced since: restore only our own wrapper
                if getattr(cur, "heactv_isolation_prev", None) is prev:
                    signal.signal(sig, prev)
            except (ValueError, OSError):  # pragma: no cover
                pass
        _SIG_SAVED.clear()


# ----------------------------------------------------------------------------------------
# the parent's side
# ----------------------------------------------------------------------------------------
_LIVE: "weakref.WeakSet[IsolatedInstance]" = weakref.WeakSet()


@atexit.register
def _kill_all() -> None:  # pragma: no cover - at exit
    for inst in list(_LIVE):
        inst._kill()


class _State:
    """An FMU state held by the child (its handle there)."""
    __slots__ = ("id", "time", "owner")

    def __init__(self, id: int, time: float | None, owner: str):
        self.id, self.time, self.owner = id, time, owner

    def __repr__(self) -> str:
        return f"<FMU state {self.id} of isolated {self.owner!r}>"


def _signal_name(rc: int) -> str:
    try:
        return signal.Signals(-rc).name
    except ValueError:
        return f"signal {-rc}"


def _child_env() -> dict[str, str]:
    """The parent's environment with its import path (the child imports what it does)."""
    paths = [p for p in sys.path if p]
    old = os.environ.get("PYTHONPATH")
    if old:
        paths.append(old)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(dict.fromkeys(paths)))
    env.pop("PYTHONSTARTUP", None)
    return env


class IsolatedInstance:
    """An FMU instance in a child process; the interface of :class:`~.fmu.Instance`.

    Parameters
    ----------
    fmu : FMUFile
        Loaded (extracted) in this process by :func:`~.fmu.load_fmu`; the child uses the
        same extracted folder.
    name : str
        Instance (component) name.
    fmi_log : list of str, optional
        As for :class:`~.fmu.Instance`.
    timeout : float, optional
        Bound [s] on every FMI call; the call raises SimulationError (and the child is
        killed) when it does not return in time.  None: unbounded (a signal still ends it).

    Raises
    ------
    FMUFileError
        The child cannot start (interpreter missing, heactv not importable) or cannot
        instantiate the FMU (binary missing for the platform...), naming the component.
    """

    check_status = Instance.check_status
    var = Instance.var
    port = Instance.port

    def __init__(self, fmu: FMUFile, name: str, *, fmi_log: Sequence[str] | None = None,
                 timeout: float | None = None, log_size: int = 50):
        if timeout is not None and not (isinstance(timeout, (int, float)) and timeout > 0):
            raise UsageError(f"component {name!r}: the step timeout must be a number > 0 s, got {timeout!r}")
        self.fmu = fmu
        self.name = name
        self.timeout = None if timeout is None else float(timeout)
        self.log: deque[str] = deque(maxlen=log_size)
        self.worst_logged = 0
        self.component = None
        self._freed = False
        self._dead: str | None = None     # why the child is gone (the first failure)
        self._t: float | None = None      # the FMU's current time as far as known
        self._buf = b""
        self._sig_base = _SIGNALS
        self._pending_init = False
        self._proc: subprocess.Popen | None = None
        self._errfile = tempfile.TemporaryFile(prefix="heactv_isolation_")
        # raw FMI-call attributes of Instance (bound once: the master's lean loops call them)
        self.fmi2DoStep = self._raw_do_step
        self.fmi2GetReal = self._raw_get_real
        self.fmi2SetReal = self._raw_set_real
        req_r, req_w = os.pipe()
        resp_r, resp_w = os.pipe()
        try:
            cmd = [PYTHON, "-m", __name__, str(req_r), str(resp_w), str(os.getpid())]
            try:
                self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._errfile,
                                              stderr=self._errfile, pass_fds=(req_r, resp_w),
                                              env=_child_env(), close_fds=True)
            except OSError as exc:
                raise FMUFileError(f"component {name!r}: cannot start the child process for isolation "
                                   f"({PYTHON}): {exc.strerror or exc}") from None
        except BaseException:
            for fd in (req_r, req_w, resp_r, resp_w):
                os.close(fd)
            self._errfile.close()
            raise
        os.close(req_r)
        os.close(resp_w)
        self._wfd, self._rfd = req_w, resp_r
        os.set_blocking(self._wfd, False)
        self._poll = select.poll()
        self._poll.register(self._rfd, select.POLLIN | select.POLLPRI | select.POLLHUP | select.POLLERR)
        _LIVE.add(self)
        _signals_acquire()
        self._signals = True
        # fmi2Instantiate is sent now and its answer awaited by the first call (or
        # wait_ready): the master's instances then start side by side
        self._start_timeout = max(START_TIMEOUT, self.timeout or 0.0)
        self._start_deadline = _time.monotonic() + self._start_timeout
        self._pending_init = True
        try:
            self._send(OP_INIT, pickle.dumps((fmu, name, None if fmi_log is None else list(fmi_log), log_size),
                                             protocol=pickle.HIGHEST_PROTOCOL),
                       "fmi2Instantiate", None, self._start_deadline)
        except BaseException:
            self._kill()
            raise
        self.component = self._proc.pid

    def wait_ready(self) -> None:
        """Await the child's fmi2Instantiate (every call does this first).

        Raises
        ------
        FMUFileError
            The child could not start or instantiate the FMU, naming the component.
        """
        if not self._pending_init:
            return
        self._pending_init = False
        try:
            self._receive("fmi2Instantiate", None, self._start_timeout, self._start_deadline)
        except FMUFileError as exc:
            self._kill()
            self._dead = "not instantiated"
            msg = str(exc)
            kind = FMUInstantiationError if isinstance(exc, FMUInstantiationError) else FMUFileError
            raise kind(msg if msg.startswith(f"component {self.name!r}") else
                       f"component {self.name!r} (isolated): {msg}") from None
        except SimulationError as exc:
            self._kill()
            self._dead = "not instantiated"
            raise FMUInstantiationError(f"component {self.name!r} (isolated, {self.fmu.path.name}): "
                                        f"fmi2Instantiate failed: {exc}") from None
        except BaseException:
            self._kill()
            self._dead = "not instantiated"
            raise

    # -- plumbing -----------------------------------------------------------------------
    def _label(self) -> str:
        return f"FMU {self.name!r} (isolated, {self.fmu.path.name})"

    def _at(self, t: float | None) -> str:
        return f" at t={t!r} s" if t is not None else ""

    def _stderr_tail(self) -> str:
        try:
            self._errfile.flush()
            self._errfile.seek(0, os.SEEK_END)
            size = self._errfile.tell()
            self._errfile.seek(max(0, size - 4096))
            lines = [ln.strip() for ln in self._errfile.read().decode("utf-8", "replace").splitlines()
                     if ln.strip()]
        except (OSError, ValueError):
            return ""
        return lines[-1][:300] if lines else ""

    def _gone(self, what: str, t: float | None) -> "SimulationError | FMUFileError":
        """The error for a child that died during ``what``: reap it, name the cause."""
        rc = None
        if self._proc is not None:
            try:
                rc = self._proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:  # closed its pipe but lives on: kill it
                self._kill()
                rc = self._proc.returncode
        if rc is None:
            cause = "child process closed its pipe"
        elif rc < 0:
            cause = f"child process killed by {_signal_name(rc)}"
        else:
            cause = f"child process exited with status {rc}"
        tail = self._stderr_tail()
        return self._fail(f"{cause} during {what}{self._at(t)}" + (f" (its last output: {tail})" if tail else ""),
                          what, t, cause)

    def _fail(self, text: str, what: str, t: float | None, cause: str):
        self._kill()
        self._dead = text
        if what == "fmi2Instantiate":   # the child died instantiating: the FMU's failure
            return FMUInstantiationError(f"component {self.name!r} (isolated, {self.fmu.path.name}): {text}")
        return SimulationError(f"{self._label()}: {text}", component=self.name, time=t, detail=cause,
                               log=list(self.log))

    def _kill(self) -> None:
        """Kill and reap the child, close the pipes (idempotent)."""
        proc = self._proc
        if proc is not None and proc.returncode is None:
            try:
                proc.kill()
            except OSError:  # pragma: no cover
                pass
            try:
                proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:  # pragma: no cover - unkillable (D state)
                pass
        for fd in ("_wfd", "_rfd"):
            v = getattr(self, fd, None)
            if v is not None:
                try:
                    os.close(v)
                except OSError:  # pragma: no cover
                    pass
                setattr(self, fd, None)
        if not self._errfile.closed:
            self._errfile.close()
        if getattr(self, "_signals", False):
            self._signals = False
            _signals_release()
        _LIVE.discard(self)

    def _request(self, op: int, payload: bytes, what: str, t: float | None, *,
                 timeout: Any = _DEFAULT) -> tuple[int, bytes]:
        """Send one request, await its response: ``(status, payload)``.  Raises
        SimulationError (child gone, deadline) or the exception the child sent."""
        if self._pending_init:
            self.wait_ready()
        if self._dead is not None:
            raise SimulationError(f"{self._label()}: {what}{self._at(t)} impossible: {self._dead}",
                                  component=self.name, time=t, detail="child process gone")
        if timeout is _DEFAULT:
            timeout = self.timeout
        deadline = None if timeout is None else _time.monotonic() + timeout
        if op == OP_DOSTEP:
            self._sig_base = _SIGNALS   # signals from here on came during this step
        try:
            self._send(op, payload, what, t, deadline)
            return self._receive(what, t, timeout, deadline)
        except KeyboardInterrupt:   # mid-call: the protocol is out of step, the child must go
            if self._dead is None:
                self._dead = f"interrupted during {what}{self._at(t)}"
                self._kill()
            raise

    def _send(self, op: int, payload: bytes, what: str, t: float | None, deadline: float | None) -> None:
        msg = _REQ.pack(op, len(payload)) + payload
        try:
            n = os.write(self._wfd, msg)
        except BlockingIOError:
            n = 0
        except BrokenPipeError:
            raise self._gone(what, t) from None
        if n < len(msg):
            self._send_rest(memoryview(msg)[n:], what, t, deadline)

    def _receive(self, what: str, t: float | None, timeout: float | None,
                 deadline: float | None) -> tuple[int, bytes]:
        """Await the response to the pending request (see :meth:`_request`)."""
        buf = self._buf
        poll = self._poll.poll
        grace_end = None
        while True:
            if len(buf) >= 16:
                st, worst, nlog, nbody = _RESP.unpack_from(buf)
                end = 16 + nlog + nbody
                if len(buf) >= end:
                    break
            wait = _SLICE
            if deadline is not None or grace_end is not None:
                now = _time.monotonic()
                if grace_end is not None and now >= grace_end:
                    self._interrupted(what, t)
                if deadline is not None:
                    if now >= deadline:
                        raise self._timed_out(what, t, timeout)
                    wait = min(wait, deadline - now)
                if grace_end is not None:
                    wait = min(wait, grace_end - now)
            try:
                ready = poll(wait * 1000.0)
            except BaseException:  # KeyboardInterrupt from the signal handler: end the child too
                self._dead = f"interrupted during {what}{self._at(t)}"
                self._kill()
                raise
            if not ready:
                if grace_end is None and _SIGNALS != self._sig_base:
                    # SIGINT/SIGTERM during this step while the child is busy: the call may
                    # still finish within the grace period (the master then stops after the
                    # step, as it would in process), else the child is killed here
                    grace_end = _time.monotonic() + SIGNAL_GRACE
                continue
            try:
                chunk = os.read(self._rfd, 1 << 16)
            except OSError:  # pragma: no cover
                chunk = b""
            if not chunk:
                raise self._gone(what, t) from None
            buf += chunk
        self._buf = buf[end:]
        if nlog:
            self.log.extend(buf[16:16 + nlog].decode("utf-8", "replace").split("\0"))
        if worst > self.worst_logged:
            self.worst_logged = worst
        body = buf[16 + nlog:end]
        if st == _EXC:
            raise self._remote_exception(body, what, t)
        return st, body

    def _send_rest(self, data: memoryview, what: str, t: float | None, deadline: float | None) -> None:
        """The rest of a request larger than the pipe buffer, against the deadline."""
        p = select.poll()
        p.register(self._wfd, select.POLLOUT)
        while data:
            wait = None if deadline is None else deadline - _time.monotonic()
            if wait is not None and wait <= 0:
                raise self._timed_out(what, t, self.timeout)
            p.poll(_SLICE * 1000.0 if wait is None else min(wait, _SLICE) * 1000.0)
            try:
                n = os.write(self._wfd, data)
            except BlockingIOError:
                continue
            except BrokenPipeError:
                raise self._gone(what, t) from None
            data = data[n:]

    def _timed_out(self, what: str, t: float | None, timeout: float | None) -> SimulationError:
        return self._fail(f"{what} did not return within {timeout:g} s{self._at(t)}; child process killed",
                          what, t, f"timeout {timeout:g} s")

    def _interrupted(self, what: str, t: float | None):
        self._dead = f"interrupted during {what}{self._at(t)}"
        self._kill()
        raise KeyboardInterrupt(f"{self._label()}: {self._dead}")

    def _remote_exception(self, body: bytes, what: str, t: float | None) -> BaseException:
        try:
            exc = pickle.loads(body)
        except Exception as e:  # pragma: no cover - the child pickles what it can
            exc = SimulationError(f"{self._label()}: {what} failed (unreadable error: {e})",
                                  component=self.name, time=t)
        if not isinstance(exc, HeactvError):
            exc = SimulationError(f"{self._label()}: {what}{self._at(t)} raised {type(exc).__name__}: {exc}",
                                  component=self.name, time=t, detail=type(exc).__name__, log=list(self.log))
        return exc

    def _call(self, method: str, *args: Any, t: float | None = None, what: str | None = None) -> Any:
        st, body = self._request(OP_CALL, pickle.dumps((method, args), protocol=pickle.HIGHEST_PROTOCOL),
                                 what or _FMI_NAME.get(method, method), t if t is not None else self._t)
        return pickle.loads(body) if body else None

    # -- raw FMI calls (the ctypes signatures of fmi2DoStep/fmi2GetReal/fmi2SetReal) -----
    def _raw_do_step(self, component: Any, t: float, h: float, no_set_prior: int) -> int:
        st, _ = self._request(OP_DOSTEP, _STEP.pack(t, h, no_set_prior), "fmi2DoStep", t)
        if st < 2:
            self._t = t + h
        return st

    def _raw_get_real(self, component: Any, vrs: Any, n: int, values: Any, _t: float | None = None) -> int:
        st, body = self._request(OP_GETREAL, _N.pack(n) + (bytes(vrs) if len(vrs) == n else
                                                           ctypes.string_at(vrs, 4 * n)), "fmi2GetReal",
                                 self._t if _t is None else _t)
        if len(body) == 8 * n:
            ctypes.memmove(values, body, 8 * n)
        return st

    def _raw_set_real(self, component: Any, vrs: Any, n: int, values: Any, _t: float | None = None) -> int:
        if len(vrs) == n and len(values) == n:   # the ports' arrays (the common case)
            data = _N.pack(n) + bytes(vrs) + bytes(values)
        else:
            data = _N.pack(n) + ctypes.string_at(vrs, 4 * n) + ctypes.string_at(values, 8 * n)
        st, _ = self._request(OP_SETREAL, data, "fmi2SetReal", self._t if _t is None else _t)
        return st

    # -- life cycle ---------------------------------------------------------------------
    def setup_experiment(self, start: float, stop: float | None = None, tolerance: float | None = None):
        self._t = start
        self._call("setup_experiment", start, stop, tolerance, t=start)

    def enter_initialization_mode(self):
        self._call("enter_initialization_mode")

    def exit_initialization_mode(self):
        self.worst_logged = 0
        self._call("exit_initialization_mode")

    def terminate(self):
        if self._dead is None and not self._freed:
            self._call("terminate")

    def free(self) -> None:
        """fmi2FreeInstance in the child, which then exits; kill it if it does not."""
        if self._freed:
            return
        self._freed = True
        try:
            if self._dead is None and self._proc is not None and self._proc.returncode is None:
                try:
                    self._request(OP_QUIT, b"", "fmi2FreeInstance", self._t,
                                  timeout=self.timeout if self.timeout is not None else FREE_TIMEOUT)
                    self._proc.wait(timeout=FREE_TIMEOUT)
                except (HeactvError, subprocess.TimeoutExpired):
                    pass
        finally:
            self._dead = self._dead or "freed"
            self._kill()

    def __del__(self):  # pragma: no cover - a proxy dropped without free()
        try:
            if self._proc is not None and self._proc.returncode is None:
                self._kill()
        except Exception:
            pass

    # -- values -------------------------------------------------------------------------
    def get_port(self, port: RealPort, time: float | None = None) -> Any:
        st = self._raw_get_real(None, port.vrs, port.n, port.values, time)
        if st > 1:
            self.check_status(f"fmi2GetReal({', '.join(port.names)})", st, time)
        return port.values

    def set_port(self, port: RealPort, time: float | None = None) -> None:
        st = self._raw_set_real(None, port.vrs, port.n, port.values, time)
        if st > 1:
            self.check_status(f"fmi2SetReal({', '.join(port.names)})", st, time)

    def do_step(self, t: float, h: float) -> int:
        """As :meth:`~.fmu.Instance.do_step`."""
        self.worst_logged = 0
        st = self._raw_do_step(None, t, h, 1)
        if st == 2 and self.worst_logged > 2:
            return self.worst_logged
        return st

    def get(self, name: str) -> Any:
        v = self.var(name)
        return self._call("get", name, what=f"fmi2Get{v.type}({name})")

    def set(self, name: str, value: Any) -> None:
        v = self.var(name)
        self._call("set", name, value, what=f"fmi2Set{v.type}({name})")

    # -- FMU state ----------------------------------------------------------------------
    def get_state(self) -> _State:
        return _State(self._call("get_state"), self._t, self.name)

    def set_state(self, state: _State) -> None:
        self._call("set_state", state.id)
        self._t = state.time

    def release(self) -> None:
        """An isolated instance is never reused: its child process ends (:meth:`free`)."""
        self.free()

    def free_state(self, state: _State) -> None:
        if self._dead is None:
            self._call("free_state", state.id)

    def serialize_state(self, state: _State) -> bytes:
        return self._call("serialize_state", state.id)

    def deserialize_state(self, data: bytes) -> _State:
        return _State(self._call("deserialize_state", bytes(data)), None, self.name)


# ----------------------------------------------------------------------------------------
# the child's side
# ----------------------------------------------------------------------------------------
class _Outbox(deque):
    """The child instance's log: also queues each new message for the next response."""

    def __init__(self, maxlen: int):
        super().__init__(maxlen=maxlen)
        self.pending: list[str] = []

    def append(self, item: str) -> None:
        super().append(item)
        self.pending.append(item)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _die_with_parent(ppid: int) -> None:
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl.argtypes = [ctypes.c_int] + [ctypes.c_ulong] * 4
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover
            pass
    if os.getppid() != ppid:  # the parent died before the line above
        os._exit(3)


class _Server:
    """Serves one FMU instance's calls on the pipes (the child's main loop)."""

    def __init__(self, rfd: int, wfd: int):
        self.rfd, self.wfd = rfd, wfd
        self.inst: Instance | None = None
        self.states: dict[int, Any] = {}
        self.next_state = 1
        self.arrays: dict[bytes, tuple[Any, Any, int]] = {}

    def respond(self, st: int, body: bytes = b"") -> None:
        inst = self.inst
        logs = b""
        worst = 0
        if inst is not None:
            worst = inst.worst_logged
            pending = inst.log.pending
            if pending:
                logs = "\0".join(pending).encode("utf-8", "replace")
                pending.clear()
        _write_all(self.wfd, _RESP.pack(st, worst, len(logs), len(body)) + logs + body)

    def _ports(self, payload: bytes) -> tuple[Any, Any, int, int]:
        n, = _N.unpack_from(payload)
        key = payload[4:4 + 4 * n]
        got = self.arrays.get(key)
        if got is None:
            if len(self.arrays) >= 4096:  # ports are few; anything else need not be kept
                self.arrays.clear()
            vrs = (ctypes.c_uint * max(1, n)).from_buffer_copy(key.ljust(4 * max(1, n), b"\0"))
            vals = (ctypes.c_double * max(1, n))()
            got = self.arrays[key] = (vrs, vals, n)
        return got[0], got[1], n, 4 + 4 * n

    def call(self, method: str, args: tuple) -> Any:
        inst = self.inst
        if method == "get_state":
            s = inst.get_state()
            sid = self.next_state
            self.next_state += 1
            self.states[sid] = s
            return sid
        if method == "set_state":
            return inst.set_state(self.states[args[0]])
        if method == "free_state":
            return inst.free_state(self.states.pop(args[0]))
        if method == "serialize_state":
            return inst.serialize_state(self.states[args[0]])
        if method == "deserialize_state":
            s = inst.deserialize_state(args[0])
            sid = self.next_state
            self.next_state += 1
            self.states[sid] = s
            return sid
        if method not in _FMI_NAME:
            raise SimulationError(f"isolation: unknown call {method!r}")
        return getattr(inst, method)(*args)

    def init(self, payload: bytes) -> None:
        fmu, name, fmi_log, log_size = pickle.loads(payload)
        inst = Instance(fmu, name, fmi_log=fmi_log, log_size=log_size)
        box = _Outbox(log_size)
        for m in inst.log:  # messages of fmi2Instantiate
            box.append(m)
        inst.log = box
        self.inst = inst
        self.dostep = inst.fmi2DoStep
        self.getr = inst.fmi2GetReal
        self.setr = inst.fmi2SetReal

    def serve(self) -> None:
        rfd = self.rfd
        buf = b""
        while True:
            # one read usually holds the whole request (the parent writes it at once)
            while len(buf) < 5 or len(buf) < 5 + _N.unpack_from(buf, 1)[0]:
                chunk = os.read(rfd, 1 << 16)
                if not chunk:  # the parent is gone or closed the pipe
                    return
                buf += chunk
            op, n = _REQ.unpack_from(buf)
            payload = buf[5:5 + n]
            buf = buf[5 + n:]
            inst = self.inst
            try:
                if inst is not None:
                    inst.worst_logged = 0
                if op == OP_DOSTEP:
                    t, h, nsp = _STEP.unpack(payload)
                    self.respond(self.dostep(inst.component, t, h, nsp))
                elif op == OP_GETREAL:
                    vrs, vals, k, _ = self._ports(payload)
                    st = self.getr(inst.component, vrs, k, vals)
                    self.respond(st, bytes(vals) if k else b"")
                elif op == OP_SETREAL:
                    vrs, vals, k, off = self._ports(payload)
                    ctypes.memmove(vals, payload[off:off + 8 * k], 8 * k)
                    self.respond(self.setr(inst.component, vrs, k, vals))
                elif op == OP_CALL:
                    method, args = pickle.loads(payload)
                    out = self.call(method, args)
                    self.respond(0, b"" if out is None else pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL))
                elif op == OP_INIT:
                    self.init(payload)
                    self.respond(0)
                elif op == OP_QUIT:
                    if inst is not None:
                        inst.free()
                    self.respond(0)
                    return
                else:
                    raise SimulationError(f"isolation: unknown request {op}")
            except Exception as exc:
                self.respond(_EXC, _pickle_exception(exc))


def _pickle_exception(exc: BaseException) -> bytes:
    try:
        data = pickle.dumps(exc, protocol=pickle.HIGHEST_PROTOCOL)
        pickle.loads(data)
        return data
    except Exception:
        return pickle.dumps(SimulationError(f"{type(exc).__name__}: {exc}"), protocol=pickle.HIGHEST_PROTOCOL)


def _child_main(argv: Sequence[str]) -> int:
    """The child: ``python -m heactv.system.engine.isolation REQ_FD RESP_FD PARENT_PID``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides (a terminal's Ctrl-C)
    rfd, wfd, ppid = int(argv[0]), int(argv[1]), int(argv[2])
    _die_with_parent(ppid)
    try:
        _Server(rfd, wfd).serve()
    except BrokenPipeError:  # the parent went away mid-response
        pass
    sys.stdout.flush()
    sys.stderr.flush()
    # no interpreter shutdown: FMU libraries (pythonfmu) need not survive it
    os._exit(0)


# ----------------------------------------------------------------------------------------
# the cost of a call
# ----------------------------------------------------------------------------------------
def isolated_call_us(fmu_path: str | os.PathLike, *, inputs: Iterable[str] | None = None,
                     outputs: Iterable[str] | None = None, step: float = 1e-3, n: int = 2000,
                     repeats: int = 5, values: dict[str, float] | None = None) -> dict[str, float]:
    """The cost of one step's FMI calls - one fmi2SetReal of the inputs, fmi2DoStep, one
    fmi2GetReal of the outputs - through :class:`IsolatedInstance` and in process
    (:class:`~.fmu.Instance`), raw calls with preallocated ports, the way the master's lean
    loop makes them.  Median over ``repeats`` runs of ``n`` steps each, in microseconds per
    step; the two are measured alternately on the same FMU.

    ``inputs``/``outputs``: variable names (default: all the FMU's inputs/outputs);
    ``values``: parameters or start values set before initialization.
    """
    import statistics
    from .fmu import load_fmu

    fmu = load_fmu(fmu_path)
    ins = list(inputs) if inputs is not None else [v.name for v in fmu.inputs]
    outs = list(outputs) if outputs is not None else [v.name for v in fmu.outputs]
    insts = {"in_process": Instance(fmu, "bench_in_process")}
    try:
        insts["isolated"] = IsolatedInstance(fmu, "bench_isolated")
        for inst in insts.values():
            for k, v in (values or {}).items():
                inst.set(k, v)
            inst.setup_experiment(0.0)
            inst.enter_initialization_mode()
            inst.exit_initialization_mode()
        times: dict[str, list[float]] = {k: [] for k in insts}
        steps = {k: 0 for k in insts}
        for r in range(repeats + 1):  # the first round warms up
            for key, inst in insts.items():
                pin, pout = inst.port(ins), inst.port(outs)
                for i in range(pin.n):
                    pin.values[i] = 0.0
                setr, dostep, getr, c = inst.fmi2SetReal, inst.fmi2DoStep, inst.fmi2GetReal, inst.component
                k0 = steps[key]
                t0 = _time.perf_counter()
                for k in range(k0, k0 + n):
                    if pin.n:
                        setr(c, pin.vrs, pin.n, pin.values)
                    dostep(c, k * step, step, 1)
                    getr(c, pout.vrs, pout.n, pout.values)
                dt = _time.perf_counter() - t0
                steps[key] = k0 + n
                if r:
                    times[key].append(dt / n * 1e6)
    finally:
        for inst in insts.values():
            inst.free()
    iso = statistics.median(times["isolated"])
    inp = statistics.median(times["in_process"])
    return {"isolated_call_us": iso, "in_process_call_us": inp, "isolation_overhead_us": iso - inp,
            "calls_per_step": (1 if ins else 0) + 2}


if __name__ == "__main__":  # the child process
    sys.exit(_child_main(sys.argv[1:]))
