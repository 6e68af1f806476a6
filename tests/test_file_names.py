"""Any file name: FMUs and SSPs run whatever their names (non-ASCII, spaces, ``% # & ; ? +``,
240 characters) and whatever folder they are in, with the same results as under their own
names (docs/reliability.md, "Archives, the extraction cache and file names").

Before the change, ``heactv run --replace propeller='prop ü#%&;?+.fmu'`` crashed (exit 139):
the extraction folder was named after the file, fmpy percent-encodes it into the resource
URI and pythonfmu decodes only ``%20``, so its script was looked for in a folder that does
not exist and its error path crashed.  A 240-character name failed with "File name too
long" (the folder's prefix held the name).

Runs go through the CLI in child processes, each with its own cache folder
(HEACTV_CACHE_DIR) and temporary folder (TMPDIR), so that the FMU is extracted from the
awkward name itself and the temporary folders left behind can be checked."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

AWKWARD = "prop ü#%&;?+"
#: 240 characters (241 bytes in UTF-8: ü is two), within the 255-byte limit of a file name
LONG = ("long name ü#%&;?+ " + "x" * 240)[:236] + ".fmu"
PERCENT = "a%41b %20 %C3%BC %zz"          # escapes a URI decoder would turn into other names
FOLDER = "dir ü#%&;?+ with spaces"


def _env(tmp: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("HEACTV_")}
    (tmp / "tmp").mkdir(exist_ok=True)
    env.update(TMPDIR=str(tmp / "tmp"), HEACTV_CACHE_DIR=str(tmp / "cache"),
               PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    env.update(extra)
    return env


def _cli(args, env, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "heactv.system.cli", *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=timeout)


def _leftovers(tmp: Path) -> list[str]:
    """The archive module's per-process folders still in the child's TMPDIR."""
    return sorted(p.name for p in (tmp / "tmp").iterdir() if re.fullmatch(r"heactv-\d+-[0-9a-f]+", p.name))


def _cache_entries(tmp: Path) -> list[str]:
    d = tmp / "cache" / "fmus"
    return sorted(p.name for p in d.iterdir()) if d.is_dir() else []


@pytest.fixture(scope="module")
def default_fmus():
    from heactv.system.vehicle.scenario import default_system
    s = default_system()  # builds the FMUs (in a child process) when missing or stale
    return {n: Path(c.fmu) for n, c in s.components.items()}


@pytest.fixture(scope="module")
def reference(default_fmus, tmp_path_factory):
    """The default system's result under the FMUs' own names."""
    tmp = tmp_path_factory.mktemp("reference")
    r = _cli(["run", "--stop-time", "0.1", "--quiet", "--out", tmp / "ref.csv"], _env(tmp))
    assert r.returncode == 0, r.stderr
    return (tmp / "ref.csv").read_text()


def _ok(r: subprocess.CompletedProcess) -> None:
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr and "heactv: error" not in r.stderr, r.stderr


def test_awkward_fmu_names_run_like_the_originals(default_fmus, reference, tmp_path):
    """The issue's name, 240 characters, percent escapes and spaces, in an awkward folder: one run
    with four components replaced by such copies gives the original result CSV."""
    fmus = default_fmus
    folder = tmp_path / FOLDER
    folder.mkdir()
    names = {"propeller": f"{AWKWARD}.fmu", "terrain": LONG, "vehicle": f"{PERCENT}.fmu",
             "plenum": " leading and trailing spaces ü .fmu"}
    assert len(LONG) == 240
    args = []
    for comp, name in names.items():
        args += ["--replace", f"{comp}={shutil.copy(fmus[comp], folder / name)}"]
    out = folder / f"out {AWKWARD}.csv"
    r = _cli(["run", *args, "--stop-time", "0.1", "--quiet", "--out", out], _env(tmp_path))
    _ok(r)
    assert out.read_text() == reference
    # extracted once per content (from the awkward names: a fresh cache), in folders named by
    # the hash; nothing left in TMPDIR, nothing written beside the FMUs but the results
    entries = _cache_entries(tmp_path)
    assert len(entries) == len(set(fmus.values())) and all(len(e) == 64 for e in entries), entries
    assert _leftovers(tmp_path) == []
    assert sorted(p.name for p in folder.iterdir()) == sorted([*names.values(), out.name])


def test_cache_folder_a_uri_cannot_carry_is_not_used(default_fmus, reference, tmp_path):
    """With the cache folder itself under an awkward name (XDG_CACHE_HOME), the FMUs are extracted
    in a per-process temporary folder instead (removed at exit): the run cannot crash."""
    fmus = default_fmus
    xdg = tmp_path / "cäche #%"
    env = _env(tmp_path, XDG_CACHE_HOME=str(xdg))
    del env["HEACTV_CACHE_DIR"]
    fmu = shutil.copy(fmus["propeller"], tmp_path / f"{AWKWARD}.fmu")
    r = _cli(["run", "--replace", f"propeller={fmu}", "--stop-time", "0.1", "--quiet",
              "--out", tmp_path / "out.csv"], env)
    _ok(r)
    assert (tmp_path / "out.csv").read_text() == reference
    assert not (xdg / "heactv").exists()
    # the per-process folder is removed at exit, or (a CLI that ends with os._exit) by the next
    # process that extracts anything: it belongs to a process that is gone
    first = _leftovers(tmp_path)
    for name in first:
        with pytest.raises(ProcessLookupError):
            os.kill(int(name.split("-")[1]), 0)
    code = "import sys; from heactv.system.engine.fmu import load_fmu; load_fmu(sys.argv[1])"
    r = subprocess.run([sys.executable, "-c", code, str(fmu)], env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert not set(first) & set(_leftovers(tmp_path))


def test_explicit_cache_folder_a_uri_cannot_carry_is_refused(default_fmus, tmp_path):
    fmus = default_fmus
    bad = tmp_path / "cäche"
    r = _cli(["inspect", fmus["propeller"]], _env(tmp_path, HEACTV_CACHE_DIR=str(bad)))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "HEACTV_CACHE_DIR" in lines[0] and "cäche" in lines[0], lines[0]
    assert not bad.exists()


def test_awkward_ssp_name_and_member_names(default_fmus, reference, tmp_path):
    """An SSP under an awkward (and long) name, in an awkward folder, whose FMU members have
    awkward names too, runs like the default system."""
    from heactv.system.engine.ssp import export_ssp
    from heactv.system.vehicle.scenario import default_system
    base = export_ssp(default_system(), tmp_path / "base.ssp")
    folder = tmp_path / FOLDER
    folder.mkdir()
    ssp = folder / (("system " + AWKWARD + " " + "y" * 240)[:236] + ".ssp")
    member = "resources/prop ü#&;?+ x.fmu"        # '%' is not valid in an xs:anyURI source
    with zipfile.ZipFile(base) as zi, zipfile.ZipFile(ssp, "w", zipfile.ZIP_DEFLATED) as zo:
        for n in zi.namelist():
            data = zi.read(n)
            if n == "SystemStructure.ssd":
                assert data.count(b'source="resources/propeller.fmu"') == 1
                data = data.replace(b'source="resources/propeller.fmu"',
                                    f'source="{member.replace("&", "&amp;")}"'.encode())
            zo.writestr(member if n == "resources/propeller.fmu" else n, data)
    r = _cli(["run", ssp, "--stop-time", "0.1", "--quiet", "--out", tmp_path / "out.csv"], _env(tmp_path))
    _ok(r)
    assert (tmp_path / "out.csv").read_text() == reference
    assert _leftovers(tmp_path) == []
    (unpacked,) = (tmp_path / "cache" / "ssp").iterdir()   # the awkward member was the one run
    assert (unpacked / member).is_file() and not (unpacked / "resources" / "propeller.fmu").exists()


def test_export_percent_encodes_sources_and_the_reader_decodes(default_fmus, reference, tmp_path):
    """SSP ``source`` attributes are URI references: the export percent-encodes a member name with
    '%' or spaces (``a%41b`` becomes ``a%2541b``), so a decoding reader finds the member; our
    reader decodes, so a foreign tool's ``a%20b.fmu`` names the member ``a b.fmu``."""
    from heactv.system.engine.ssp import export_ssp, read_ssp
    from heactv.system.vehicle.scenario import default_system
    s = default_system()
    s.components["vehicle"].fmu = str(shutil.copy(default_fmus["vehicle"], tmp_path / f"{PERCENT}.fmu"))
    ssp = export_ssp(s, tmp_path / "pct.ssp")
    with zipfile.ZipFile(ssp) as z:
        ssd = z.read("SystemStructure.ssd").decode()
        assert f"resources/{PERCENT}.fmu" in z.namelist()
    from urllib.parse import quote, unquote
    encoded = quote(f"resources/{PERCENT}.fmu", safe="/")
    assert f'source="{encoded}"' in ssd and unquote(encoded) == f"resources/{PERCENT}.fmu"
    assert Path(read_ssp(ssp).components["vehicle"].fmu).name == f"{PERCENT}.fmu"
    r = _cli(["run", ssp, "--stop-time", "0.1", "--quiet", "--out", tmp_path / "out.csv"], _env(tmp_path))
    _ok(r)
    assert (tmp_path / "out.csv").read_text() == reference
    # a foreign writer's encoded space
    foreign = tmp_path / "foreign.ssp"
    with zipfile.ZipFile(ssp) as zi, zipfile.ZipFile(foreign, "w", zipfile.ZIP_DEFLATED) as zo:
        for n in zi.namelist():
            data = zi.read(n)
            if n == "SystemStructure.ssd":
                data = data.replace(b'source="resources/propeller.fmu"', b'source="resources/pro%20peller.fmu"')
            zo.writestr("resources/pro peller.fmu" if n == "resources/propeller.fmu" else n, data)
    assert Path(read_ssp(foreign).components["propeller"].fmu).name == "pro peller.fmu"
