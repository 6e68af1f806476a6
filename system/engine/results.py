"""Observers, run statistics and atomic output files.

Every file heactv writes goes through this module: it is written under a temporary name in
its own folder (``.NAME.heactv-tmp-HOST-PID-TOKEN[.suffix]``) and renamed into place when
complete (:func:`atomic_write`, :func:`atomic_path`, :func:`staged_folder`), so a reader sees
the earlier file or the whole new one, never a part, and two processes writing the same path
leave a whole file of one of them.  A temporary file whose process is gone (SIGKILL) is
removed by the next write into that folder (:func:`remove_stale_temps`).  A target that
exists and is not a regular file (``/dev/null``, a terminal, a pipe) is written directly.

:class:`CsvObserver` writes the result CSV incrementally into such a temporary sibling: the
header first (``time`` then one column per recorded variable, named ``component.variable``),
one row per communication point, flushed every ``flush_every`` rows.  At the first row the
file is published under its name (a hard link to the temporary file, so that the rows so far
can be read while the run goes and survive SIGKILL), and at close it is renamed into place,
also after a failure or an interrupt.  A run that ends before its first row (refused or
failed at instantiation or initialization) leaves an earlier file of that name untouched.

:class:`MemoryObserver` keeps the recorded rows in memory (one float array); inside
with ``keep`` (``RunOptions(memory_columns=...)``) it keeps only those columns (the CLI keeps only what the
summary needs, so a run's memory is bounded by what it records, not by its length).
"""
from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import math
import os
import re
import secrets
import shutil
import socket
import stat
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

__all__ = ["CsvObserver", "StreamedCsv", "MemoryObserver", "RunResult", "read_csv", "atomic_write", "atomic_path",
           "staged_folder", "columns_read_by", "check_outputs", "check_output_folder", "remove_stale_temps",
           "temp_files", "TEMP_MARK"]


# ----------------------------------------------------------------------------------------
# atomic output files
# ----------------------------------------------------------------------------------------
#: the mark of heactv's temporary output names: ``.NAME.heactv-tmp-HOST-PID-TOKEN[.suffix]``
TEMP_MARK = ".heactv-tmp-"
_HOST = hashlib.sha256(socket.gethostname().encode("utf-8", "replace")).hexdigest()[:6]
_TEMP_RE = re.compile(r"^\..*\.heactv-tmp-([0-9a-f]{6})-(\d+)-[0-9a-f]{8}")


def _temp_sibling(target: Path) -> Path:
    """A fresh temporary name beside ``target`` keeping its suffix (savefig and pyarrow choose
    the format by it); at most ~130 characters whatever the target's name."""
    suffix = target.suffix if 0 < len(target.suffix) <= 16 else ""
    return target.with_name(f".{target.name[:80]}{TEMP_MARK}{_HOST}-{os.getpid()}-{secrets.token_hex(4)}{suffix}")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def temp_files(folder: str | os.PathLike) -> list[Path]:
    """heactv's temporary output files and folders in ``folder`` (any process's)."""
    try:
        with os.scandir(folder) as it:
            return sorted(Path(e.path) for e in it if e.name.startswith(".") and _TEMP_RE.match(e.name))
    except OSError:
        return []


def remove_stale_temps(folder: str | os.PathLike) -> int:
    """Remove the temporary outputs in ``folder`` left by processes of this host that are gone
    (killed while writing); returns how many.  Another host's are left alone."""
    n = 0
    for p in temp_files(folder):
        m = _TEMP_RE.match(p.name)
        if m is None or m.group(1) != _HOST:
            continue
        pid = int(m.group(2))
        if pid == os.getpid() or _alive(pid):
            continue
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
            n += 1
        except OSError:
            pass
    return n


def _target(path: str | os.PathLike) -> Path:
    """The file a write to ``path`` replaces (a symbolic link is written through; one to a
    device or pipe, such as /dev/stdout, is written directly)."""
    p = Path(path)
    if not p.is_symlink() or _special(p):
        return p
    r = Path(os.path.realpath(p))
    return r if r.parent.is_dir() else p


def _special(p: Path) -> bool:
    """True for an existing target that is not a regular file (a device, a pipe): written directly."""
    try:
        st = os.stat(p)
    except OSError:
        return False
    return not stat.S_ISREG(st.st_mode) and not stat.S_ISDIR(st.st_mode)


def _unlink(p: Path | None) -> None:
    if p is None:
        return
    try:
        p.unlink()
    except OSError:
        pass


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _commit(tmp: Path, target: Path) -> None:
    """Rename ``tmp`` onto ``target`` keeping an existing target's permission bits."""
    try:
        mode = stat.S_IMODE(os.stat(target).st_mode)
        os.chmod(tmp, mode)
    except OSError:
        pass
    os.replace(tmp, target)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix) for a writer that takes a file name
    (``savefig``, ``pyarrow``, ``export_ssp``); renamed onto ``path`` when the block ends
    normally, removed when it raises (also KeyboardInterrupt).  The folder is created."""
    target = _target(path)
    if _special(target):
        yield target
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(target.parent)
    tmp = _temp_sibling(target)
    try:
        yield tmp
        _commit(tmp, target)
    except BaseException:
        if tmp.is_dir() and not tmp.is_symlink():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            _unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", *, encoding: str | None = "utf-8",
                 newline: str | None = None) -> Iterator[Any]:
    """``open(path, mode)`` for writing, atomically: the file is written under a temporary
    name in its folder and renamed onto ``path`` when the block ends normally; when the block
    raises, ``path`` is untouched.  ``mode`` "w" or "wb"."""
    if "b" in mode:
        encoding = None
    with atomic_path(path) as tmp:
        with open(tmp, mode, encoding=encoding, newline=newline) as f:
            yield f


@contextlib.contextmanager
def staged_folder(folder: str | os.PathLike, *, keep_on_error: Callable[[Path], bool] | None = None
                  ) -> Iterator[Path]:
    """An empty temporary folder inside ``folder`` for writers that write several files
    (figures, reports); when the block ends normally each file is renamed into ``folder`` (at
    the same relative path), replacing a file of that name; when it raises only the files
    ``keep_on_error(path)`` accepts (whole ones, e.g. result CSVs committed by their writer) are
    moved, the rest is removed."""
    target = _target(folder)
    target.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(target)
    stage = _temp_sibling(target / "stage")
    stage.mkdir()
    ok = False
    try:
        yield stage
        ok = True
    finally:
        try:
            for src in sorted(p for p in stage.rglob("*") if p.is_file() and not p.is_symlink()):
                if _TEMP_RE.match(src.name):
                    continue   # a writer's own unfinished temporary file
                if not ok and (keep_on_error is None or not keep_on_error(src)):
                    continue
                dst = target / src.relative_to(stage)
                dst.parent.mkdir(parents=True, exist_ok=True)
                _commit(src, dst)
        finally:
            shutil.rmtree(stage, ignore_errors=True)


def staged_name(path: str | os.PathLike, stage: Path, folder: str | os.PathLike) -> Path:
    """Where a file written as ``path`` inside ``stage`` lands in ``folder``."""
    p = Path(path)
    try:
        return Path(folder) / p.relative_to(stage)
    except ValueError:
        return p


# ----------------------------------------------------------------------------------------
# output paths checked before any work
# ----------------------------------------------------------------------------------------
def _same(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.realpath(a) == os.path.realpath(b)


def _probe_folder(label: str, path: Path, folder: Path) -> None:
    """``folder`` (the nearest existing ancestor of an output) must be a writable folder."""
    q = folder
    while not q.exists():
        if q.parent == q:
            break
        q = q.parent
    if q.exists() and not q.is_dir():
        raise _usage(f"{label} {path}: {q} is not a folder")
    try:
        fd, name = _mkstemp(q)
    except OSError as exc:
        raise _usage(f"{label} {path}: cannot write in {q}: {exc.strerror or exc}") from None
    os.close(fd)
    _unlink(Path(name))


def _mkstemp(folder: Path) -> tuple[int, str]:
    name = folder / f".write-probe{TEMP_MARK}{_HOST}-{os.getpid()}-{secrets.token_hex(4)}"
    return os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), str(name)


def _usage(msg: str):
    from .errors import UsageError
    return UsageError(msg)


def check_outputs(outputs: Mapping[str, Any], inputs: Iterable[Any] = (), *,
                  folders: Mapping[str, Any] | None = None) -> None:
    """Check output paths before any work: ``outputs`` ``{label: file path or None}`` (label
    e.g. ``"--out"``) and ``folders`` ``{label: folder path or None}``.

    Raises
    ------
    UsageError
        An output file that is a folder, or not writable (a device that refuses writes, such
        as /dev/full); an output whose folder cannot be written; an output that is one of
        ``inputs`` (the system file, an FMU, a SPEC); two outputs that are the same path.
    """
    ins = [Path(p) for p in inputs if p not in (None, "", "-", "default")]
    files = {k: Path(v) for k, v in outputs.items() if v not in (None, "", "-")}
    dirs = {k: Path(v) for k, v in (folders or {}).items() if v not in (None, "", "-")}
    for label, d in dirs.items():
        if d.exists() and not d.is_dir():
            raise _usage(f"{label} {d}: is a file, not a folder")
        _probe_folder(label, d, d)
    for label, p in files.items():
        if p.is_dir():
            raise _usage(f"{label} {p}: is a folder; give a file name")
        t = _target(p)
        if _special(t):
            if not stat.S_ISCHR(os.stat(t).st_mode):
                continue   # a pipe or socket: not opened now (its reader would see an end)
            try:
                fd = os.open(t, os.O_WRONLY | os.O_NONBLOCK)
            except OSError as exc:
                raise _usage(f"{label} {p}: cannot write: {exc.strerror or exc}") from None
            try:
                os.write(fd, b"")
            except OSError as exc:
                raise _usage(f"{label} {p}: cannot write: {exc.strerror or exc}") from None
            finally:
                os.close(fd)
            continue
        if t.exists() and not os.access(t, os.W_OK):
            raise _usage(f"{label} {p}: the file is not writable")
        _probe_folder(label, p, t.parent)
    for label, p in {**files, **dirs}.items():
        for q in ins:
            if _same(p, q):
                raise _usage(f"{label} {p}: is an input of this command; give another name")
    items = [*files.items(), *dirs.items()]
    for i, (la, a) in enumerate(items):
        for lb, b in items[i + 1:]:
            if _same(a, b) and not _special(_target(a)):
                raise _usage(f"{la} and {lb} are the same path ({a}); give two names")


def check_output_folder(label: str, folder: Any, inputs: Iterable[Any] = ()) -> None:
    """:func:`check_outputs` for one output folder."""
    check_outputs({}, inputs, folders={label: folder})


# ----------------------------------------------------------------------------------------
# observers
# ----------------------------------------------------------------------------------------
def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    if isinstance(v, bool):
        return "1" if v else "0"
    return str(v)


class StreamedCsv:
    """A CSV file written row by row into a temporary sibling of ``path``: readable under its
    name from the first row on (a hard link to the temporary file, so the rows so far survive
    SIGKILL; where hard links are refused the file appears at close) and renamed onto ``path``
    at :meth:`close`, also after a failure or an interrupt.  Closed without a row, it leaves an
    earlier file of that name untouched (``keep_empty=True``: the header is written anyway).
    Each row is flushed as one write, every ``flush_every`` rows."""

    def __init__(self, path: str | os.PathLike, header: Sequence[str], flush_every: int = 1,
                 keep_empty: bool = False):
        self.path = Path(path)
        self._target = _target(self.path)
        self.flush_every = max(1, int(flush_every))
        self.keep_empty = keep_empty
        self._tmp: Path | None = None
        self._published = False
        if self._target.is_dir():
            raise IsADirectoryError(f"{self.path}: is a folder")
        if _special(self._target):
            self._f: io.TextIOWrapper | None = open(self._target, "w", newline="", encoding="utf-8")
        else:
            self._target.parent.mkdir(parents=True, exist_ok=True)
            remove_stale_temps(self._target.parent)
            self._tmp = _temp_sibling(self._target)
            self._f = open(self._tmp, "w", newline="", encoding="utf-8")
        self._w = csv.writer(self._f)
        self._w.writerow(list(header))
        self._pending = 0
        self.rows = 0

    @property
    def temp_path(self) -> Path | None:
        """The file being written (None: written directly, e.g. /dev/null)."""
        return self._tmp

    def writerow(self, cells: Sequence[Any]) -> None:
        if self._f is None:
            return
        self._w.writerow(cells)
        self.rows += 1
        self._pending += 1
        if self._pending >= self.flush_every or not self._published:
            self._f.flush()
            self._pending = 0
            if not self._published:
                self._publish()

    def _publish(self) -> None:
        self._published = True
        if self._tmp is None:
            return
        link = _temp_sibling(self._target)
        try:
            os.link(self._tmp, link)
            os.replace(link, self._target)
        except OSError:
            _unlink(link)

    def flush(self) -> None:
        if self._f is not None:
            self._f.flush()

    def close(self) -> None:
        """Flush and close; renamed onto the target when it holds a row (or ``keep_empty``), else
        removed (the target untouched).  Idempotent."""
        if self._f is None:
            return
        f, self._f = self._f, None
        try:
            f.flush()
        finally:
            f.close()
            if self._tmp is not None:
                if not (self.rows or self.keep_empty):
                    _unlink(self._tmp)
                elif self._published and _same_file(self._tmp, self._target):
                    _unlink(self._tmp)   # the target is this file already (rename would do nothing)
                else:
                    _commit(self._tmp, self._target)

    def __enter__(self) -> "StreamedCsv":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class CsvObserver(StreamedCsv):
    """The result CSV of a run (a :class:`StreamedCsv`): the header ``time`` then one column per
    recorded variable (``component.variable``), one row per communication point."""

    def __init__(self, path: str | os.PathLike, columns: Sequence[str], flush_every: int = 1):
        self.columns = ["time", *columns]
        super().__init__(path, self.columns, flush_every)

    def write(self, t: float, values: Sequence[Any]) -> None:
        self.writerow([_fmt(t), *(_fmt(v) for v in values)])


def columns_read_by(fn: Callable[[Mapping[str, Any]], Any]) -> frozenset[str]:
    """The columns ``fn({column: array})`` reads (``get``, ``[]``, ``in``), found by calling it
    once on a probe that answers every name with a short array; ``time`` always.  As
    ``RunOptions(memory_columns=...)``, a run keeps only what a summary function needs."""
    import numpy as np
    asked: set[str] = {"time"}

    class _Probe(dict):
        def get(self, key, default=None):
            asked.add(key)
            return np.array([0.0, 1.0, 2.0])

        def __getitem__(self, key):
            return self.get(key)

        def __contains__(self, key):
            asked.add(key)
            return True

    fn(_Probe())
    return frozenset(asked)


class MemoryObserver:
    """Keeps rows in memory; :meth:`column` returns one variable as a float array.

    Numbers are stored in one flat float array (8 bytes a value); a row holding a value that
    is not a number (an FMI String) switches to lists.  ``keep``: the columns to keep (default
    every column)."""

    def __init__(self, columns: Sequence[str], keep: Iterable[str] | None = None):
        self.columns = ["time", *columns]
        keep_set = frozenset(keep) if keep is not None else None
        self._index = [i for i, c in enumerate(columns) if keep_set is None or c in keep_set]
        #: the columns kept (``time`` first)
        self.kept = ["time", *(columns[i] for i in self._index)]
        self._pos = {c: j for j, c in enumerate(self.kept)}
        self._all = len(self._index) == len(columns)
        self._n = len(self.kept)
        self._flat = array("d")
        self._lists: list[list[Any]] | None = None

    def write(self, t: float, values: Sequence[Any]) -> None:
        row = values if self._all else [values[i] for i in self._index]
        if self._lists is None:
            n0 = len(self._flat)
            try:
                self._flat.append(t)
                self._flat.extend(row)
                return
            except (TypeError, OverflowError):
                del self._flat[n0:]
                n = self._n
                self._lists = [list(self._flat[k:k + n]) for k in range(0, len(self._flat), n)]
                self._flat = array("d")
        self._lists.append([t, *row])

    def __len__(self) -> int:
        return len(self._lists) if self._lists is not None else len(self._flat) // self._n

    @property
    def nbytes(self) -> int:
        """Bytes of the stored numbers (8 a value; 0 once switched to lists)."""
        return 0 if self._lists is not None else self._flat.itemsize * len(self._flat)

    @property
    def times(self) -> list[float]:
        return self.column("time").tolist()

    @property
    def rows(self) -> list[list[Any]]:
        if self._lists is not None:
            return [r[1:] for r in self._lists]
        n = self._n
        return [list(self._flat[k + 1:k + n]) for k in range(0, len(self._flat), n)]

    def column(self, name: str):
        import numpy as np
        j = self._pos.get(name)
        if j is None:
            if name in self.columns:
                raise KeyError(f"column {name!r} was recorded but not kept in memory")
            raise KeyError(f"no column {name!r}")
        if self._lists is not None:
            return np.array([r[j] for r in self._lists], dtype=float)
        return np.frombuffer(self._flat, dtype=float).reshape(-1, self._n)[:, j].copy()

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


@dataclass
class RunResult:
    """What a run returns (also on failure, via :attr:`SimulationError.result`)."""
    status: str = "not started"    # "completed", "stopped" (condition met), "failed", "interrupted"
    reason: str = ""
    steps: int = 0                 # base communication steps completed
    start_time: float = 0.0
    end_time: float = 0.0
    wall_time_s: float = 0.0
    #: wall time spent in fmi2DoStep per component [s]
    dostep_time_s: dict[str, float] = field(default_factory=dict)
    #: number of fmi2DoStep calls per component (including loop iterations)
    dosteps: dict[str, int] = field(default_factory=dict)
    loop_iterations: int = 0
    csv_path: Path | None = None
    columns: list[str] = field(default_factory=list)
    memory: MemoryObserver | None = None
    warnings: list[str] = field(default_factory=list)
    #: the adaptive step's counts and history (``accepted``, ``rejected``, ``discards``,
    #: ``forced``, ``history``, ``rejections``); None for a fixed step
    adaptive: dict[str, Any] | None = None
    #: real-time pacing (``factor``, ``points``, ``overruns``, ``worst_lateness_s``); None unpaced
    realtime: dict[str, Any] | None = None

    def column(self, name: str):
        """A recorded column as a numpy array (needs ``keep_in_memory=True``)."""
        if self.memory is None:
            raise ValueError("the results were not kept in memory; read the CSV with read_csv")
        return self.memory.column(name)

    def kept_columns(self) -> list[str]:
        """The columns :meth:`column` can return (``time`` first); empty without memory."""
        return [] if self.memory is None else list(self.memory.kept)


def read_csv(path: str | os.PathLike) -> dict[str, "Any"]:
    """Read a result CSV into ``{column: numpy array}``."""
    import numpy as np
    with open(path, newline="", encoding="utf-8") as f:
        r = csv.reader(f)
        header = next(r)
        rows = [row for row in r if row]
    data = np.array([[float(x) for x in row] for row in rows], dtype=float).reshape(len(rows), len(header))
    return {h: data[:, i] for i, h in enumerate(header)}
