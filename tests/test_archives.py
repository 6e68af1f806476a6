"""FMU and SSP archives: only the used members extracted, within limits; one clear line for a
refused archive; the content-addressed extraction cache; temporary folders of killed runs
(heactv.system.engine.archive, docs/reliability.md "Archives, the extraction cache and file
names").

Bad archives are crafted from our FMUs and the exported default system: a zip bomb is 32 MiB
of zeros (32 KiB compressed) whose header may claim 4 GiB; an encrypted member is the flag
bit 0x1 set in its headers; an unsupported compression is an unknown method number."""
from __future__ import annotations

import json
import os
import resource
import shutil
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from heactv.system.engine import archive
from heactv.system.engine.errors import FMUFileError, SystemDescriptionError, UsageError
from heactv.system.engine.fmu import load_fmu
from heactv.system.engine.ssp import read_ssp

ZEROS = 32 << 20            # a zip bomb's real content: 32 MiB of zeros, ~32 KiB deflated
HUGE = 0xFFFFFFF0           # what its header may claim (4 GiB, without zip64)
PY = [sys.executable, "-c"]


# ----------------------------------------------------------------------------------------
# crafting archives
# ----------------------------------------------------------------------------------------
def _rewrite(src: Path, dst: Path, *, edit=None, add: dict | None = None, comment: str = "") -> Path:
    """Copy a zip member by member: ``edit(name, data) -> data | None`` (None drops it), then
    ``add`` {name: bytes}; the comment makes the bytes (and so the content hash) unique.
    Members are stored, but for a bomb's zeros (deflated)."""
    def write(zo, n, data):
        big = len(data) >= ZEROS
        zo.writestr(n, data, compress_type=zipfile.ZIP_DEFLATED if big else zipfile.ZIP_STORED,
                    compresslevel=9 if big else None)
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w") as zo:
        for n in zi.namelist():
            data = zi.read(n)
            data = edit(n, data) if edit else data
            if data is not None:
                write(zo, n, data)
        for n, data in (add or {}).items():
            write(zo, n, data)
        zo.comment = comment.encode()
    return dst


def _patch(path: Path, member: str, *, flags: int = 0, method: int | None = None,
           size: int | None = None) -> Path:
    """Set header fields of ``member`` in both its local header and its central directory
    entry: OR ``flags`` into the flag bits, the compression ``method``, the uncompressed ``size``."""
    data = bytearray(path.read_bytes())
    eocd = data.rfind(b"PK\x05\x06")
    count, = struct.unpack_from("<H", data, eocd + 10)
    pos, = struct.unpack_from("<I", data, eocd + 16)
    for _ in range(count):
        assert data[pos:pos + 4] == b"PK\x01\x02"
        nlen, xlen, clen = struct.unpack_from("<HHH", data, pos + 28)
        if data[pos + 46:pos + 46 + nlen].decode() == member:
            local, = struct.unpack_from("<I", data, pos + 42)
            for field, cd_off, loc_off, fmt in (("flags", 8, 6, "<H"), ("method", 10, 8, "<H"),
                                                ("size", 24, 22, "<I")):
                value = {"flags": flags, "method": method, "size": size}[field]
                if value is None or (field == "flags" and not value):
                    continue
                if field == "flags":
                    value |= struct.unpack_from("<H", data, pos + cd_off)[0]
                struct.pack_into(fmt, data, pos + cd_off, value)
                struct.pack_into(fmt, data, local + loc_off, value)
            path.write_bytes(bytes(data))
            return path
        pos += 46 + nlen + xlen + clen
    raise AssertionError(f"{member} not in {path}")


@pytest.fixture(scope="module")
def fmu() -> Path:
    from heactv.fmus.build import ensure_fmus
    return ensure_fmus(["propeller"])["propeller"]   # built in a child process when stale


@pytest.fixture(scope="module")
def base_ssp(tmp_path_factory) -> Path:
    from heactv.system.engine.ssp import export_ssp
    from heactv.system.vehicle.scenario import default_system
    return export_ssp(default_system(), tmp_path_factory.mktemp("ssp") / "default.ssp")


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    """A fresh cache folder for this test (HEACTV_CACHE_DIR)."""
    for k in [k for k in os.environ if k.startswith("HEACTV_")]:
        monkeypatch.delenv(k)
    monkeypatch.setenv("HEACTV_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def _variant(fmu: Path, dst: Path, **kw) -> Path:
    """A copy of ``fmu`` with bytes of its own (unique content hash), edited as in _rewrite."""
    return _rewrite(fmu, dst, comment=f"{dst.name} {time.time_ns()}", **kw)


def _entries(cache: Path, section: str = "fmus") -> list[str]:
    d = cache / section
    return sorted(p.name for p in d.iterdir()) if d.is_dir() else []


def _one_line(exc: BaseException, *needles: str) -> str:
    text = str(exc)
    assert "\n" not in text, text
    for n in needles:
        assert n in text, text
    return text


def _env(tmp: Path, **extra) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("HEACTV_")}
    (tmp / "tmp").mkdir(exist_ok=True)
    env.update(TMPDIR=str(tmp / "tmp"), HEACTV_CACHE_DIR=str(tmp / "cache"),
               PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    env.update({k: str(v) for k, v in extra.items()})
    return env


def _limit_file_size():  # in the child: no file bigger than 64 MiB (a full extraction of a bomb)
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 << 20, 64 << 20))


# ----------------------------------------------------------------------------------------
# what is extracted
# ----------------------------------------------------------------------------------------
def test_only_the_used_members_are_extracted(fmu, cache, tmp_path):
    """modelDescription.xml, binaries/<this platform>/ and resources/ only: an encrypted
    documentation page, a 'bomb' that claims 4 GiB in the documentation and the sources are
    left in the archive (loading does not fail on them)."""
    from fmpy import platform
    p = _variant(fmu, tmp_path / "extra.fmu", add={"documentation/index.html": b"<html/>",
                                                   "documentation/bomb.bin": bytes(ZEROS),
                                                   "sources/model.c": b"int x;"})
    _patch(p, "documentation/index.html", flags=0x1)
    _patch(p, "documentation/bomb.bin", size=HUGE)
    f = load_fmu(p)
    files = {q.relative_to(f.unzip_dir).as_posix() for q in f.unzip_dir.rglob("*") if q.is_file()}
    with zipfile.ZipFile(p) as z:
        used = {n for n in z.namelist() if n == "modelDescription.xml" or n.startswith(f"binaries/{platform}/")
                or n.startswith("resources/")}
        assert any(n.startswith("binaries/win64/") for n in z.namelist())
    assert files == used | {archive.MANIFEST}
    assert f.unzip_dir == cache / "fmus" / archive.content_digest(p)
    assert _entries(cache) == [f.unzip_dir.name]           # no temporary sibling left


def test_same_bytes_under_two_names_share_one_folder(fmu, cache, tmp_path):
    a = _variant(fmu, tmp_path / "a.fmu")
    b = shutil.copy(a, tmp_path / "b ü#%&;?+.fmu")
    tmp_before = set(os.listdir(archive.tempfile.gettempdir()))
    fa, fb = load_fmu(a), load_fmu(b)
    assert fa.unzip_dir == fb.unzip_dir and fa.path != fb.path
    assert fa.model_description is fb.model_description
    folders = archive.extraction_folders()
    # repeated loads, also after the file was rewritten with the same bytes: same FMUFile, no new folder
    for _ in range(3):
        assert load_fmu(a) is fa and load_fmu(b) is fb
    os.utime(a, ns=(time.time_ns() + 10**9,) * 2)
    shutil.copy(b, a)
    assert load_fmu(a) is fa
    assert archive.extraction_folders() == folders
    assert _entries(cache) == [fa.unzip_dir.name]
    assert set(os.listdir(archive.tempfile.gettempdir())) - tmp_before == set()


def test_the_cache_is_reused_by_the_next_process(fmu, tmp_path):
    p = _variant(fmu, tmp_path / "reused.fmu")
    code = ("import json, sys; from heactv.system.engine.fmu import load_fmu; "
            "from heactv.system.engine import archive; f = load_fmu(sys.argv[1]); "
            "print(json.dumps([str(f.unzip_dir), archive.stats()]))")
    def run():
        r = subprocess.run(PY + [code, str(p)], env=_env(tmp_path), capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)

    first = run()
    st = os.stat(first[0])
    second = run()
    assert first[1] == {"extracted": 1, "reused": 0}
    assert second[1] == {"extracted": 0, "reused": 1}
    assert first[0] == second[0] and os.stat(second[0]).st_ino == st.st_ino
    assert _entries(tmp_path / "cache") == [Path(first[0]).name]
    # a cache folder damaged after the fact (a file gone) is extracted again, not used
    script = Path(first[0], "resources", "slavemodule.txt")
    script.unlink()
    third = run()
    assert third[1] == {"extracted": 1, "reused": 0} and third[0] == first[0]
    assert script.is_file() and _entries(tmp_path / "cache") == [Path(first[0]).name]


# ----------------------------------------------------------------------------------------
# refused FMUs: one line naming the archive and the member; nothing left in the cache
# ----------------------------------------------------------------------------------------
def _bomb(n: str, d: bytes):
    return bytes(ZEROS) if n == "resources/slavemodule.txt" else d


REFUSED = {
    "encrypted": (dict(), dict(member="modelDescription.xml", flags=0x1),
                  ["'modelDescription.xml'", "is encrypted"]),
    "method_99": (dict(), dict(member="resources/slavemodule.txt", method=99),
                  ["'resources/slavemodule.txt'", "compression method 99 (AES encryption)"]),
    "deflate64": (dict(), dict(member="modelDescription.xml", method=9),
                  ["'modelDescription.xml'", "compression method 9 (deflate64)"]),
    "zip_slip": (dict(add={"../evil.so": b"x"}), None, ["'../evil.so'", "points outside the archive"]),
    "zip_slip_absolute": (dict(add={"/tmp/evil.so": b"x"}), None, ["'/tmp/evil.so'", "points outside"]),
    "bomb": (dict(edit=_bomb), None, ["'resources/slavemodule.txt'", "zip bomb", "HEACTV_ARCHIVE_MAX_RATIO"]),
    # the header says 1000 bytes, the data inflates to 32 MiB: zipfile stops at 1000, the CRC fails
    "lying_header": (dict(edit=_bomb), dict(member="resources/slavemodule.txt", size=1000),
                     ["'resources/slavemodule.txt'", "is corrupt", "CRC"]),
}


@pytest.mark.parametrize("case", list(REFUSED))
def test_refused_fmu(case, fmu, cache, tmp_path):
    rewrite, patch, needles = REFUSED[case]
    p = _variant(fmu, tmp_path / f"{case}.fmu", **rewrite)
    if patch:
        _patch(p, patch.pop("member"), **patch)
    with pytest.raises(FMUFileError) as info:
        load_fmu(p)
    _one_line(info.value, str(p), *needles)
    assert _entries(cache) == []   # neither a cache entry nor a temporary sibling


def test_limits_from_the_environment(fmu, cache, tmp_path, monkeypatch):
    p = _variant(fmu, tmp_path / "limits.fmu")
    monkeypatch.setenv("HEACTV_ARCHIVE_MAX_BYTES", "100K")
    with pytest.raises(FMUFileError) as info:
        load_fmu(p)
    _one_line(info.value, str(p), "more than the limit of 102400", "HEACTV_ARCHIVE_MAX_BYTES")
    monkeypatch.delenv("HEACTV_ARCHIVE_MAX_BYTES")
    monkeypatch.setenv("HEACTV_ARCHIVE_MAX_MEMBERS", "5")
    with pytest.raises(FMUFileError) as info:
        load_fmu(p)
    _one_line(info.value, str(p), "more than the limit of 5", "HEACTV_ARCHIVE_MAX_MEMBERS")
    monkeypatch.setenv("HEACTV_ARCHIVE_MAX_MEMBERS", "many")
    with pytest.raises(UsageError) as info:
        load_fmu(p)
    _one_line(info.value, "HEACTV_ARCHIVE_MAX_MEMBERS='many'", "not a positive number")
    monkeypatch.delenv("HEACTV_ARCHIVE_MAX_MEMBERS")
    assert _entries(cache) == []
    # raising the ratio limit lets a highly compressible member through (counted while written)
    bomb = _variant(fmu, tmp_path / "compressible.fmu", edit=_bomb)
    monkeypatch.setenv("HEACTV_ARCHIVE_MAX_RATIO", "5000")
    assert (load_fmu(bomb).unzip_dir / "resources" / "slavemodule.txt").stat().st_size == ZEROS


# ----------------------------------------------------------------------------------------
# SSP archives: the structure and what it references, nothing else
# ----------------------------------------------------------------------------------------
def _with_bomb(base: Path, dst: Path) -> Path:
    """The default system plus an unreferenced member claiming 4 GiB."""
    p = _rewrite(base, dst, add={"extra/bomb.bin": bytes(ZEROS)}, comment=dst.name)
    return _patch(p, "extra/bomb.bin", size=HUGE)


def test_ssp_unpacks_only_what_it_references(base_ssp, cache, tmp_path):
    p = _with_bomb(base_ssp, tmp_path / "bomb.ssp")
    assert p.stat().st_size < 8 << 20
    system = read_ssp(p, check_fmus=False)
    root = Path(next(iter(system.components.values())).fmu).parent.parent
    files = {q.relative_to(root).as_posix() for q in root.rglob("*") if q.is_file()}
    with zipfile.ZipFile(base_ssp) as z:
        ssd = z.read("SystemStructure.ssd").decode()
        members = set(z.namelist())
    referenced = {m for m in members if f'source="{m}"' in ssd}
    assert referenced and files == {"SystemStructure.ssd", archive.MANIFEST} | referenced
    assert root.parent == cache / "ssp" and _entries(cache, "ssp") == [root.name]


def test_refused_ssp_members(base_ssp, cache, tmp_path):
    enc = _patch(_rewrite(base_ssp, tmp_path / "enc.ssp"), "SystemStructure.ssd", flags=0x1)
    with pytest.raises(SystemDescriptionError) as info:
        read_ssp(enc)
    _one_line(info.value, str(enc), "'SystemStructure.ssd'", "is encrypted")
    bomb = _rewrite(base_ssp, tmp_path / "ref_bomb.ssp",
                    edit=lambda n, d: bytes(ZEROS) if n == "resources/terrain.ssv" else d)
    with pytest.raises(SystemDescriptionError) as info:
        read_ssp(bomb)
    _one_line(info.value, str(bomb), "'resources/terrain.ssv'", "zip bomb")
    assert _entries(cache, "ssp") == []


# ----------------------------------------------------------------------------------------
# the command line: exit status, one line, the files afterwards
# ----------------------------------------------------------------------------------------
def test_cli(fmu, base_ssp, tmp_path):
    """Several `heactv inspect` at once (each its own cache and TMPDIR, no file over 64 MiB)."""
    unref = _with_bomb(base_ssp, tmp_path / "unreferenced bomb ü#%.ssp")
    ref = _rewrite(base_ssp, tmp_path / "referenced_bomb.ssp",
                   edit=lambda n, d: bytes(ZEROS) if n == "resources/terrain.ssv" else d)
    enc = _patch(_variant(fmu, tmp_path / "enc.fmu"), "modelDescription.xml", flags=0x1)
    method = _patch(_variant(fmu, tmp_path / "method.fmu"), "resources/slavemodule.txt", method=93)
    cases = {  # name: (file, environment, exit status, needles of the one line)
        "unreferenced": (unref, {}, 0, []),
        "referenced": (ref, {}, 2, [ref.name, "'resources/terrain.ssv'", "zip bomb"]),
        "encrypted": (enc, {}, 2, [enc.name, "'modelDescription.xml'", "is encrypted"]),
        "method": (method, {}, 2, [method.name, "'resources/slavemodule.txt'", "compression method 93 (zstd)"]),
        "bad_limit": (fmu, {"HEACTV_ARCHIVE_MAX_BYTES": "-1"}, 2, ["HEACTV_ARCHIVE_MAX_BYTES='-1'"]),
    }
    procs = {}
    for name, (path, extra, _, _) in cases.items():
        d = tmp_path / name
        d.mkdir()
        procs[name] = (d, subprocess.Popen(
            [sys.executable, "-m", "heactv.system.cli", "inspect", str(path)], env=_env(d, **extra),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_limit_file_size))
    outs = {}
    for name, (d, proc) in procs.items():
        out, err = proc.communicate(timeout=300)
        outs[name] = out
        _, _, code, needles = cases[name]
        assert proc.returncode == code, (name, proc.returncode, err)
        assert "Traceback" not in err, err
        if code:
            lines = err.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("heactv: error: "), (name, err)
            for n in needles:
                assert n in lines[0], (name, lines[0])
            # nothing kept of a refused archive
            assert _entries(d / "cache", "ssp") == [] and _entries(d / "cache", "fmus") == [], name
        assert [e for e in os.listdir(d / "tmp") if e.startswith("heactv-")] == [], name
    # the unreferenced 4 GiB member was never extracted (nor was anything over 64 MiB written)
    assert "components:" in outs["unreferenced"] and "terrain:" in outs["unreferenced"]
    d = procs["unreferenced"][0]
    (root,) = [d / "cache" / "ssp" / e for e in _entries(d / "cache", "ssp")]
    assert not (root / "extra").exists()
    assert sum(q.stat().st_size for q in root.rglob("*") if q.is_file()) < 8 << 20


# ----------------------------------------------------------------------------------------
# temporary folders: removed at exit, by cleanup(), and (killed runs) by the next run
# ----------------------------------------------------------------------------------------
def test_killed_runs_folders_are_removed_by_the_next_run(fmu, tmp_path):
    env = _env(tmp_path)
    tmp = tmp_path / "tmp"
    # a run that is killed: its folder stays ...
    child = subprocess.Popen(PY + ["import sys, time; from heactv.system.engine import archive; "
                                   "print(archive.process_dir(), flush=True); time.sleep(600)"],
                             env=env, stdout=subprocess.PIPE, text=True)
    killed = Path(child.stdout.readline().strip())
    child.kill()
    child.wait()
    assert killed.is_dir() and killed.parent == tmp
    # ... and an unfinished extraction of a killed run in the cache
    dead = subprocess.run(PY + ["import os; print(os.getpid())"], capture_output=True, text=True).stdout.strip()
    unfinished = tmp_path / "cache" / "fmus" / f".tmp-{dead}-0badc0de"
    unfinished.mkdir(parents=True)
    (unfinished / archive.OWNER).write_text(json.dumps(dict(archive._owner(), pid=int(dead), start="1")))
    # a folder of a process that runs (this one) is left alone
    alive = tmp / f"heactv-{os.getpid()}-00c0ffee"
    alive.mkdir()
    (alive / archive.OWNER).write_text(json.dumps(archive._owner()))
    # the next run removes the folders of the killed ones; a run ending normally leaves nothing
    code = ("import sys; from heactv.system.engine import archive; from heactv.system.engine.fmu import load_fmu; "
            "load_fmu(sys.argv[1]); d = archive.process_dir(); assert d.is_dir(); print(d)")
    r = subprocess.run(PY + [code, str(fmu)], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert not killed.exists() and not unfinished.exists()
    assert alive.is_dir()
    assert sorted(os.listdir(tmp)) == [alive.name]          # its own folder removed at exit
    shutil.rmtree(alive)


def test_cleanup_removes_this_process_folders(tmp_path):
    code = ("from heactv.system.engine import archive; d = archive.process_dir(); (d / 'x').write_text('x'); "
            "archive.cleanup(); assert not d.exists(); archive.cleanup(); e = archive.process_dir(); "
            "assert e.is_dir() and e != d; archive.cleanup(); assert not e.exists(); print('ok')")
    r = subprocess.run(PY + [code], env=_env(tmp_path), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
    assert os.listdir(tmp_path / "tmp") == []
