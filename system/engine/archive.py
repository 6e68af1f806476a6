"""Reading FMU and SSP archives safely, and where their members are extracted to.

One extraction path for both kinds of archive (docs/reliability.md, "Archives, the extraction
cache and file names"):

* :class:`Archive` opens a zip, refuses a member name that points outside the archive (zip
  slip: checked once, here, for every member), and extracts *only the members asked for*,
  member by member: before writing anything it refuses an encrypted member, an unsupported
  compression method, and members whose declared count, total size or compression ratio
  exceed the limits (:class:`Limits`, raised with ``HEACTV_ARCHIVE_MAX_*``); while writing it
  counts the bytes actually produced, so a header that lies about a size cannot fill the disk.
  Every refusal is one :class:`~.errors.FMUFileError` / :class:`~.errors.SystemDescriptionError`
  line naming the archive and the member.
* :func:`extract_cached`: an archive is extracted once per *content* into a cache folder
  named by its SHA-256: FMUs in ``~/.cache/heactv/fmus/<sha256>/``, SSPs (their structure and
  what it references) in ``~/.cache/heactv/ssp/<sha256>/`` (``$XDG_CACHE_HOME/heactv`` when
  set; ``HEACTV_CACHE_DIR`` replaces both), created atomically (extracted and checked in a
  temporary sibling, then renamed) and reused by later runs and by every load of identical
  bytes in this process: one folder per content, so a pythonfmu binary is loaded once
  whatever the number and names of its copies.  The folder's name is the hash, never the
  file's name, so any file name works.
* The extraction folder must read back from its ``file:`` URI the way pythonfmu 0.7 decodes
  it: fmpy passes ``Path(unzip_dir, "resources").as_uri()`` (RFC 8089, percent-encoded) and
  pythonfmu's ``CppfmuInstantiateSlave`` only turns ``%20`` back into a space, so a folder
  with any other escaped character (``ü``, ``#``, ``%``, ``&``...) makes it look for its Python
  script in a folder that does not exist, and its failure path then crashes the process
  (exit 139).  :func:`uri_safe` checks exactly that; a cache folder that fails it is not used.
* :func:`process_dir`: this process's private temporary folder, used only when the cache
  cannot be (not writable, or a path :func:`uri_safe` refuses), marked with its owner (pid,
  start time, pid namespace, host) and removed by :func:`cleanup` (registered with
  :mod:`atexit`; a program that ends with ``os._exit`` or on a signal calls it itself).
  Folders whose owner process is gone (a killed run) are removed by the next process that
  loads an archive, as are cache entries not used for ``HEACTV_CACHE_MAX_AGE_DAYS`` (default
  30) days.
"""
from __future__ import annotations

import atexit
import contextlib
import hashlib
import json
import os
import posixpath
import re
import secrets
import shutil
import socket
import tempfile
import threading
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, TypeVar

from ...components.errors import HeactvError
from .errors import UsageError

__all__ = ["Limits", "Archive", "extract_cached", "content_digest", "atomic_dir", "uri_safe",
           "cache_root", "process_dir", "cleanup", "extraction_folders", "stats",
           "ENV_MAX_BYTES", "ENV_MAX_MEMBERS", "ENV_MAX_RATIO", "ENV_CACHE_DIR", "ENV_CACHE_MAX_AGE"]

T = TypeVar("T")

ENV_MAX_BYTES = "HEACTV_ARCHIVE_MAX_BYTES"
ENV_MAX_MEMBERS = "HEACTV_ARCHIVE_MAX_MEMBERS"
ENV_MAX_RATIO = "HEACTV_ARCHIVE_MAX_RATIO"
ENV_CACHE_DIR = "HEACTV_CACHE_DIR"
ENV_CACHE_MAX_AGE = "HEACTV_CACHE_MAX_AGE_DAYS"

#: defaults of :class:`Limits` (docs/reliability.md)
DEFAULT_MAX_BYTES = 1 << 30        # 1 GiB of extracted members per archive
DEFAULT_MAX_MEMBERS = 10_000       # extracted members per archive
DEFAULT_MAX_RATIO = 200.0          # uncompressed / compressed size of one member ...
RATIO_MIN_BYTES = 1 << 20          # ... checked for members above 1 MiB (small XML compresses well)
DEFAULT_CACHE_MAX_AGE_DAYS = 30.0

#: written last into an extraction folder: its presence means "complete"
MANIFEST = ".heactv-extraction.json"
#: who owns a temporary folder (pid, start time, pid namespace, host)
OWNER = ".heactv-owner"
LAYOUT = 1                          # what an FMU extraction holds; a change re-extracts

_CHUNK = 1 << 20
_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate"}
try:
    import bz2  # noqa: F401
    _METHODS[zipfile.ZIP_BZIP2] = "bzip2"
except ImportError:  # pragma: no cover
    pass
try:
    import lzma  # noqa: F401
    _METHODS[zipfile.ZIP_LZMA] = "lzma"
except ImportError:  # pragma: no cover
    pass
_METHOD_NAMES = {1: "shrink", 2: "reduce", 3: "reduce", 4: "reduce", 5: "reduce", 6: "implode",
                 9: "deflate64", 10: "PKWARE implode", 12: "bzip2", 14: "lzma", 18: "IBM TERSE",
                 19: "IBM LZ77", 20: "zstd (old id)", 93: "zstd", 94: "MP3", 95: "xz", 96: "JPEG",
                 97: "WavPack", 98: "PPMd", 99: "AES encryption"}


# ----------------------------------------------------------------------------------------
# limits
# ----------------------------------------------------------------------------------------
_SIZE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([kmgt]?)(?:i?b)?\s*$", re.IGNORECASE)
_NUMBER = re.compile(r"^\s*(\d+(?:\.\d+)?)()\s*$")


def _env_number(name: str, default: float, *, size: bool = False) -> float:
    """A positive number from the environment variable ``name`` (``default`` when unset); with
    ``size``, an optional K/M/G/T suffix (powers of 1024, e.g. ``4G``)."""
    raw = os.environ.get(name)
    if raw is None or not raw.strip():
        return default
    m = (_SIZE if size else _NUMBER).match(raw)
    value = float(m.group(1)) * (1024 ** ("kmgt".find(m.group(2).lower()) + 1)
                                 if size and m.group(2) else 1) if m else 0.0
    if not value > 0:
        raise UsageError(f"{name}={raw!r}: not a positive number"
                         + (" of bytes (e.g. 4294967296 or 4G)" if size else ""))
    return value


@dataclass(frozen=True)
class Limits:
    """What one archive may make heactv extract (the members it uses, not the others).

    ``max_bytes``: total uncompressed size; ``max_members``: number of members;
    ``max_ratio``: uncompressed / compressed size of one member larger than
    :data:`RATIO_MIN_BYTES`.  :meth:`from_env` reads ``HEACTV_ARCHIVE_MAX_BYTES`` (bytes, or
    with a K/M/G/T suffix, powers of 1024), ``HEACTV_ARCHIVE_MAX_MEMBERS`` and
    ``HEACTV_ARCHIVE_MAX_RATIO``.
    """
    max_bytes: int = DEFAULT_MAX_BYTES
    max_members: int = DEFAULT_MAX_MEMBERS
    max_ratio: float = DEFAULT_MAX_RATIO

    @classmethod
    def from_env(cls) -> "Limits":
        return cls(max_bytes=int(_env_number(ENV_MAX_BYTES, DEFAULT_MAX_BYTES, size=True)),
                   max_members=int(_env_number(ENV_MAX_MEMBERS, DEFAULT_MAX_MEMBERS)),
                   max_ratio=_env_number(ENV_MAX_RATIO, DEFAULT_MAX_RATIO))


# ----------------------------------------------------------------------------------------
# one archive
# ----------------------------------------------------------------------------------------
def _normalized(name: str) -> str | None:
    """The member's path inside the archive, or None when it points outside it (absolute,
    a drive, ``..`` above the top, a NUL byte)."""
    if not name or "\x00" in name or name.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", name):
        return None
    n = posixpath.normpath(name)
    if n == ".." or n.startswith("../") or posixpath.isabs(n):
        return None
    return "" if n == "." else n


class Archive:
    """A zip archive read member by member within :class:`Limits`.

    ``error`` is the exception class of every refusal (FMUFileError for an FMU,
    SystemDescriptionError for an SSP); ``kind`` names the archive in messages ("an FMU",
    "an SSP archive").  Opening refuses a file that is not a zip and any member whose name
    points outside the archive, used or not.  The budget of :meth:`extract` is the archive's:
    several calls (an SSP's structure first, then what it references) share one limit.
    """

    def __init__(self, path: str | os.PathLike, *, error: type[HeactvError], kind: str,
                 limits: Limits | None = None):
        self.path = Path(path)
        self.error = error
        self.kind = kind
        self.limits = limits if limits is not None else Limits.from_env()
        self._bytes = 0
        self._members = 0
        #: normalized name -> size of every member extracted so far
        self.extracted: dict[str, int] = {}
        try:
            if not zipfile.is_zipfile(self.path):
                raise error(f"{self.path}: not {kind} (not a zip archive)")
            self._zip = zipfile.ZipFile(self.path)
        except zipfile.BadZipFile as exc:
            raise error(f"{self.path}: not {kind} ({exc})") from None
        except OSError as exc:
            raise error(f"{self.path}: cannot read {kind}: {exc.strerror or exc}") from None
        self.infos = self._zip.infolist()
        #: normalized member name -> ZipInfo (the last one of a repeated name, like zipfile)
        self.members: dict[str, zipfile.ZipInfo] = {}
        for info in self.infos:
            n = _normalized(info.filename)
            if n is None:
                self._zip.close()
                raise error(f"{self.path}: archive member {info.filename!r} points outside the archive")
            if n:
                self.members[n] = info

    # -- context manager ----------------------------------------------------------------
    def close(self) -> None:
        self._zip.close()

    def __enter__(self) -> "Archive":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def extracted_bytes(self) -> int:
        """Bytes extracted so far (counted while writing)."""
        return self._bytes

    @property
    def names(self) -> list[str]:
        """Normalized names of the files (not folders) in the archive."""
        return [n for n, i in self.members.items() if not i.is_dir()]

    def select(self, wanted: Callable[[str], bool]) -> list[str]:
        """Names of the files for which ``wanted(name)`` is true."""
        return [n for n in self.names if wanted(n)]

    # -- checks -------------------------------------------------------------------------
    def _member_error(self, name: str, text: str) -> HeactvError:
        return self.error(f"{self.path}: member {name!r} {text}")

    def _check_members(self, names: list[str]) -> list[zipfile.ZipInfo]:
        lim = self.limits
        infos = []
        for n in names:
            info = self.members.get(n)
            if info is None:
                raise self.error(f"{self.path}: no member {n!r} in the archive")
            if info.flag_bits & 0x1:
                raise self._member_error(n, "is encrypted; heactv reads unencrypted archives only")
            if info.compress_type not in _METHODS:
                label = _METHOD_NAMES.get(info.compress_type, "unknown")
                raise self._member_error(
                    n, f"uses compression method {info.compress_type} ({label}), which heactv cannot "
                       f"read (supported: {', '.join(_METHODS.values())})")
            if info.file_size > RATIO_MIN_BYTES:
                ratio = info.file_size / max(info.compress_size, 1)
                if ratio > lim.max_ratio:
                    raise self._member_error(
                        n, f"declares {info.file_size} bytes compressed into {info.compress_size} "
                           f"(ratio {ratio:.0f}, limit {lim.max_ratio:g}): refused as a possible zip bomb "
                           f"({ENV_MAX_RATIO} raises the limit)")
            infos.append(info)
        members = self._members + len(infos)
        if members > lim.max_members:
            raise self.error(f"{self.path}: {members} members to extract, more than the limit of "
                             f"{lim.max_members} ({ENV_MAX_MEMBERS} raises it)")
        total = self._bytes + sum(i.file_size for i in infos)
        if total > lim.max_bytes:
            big = max(infos, key=lambda i: i.file_size)
            raise self.error(f"{self.path}: the members to extract declare {total} bytes, more than the "
                             f"limit of {lim.max_bytes} ({ENV_MAX_BYTES} raises it); the largest is "
                             f"{big.filename!r} ({big.file_size} bytes)")
        return infos

    # -- extraction ---------------------------------------------------------------------
    def extract(self, dest: str | os.PathLike, names: Iterable[str]) -> None:
        """Extract the members ``names`` (normalized names) into ``dest``, after checking them
        all; ``dest`` should be a private folder (e.g. :func:`atomic_dir`'s): on an error it
        may hold some of them."""
        dest = Path(dest)
        names = list(dict.fromkeys(names))
        infos = self._check_members(names)
        root = os.path.realpath(dest)
        lim = self.limits
        for n, info in zip(names, infos):
            target = Path(dest, *n.split("/"))
            real = os.path.realpath(target)
            if real != root and not real.startswith(root + os.sep):  # pragma: no cover - belt and braces
                raise self.error(f"{self.path}: archive member {info.filename!r} points outside the archive")
            try:
                target.parent.mkdir(parents=True, exist_ok=True)
                out = open(target, "wb")
            except OSError as exc:
                raise self._write_error(n, dest, exc) from None
            with out:
                written = 0
                for chunk in self._chunks(n, info):
                    written += len(chunk)
                    if written > info.file_size:
                        raise self._member_error(n, f"holds more data than its header declares "
                                                    f"({info.file_size} bytes): refused")
                    if self._bytes + written > lim.max_bytes:
                        raise self.error(f"{self.path}: extracting member {n!r} exceeds the limit of "
                                         f"{lim.max_bytes} bytes ({ENV_MAX_BYTES} raises it)")
                    if written > RATIO_MIN_BYTES and written / max(info.compress_size, 1) > lim.max_ratio:
                        raise self._member_error(n, f"expands more than {lim.max_ratio:g} times: refused "
                                                    f"as a possible zip bomb ({ENV_MAX_RATIO} raises the limit)")
                    try:
                        out.write(chunk)
                    except OSError as exc:
                        raise self._write_error(n, dest, exc) from None
            self._bytes += written
            self._members += 1
            self.extracted[n] = written

    def _write_error(self, name: str, dest: Path, exc: OSError) -> HeactvError:
        return self.error(f"{self.path}: cannot extract member {name!r} into {dest}: {exc.strerror or exc}")

    def _chunks(self, name: str, info: zipfile.ZipInfo) -> Iterator[bytes]:
        """The member's bytes, decompressed, chunk by chunk (zipfile stops at the declared size
        and checks the CRC at the end); a read failure is one line naming the member."""
        try:
            with self._zip.open(info) as src:
                while True:
                    chunk = src.read(_CHUNK)
                    if not chunk:
                        return
                    yield chunk
        except NotImplementedError as exc:   # zipfile: compression method not supported
            raise self._member_error(name, f"cannot be read: {exc}") from None
        except RuntimeError as exc:          # zipfile: encrypted, password required
            raise self._member_error(name, f"cannot be read: {exc}") from None
        except HeactvError:
            raise
        except GeneratorExit:
            raise
        except Exception as exc:             # BadZipFile (bad CRC), EOFError, zlib.error, lzma, bz2 ...
            raise self._member_error(name, f"is corrupt ({type(exc).__name__}: {exc})") from None


# ----------------------------------------------------------------------------------------
# owners of temporary folders; this process's folder; cleanup
# ----------------------------------------------------------------------------------------
_LOCK = threading.RLock()
_OWNED: list[tuple[int, Path]] = []       # (pid, folder) this process removes at exit
_PROC_DIR: tuple[int, Path] | None = None
_SWEPT: set[tuple[int, str]] = set()      # (pid, base folder) scanned for stale folders
_PROC_NAME = re.compile(r"^heactv-(\d+)-[0-9a-f]+$")
_TMP_NAME = re.compile(r"^\.(?:tmp|trash)-(\d+)-[0-9a-f]+$")
_STALE_UNMARKED_S = 24 * 3600.0


def _proc_start(pid: int) -> str | None:
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        return fields[19].decode() if fields[0] != b"Z" else "zombie"
    except (OSError, IndexError):
        return None


def _pid_ns() -> int | None:
    try:
        return os.stat("/proc/self/ns/pid").st_ino
    except OSError:
        return None


def _owner() -> dict[str, Any]:
    return {"pid": os.getpid(), "start": _proc_start(os.getpid()), "ns": _pid_ns(),
            "host": socket.gethostname()}


def _write_owner(folder: Path) -> None:
    (folder / OWNER).write_text(json.dumps(_owner()))


def _owner_gone(folder: Path, pid_from_name: int) -> bool:
    """True when the process that made ``folder`` certainly no longer runs."""
    try:
        owner = json.loads((folder / OWNER).read_text())
        pid = int(owner["pid"])
    except (OSError, ValueError, KeyError, TypeError):
        # no readable marker: only a folder abandoned long ago (a process dies between its
        # mkdir and the marker, or an old cache temporary whose marker was taken out)
        try:
            old = time.time() - folder.stat().st_mtime > _STALE_UNMARKED_S
        except OSError:
            return False
        return old and pid_from_name != os.getpid()
    if owner.get("host") != socket.gethostname():
        return False                     # another machine (shared folder): not ours to judge
    ns = _pid_ns()
    if owner.get("ns") is not None and ns is not None and owner["ns"] != ns:
        return False                     # another pid namespace (container): cannot tell
    if pid == os.getpid():
        return owner.get("start") != _proc_start(pid)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        pass                             # alive, someone else's
    except OSError:  # pragma: no cover
        return False
    start = _proc_start(pid)
    if start == "zombie":
        return True
    return start is not None and owner.get("start") is not None and start != owner["start"]


def _remove(folder: Path) -> None:
    shutil.rmtree(folder, ignore_errors=True)


def _sweep(base: Path, pattern: re.Pattern) -> None:
    """Remove the folders in ``base`` named like ``pattern`` whose owner is gone (once per
    process and base)."""
    key = (os.getpid(), str(base))
    if key in _SWEPT:
        return
    _SWEPT.add(key)
    try:
        entries = list(os.scandir(base))
    except OSError:
        return
    for e in entries:
        m = pattern.match(e.name)
        if m and e.is_dir(follow_symlinks=False) and _owner_gone(Path(e.path), int(m.group(1))):
            _remove(Path(e.path))


def _owned_dir(base: Path) -> Path:
    """A new folder ``base/heactv-<pid>-<token>`` owned by this process (removed by cleanup)."""
    _sweep(base, _PROC_NAME)
    base.mkdir(parents=True, exist_ok=True)
    d = base / f"heactv-{os.getpid()}-{secrets.token_hex(4)}"
    d.mkdir(mode=0o700)
    _write_owner(d)
    _OWNED.append((os.getpid(), d))
    return d


def process_dir() -> Path:
    """This process's private temporary folder (in :func:`tempfile.gettempdir`), created on
    first use; :func:`cleanup` removes it."""
    global _PROC_DIR
    with _LOCK:
        if _PROC_DIR is None or _PROC_DIR[0] != os.getpid() or not _PROC_DIR[1].is_dir():
            _PROC_DIR = (os.getpid(), _owned_dir(Path(tempfile.gettempdir())))
        return _PROC_DIR[1]


def cleanup() -> None:
    """Remove this process's temporary folders: unpacked SSPs, FMUs extracted outside the
    cache, unfinished extractions.  The cache itself stays.  Safe to call more than once, from
    a signal handler (the CLI's SIGTERM/SIGHUP handlers) and in a forked child (which removes
    only its own folders); registered with :mod:`atexit`.  An FMU whose folder was removed is
    extracted again by its next :func:`~.fmu.load_fmu`; a system read from an ``.ssp`` before
    refers to removed files (read it again)."""
    global _PROC_DIR
    pid = os.getpid()
    mine = [d for p, d in list(_OWNED) if p == pid]
    for d in mine:
        _remove(d)
    _OWNED[:] = [(p, d) for p, d in _OWNED if p != pid]
    if _PROC_DIR is not None and _PROC_DIR[0] == pid:
        _PROC_DIR = None
    for key, (folder, _result) in list(_LOADED.items()):
        if not folder.is_dir():
            _LOADED.pop(key, None)


atexit.register(cleanup)


@contextlib.contextmanager
def atomic_dir(final: Path) -> Iterator[Path]:
    """Fill a temporary sibling of ``final`` (yielded), then rename it to ``final``: the folder
    appears whole or not at all.  On an exception the sibling is removed; when ``final``
    appeared meanwhile (another process, same content), the sibling is dropped for it."""
    parent = final.parent
    parent.mkdir(parents=True, exist_ok=True)
    _sweep(parent, _TMP_NAME)
    tmp = parent / f".tmp-{os.getpid()}-{secrets.token_hex(4)}"
    tmp.mkdir(mode=0o700)
    _write_owner(tmp)
    _OWNED.append((os.getpid(), tmp))
    try:
        yield tmp
        (tmp / OWNER).unlink(missing_ok=True)
        os.chmod(tmp, 0o755)
        try:
            os.rename(tmp, final)
        except OSError:
            if not final.is_dir():
                raise
            _remove(tmp)          # someone else made it first
    except BaseException:
        _remove(tmp)
        raise
    finally:
        with _LOCK:
            _OWNED[:] = [(p, d) for p, d in _OWNED if d != tmp]


def _evict(folder: Path) -> None:
    """Take a cache entry out of use: renamed away first (never half-deleted under its name)."""
    trash = folder.parent / f".trash-{os.getpid()}-{secrets.token_hex(4)}"
    try:
        os.rename(folder, trash)
    except OSError:
        return
    _write_owner_quiet(trash)
    _remove(trash)


def _write_owner_quiet(folder: Path) -> None:
    try:
        _write_owner(folder)
    except OSError:
        pass


# ----------------------------------------------------------------------------------------
# the content-addressed cache
# ----------------------------------------------------------------------------------------
_LOADED: dict[tuple[str, str], tuple[Path, Any]] = {}   # (section, sha256) -> (folder, check result)
_STATS = {"extracted": 0, "reused": 0}
_ROOT: tuple[int, tuple, Path | None] | None = None      # (pid, environment, cache base)
_PRUNED: set[tuple[int, str]] = set()


def uri_safe(folder: str | os.PathLike) -> bool:
    """True when ``folder/resources`` reads back from its ``file:`` URI the way pythonfmu 0.7
    decodes it (only ``%20`` unescaped, then the ``file://`` prefix dropped): the folder's
    path needs no escaping but for spaces.  fmpy builds the URI (``Path.as_uri()``, RFC 8089)."""
    res = Path(folder, "resources")
    if not res.is_absolute():
        return False
    try:
        uri = res.as_uri()
    except ValueError:  # pragma: no cover
        return False
    if os.name == "nt":  # pragma: no cover - pythonfmu drops "file:///" on Windows
        return uri.replace("%20", " ")[8:] == res.as_posix()
    return uri.replace("%20", " ")[7:] == str(res)


def _env_key() -> tuple:
    return tuple(os.environ.get(k) for k in (ENV_CACHE_DIR, "XDG_CACHE_HOME", "HOME"))


def _usable(root: Path) -> bool:
    if not uri_safe(root / "fmus" / ("0" * 64)):
        return False
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(root, os.W_OK | os.X_OK)


def _cache_base() -> Path | None:
    """``$HEACTV_CACHE_DIR``, else ``$XDG_CACHE_HOME/heactv``, else ``~/.cache/heactv``; None
    when it cannot be used."""
    global _ROOT
    with _LOCK:
        env = _env_key()
        if _ROOT is not None and _ROOT[0] == os.getpid() and _ROOT[1] == env:
            return _ROOT[2]
        explicit = os.environ.get(ENV_CACHE_DIR)
        if explicit:
            base = Path(os.path.abspath(os.path.expanduser(explicit)))
            if not _usable(base):
                raise UsageError(f"{ENV_CACHE_DIR}={explicit!r}: cannot use {base} for the extraction cache: "
                                 + ("a pythonfmu FMU cannot find its resources under a path with "
                                    "characters other than letters, digits, '-._~/' and spaces"
                                    if not uri_safe(base / "fmus" / ("0" * 64)) else "not a writable folder"))
        else:
            xdg = os.environ.get("XDG_CACHE_HOME")
            try:
                home = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".cache"
            except (RuntimeError, KeyError):  # no home folder
                home = None
            base = home / "heactv" if home is not None else None
            if base is not None and not _usable(base):
                base = None
        _ROOT = (os.getpid(), env, base)
        return base


def cache_root(section: str = "fmus") -> Path | None:
    """The cache folder of ``section`` ("fmus": extracted FMUs, "ssp": unpacked SSPs):
    ``$HEACTV_CACHE_DIR/<section>``, else ``$XDG_CACHE_HOME/heactv/<section>``, else
    ``~/.cache/heactv/<section>``; None when that cannot be used (not writable, or a path
    pythonfmu cannot read back from a URI: see :func:`uri_safe`), and then archives are
    extracted in :func:`process_dir` (or another temporary folder) for this process only.

    Raises
    ------
    UsageError
        ``HEACTV_CACHE_DIR`` is set and cannot be used.
    """
    base = _cache_base()
    return base / section if base is not None else None


_FALLBACK: dict[tuple[int, str], Path] = {}


def _fallback_root(path: Path, section: str, error: type[HeactvError]) -> Path:
    """A folder of this process's when the cache cannot be used: in :func:`process_dir`, else
    in /tmp or /var/tmp, whichever pythonfmu can read back from a URI."""
    tmp = Path(tempfile.gettempdir())
    bases = list(dict.fromkeys([tmp] + ([Path("/tmp"), Path("/var/tmp")] if os.name != "nt" else [])))
    for base in bases:
        if not (uri_safe(base / "heactv-0-0" / "fmus" / ("0" * 64)) and os.access(base, os.W_OK | os.X_OK)):
            continue
        if base == tmp:
            return process_dir() / section
        with _LOCK:
            key = (os.getpid(), str(base))
            if key not in _FALLBACK or not _FALLBACK[key].is_dir():
                _FALLBACK[key] = _owned_dir(base)
            return _FALLBACK[key] / section
    raise error(f"{path}: no folder to extract into whose path a pythonfmu FMU can read back from its "
                f"resource URI (tried {', '.join(map(str, bases))}: letters, digits, '-._~/' and spaces "
                f"only); set {ENV_CACHE_DIR} to such a folder")


def _prune(root: Path) -> None:
    """Remove cache entries not used for HEACTV_CACHE_MAX_AGE_DAYS days (once per process)."""
    key = (os.getpid(), str(root))
    if key in _PRUNED:
        return
    _PRUNED.add(key)
    max_age = _env_number(ENV_CACHE_MAX_AGE, DEFAULT_CACHE_MAX_AGE_DAYS) * 86400.0
    now = time.time()
    try:
        entries = list(os.scandir(root))
    except OSError:
        return
    for e in entries:
        if re.fullmatch(r"[0-9a-f]{64}", e.name) and e.is_dir(follow_symlinks=False):
            try:
                used = os.stat(os.path.join(e.path, MANIFEST)).st_mtime
            except OSError:
                try:
                    used = e.stat().st_mtime
                except OSError:
                    continue
            if now - used > max_age:
                _evict(Path(e.path))


def content_digest(path: str | os.PathLike, error: type[HeactvError] = HeactvError) -> str:
    """SHA-256 of the file's bytes (hex)."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(_CHUNK), b""):
                h.update(chunk)
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    return h.hexdigest()


def _manifest_ok(folder: Path, digest: str) -> bool:
    """The folder is a complete extraction of ``digest``: its manifest says so and every file
    it lists is there with its size (a folder damaged after the fact is extracted again)."""
    try:
        m = json.loads((folder / MANIFEST).read_text())
        if not (isinstance(m, dict) and m.get("layout") == LAYOUT and m.get("sha256") == digest):
            return False
        return all(os.stat(os.path.join(folder, *n.split("/"))).st_size == size
                   for n, size in m["files"].items())
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def extract_cached(path: str | os.PathLike, *, section: str, fill: Callable[[Archive, Path], None],
                   check: Callable[[Path], T], error: type[HeactvError], kind: str) -> tuple[str, Path, T]:
    """``(sha256, folder, check(folder))`` for the archive ``path``, extracted once per content
    into ``cache_root(section)/<sha256>``.

    ``fill(archive, tmp)`` extracts what is used (:meth:`Archive.extract`) into the new
    folder; ``check(folder)`` reads it, raising ``error`` for a bad archive, and returns what
    the caller keeps (nothing that holds the folder's path: a new extraction is checked in its
    temporary folder, before it enters the cache, so the cache holds only archives that
    passed).  The result is kept for the process: the same bytes under another name give the
    same folder and result without reading the file again but for its hash.
    """
    path = Path(path)
    digest = content_digest(path, error)
    with _LOCK:
        hit = _LOADED.get((section, digest))
        if hit is not None and hit[0].is_dir():
            return digest, hit[0], hit[1]
        _sweep(Path(tempfile.gettempdir()), _PROC_NAME)   # folders of killed runs
        root = cache_root(section)
        if root is not None:
            _sweep(root, _TMP_NAME)
            _prune(root)
        else:
            root = _fallback_root(path, section, error)
        final = root / digest
        if final.is_dir():
            if _manifest_ok(final, digest):
                try:
                    result = check(final)
                except (HeactvError, OSError):
                    _evict(final)   # damaged (or taken away meanwhile): extract afresh
                else:
                    with contextlib.suppress(OSError):
                        os.utime(final / MANIFEST)
                    _STATS["reused"] += 1
                    _LOADED[(section, digest)] = (final, result)
                    return digest, final, result
            else:
                _evict(final)
        with Archive(path, error=error, kind=kind) as a:
            try:
                with atomic_dir(final) as tmp:
                    fill(a, tmp)
                    result = check(tmp)
                    (tmp / MANIFEST).write_text(json.dumps({
                        "layout": LAYOUT, "sha256": digest, "bytes": a.extracted_bytes,
                        "first_source": str(path), "created": time.time(), "files": a.extracted}))
            except OSError as exc:
                raise error(f"{path}: cannot extract {kind} into {root}: {exc.strerror or exc}") from None
        if not _manifest_ok(final, digest):  # pragma: no cover - another process's broken entry
            raise error(f"{path}: the extraction folder {final} is incomplete")
        _STATS["extracted"] += 1
        _LOADED[(section, digest)] = (final, result)
        return digest, final, result


def extraction_folders(section: str = "fmus") -> list[Path]:
    """The extraction folders of ``section`` this process uses (one per distinct content)."""
    with _LOCK:
        return [f for (sec, _), (f, _) in _LOADED.items() if sec == section]


def stats() -> dict[str, int]:
    """``{"extracted": n, "reused": n}``: cache misses and hits of this process (a load of
    content this process already holds counts neither)."""
    return dict(_STATS)
