"""Build the heactv FMUs with pythonfmu.

Each FMU carries the code it runs.  The builder copies ``components/`` and the FMI
base (``_slave.py``, ``_units.py``) into the FMU's resources as a package whose name
contains a hash of every carried file (``heactv_<hash>``), and rewrites the shim's
``heactv.`` imports to that package.  The shim itself becomes the module
``<shim>_<hash>``.  So two FMUs that carry different versions of a component, or an
FMU loaded into a process that already imported :mod:`heactv`, never share code:
Python caches modules by name, and the names differ whenever the code differs.

Capability flags are set explicitly (pythonfmu's defaults are wrong for interop):
needsExecutionTool=false, canGetAndSetFMUstate=true, canSerializeFMUstate=true.
"""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path
import zipfile
from typing import Iterable, Sequence

from .. import components as _components
from ..components.errors import HeactvError

__all__ = ["SHIMS", "build_fmu", "build_all", "default_build_dir", "carried_hash", "fmu_is_current",
           "ensure_fmus", "build_in_subprocess", "BuildError"]



class BuildError(HeactvError):
    """An FMU could not be built, or is missing or stale where building is not allowed."""


HERE = Path(__file__).resolve().parent
COMPONENTS = Path(_components.__file__).resolve().parent
FMI_BASE_FILES = ("_slave.py", "_units.py")

#: subsystem name -> shim file in fmus/
SHIMS: dict[str, str] = {
    "terrain": "terrain_fmu.py",
    "vehicle": "vehicle_fmu.py",
    "plenum": "plenum_fmu.py",
    "plenum_qs": "plenum_qs_fmu.py",
    "propeller": "propeller_fmu.py",
    "electrical": "electrical_fmu.py",
    "controller": "controller_fmu.py",
    "sensors": "sensors_fmu.py",
    "estimator": "estimator_fmu.py",
}

_IMPORT = re.compile(r"^(\s*(?:from|import)\s+)heactv\.", re.MULTILINE)


def default_build_dir() -> Path:
    """``fmus/build/`` in a source checkout (git-ignored), else ``./fmus-build``."""
    if (HERE.parent / "pyproject.toml").exists():
        return HERE / "build"
    return Path.cwd() / "fmus-build"


def _carried_files(components_dir: Path, shim: Path) -> list[tuple[str, Path]]:
    files = [(f"components/{p.name}", p) for p in sorted(components_dir.glob("*.py"))]
    files += [(f"fmus/{name}", HERE / name) for name in FMI_BASE_FILES]
    files.append(("shim", shim))
    return files


def carried_hash(components_dir: Path, shim: Path) -> str:
    """12-hex-digit hash of everything an FMU carries (its code identity)."""
    h = hashlib.sha256()
    for arc, path in _carried_files(components_dir, shim):
        h.update(arc.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:12]


def build_fmu(shim: str | Path, out_dir: str | Path | None = None, *,
              components_dir: str | Path | None = None, fmu_name: str | None = None) -> Path:
    """Build one FMU from a shim (a subsystem name of :data:`SHIMS` or a path).

    Parameters
    ----------
    shim : str or Path
        ``"terrain"`` etc., or the path of a shim script.
    out_dir : path, optional
        Destination folder (default :func:`default_build_dir`).
    components_dir : path, optional
        Folder of component modules to carry instead of ours (to build variants).
    fmu_name : str, optional
        File name of the FMU (default: the subsystem name, ``terrain.fmu``).

    Returns
    -------
    Path of the ``.fmu`` file.
    """
    FmuBuilder = _installed_pythonfmu_builder()

    if isinstance(shim, str) and shim in SHIMS:
        name, shim_path = shim, HERE / SHIMS[shim]
    else:
        shim_path = Path(shim).resolve()
        name = shim_path.stem.removesuffix("_fmu")
    if not shim_path.is_file():
        raise HeactvError(f"FMU shim not found: {shim_path}")
    comp = Path(components_dir).resolve() if components_dir else COMPONENTS
    if not (comp / "_subsystem.py").is_file():
        raise HeactvError(f"not a components folder (no _subsystem.py): {comp}")
    out = Path(out_dir) if out_dir is not None else default_build_dir()
    out.mkdir(parents=True, exist_ok=True)
    digest = carried_hash(comp, shim_path)
    package = f"heactv_{digest}"
    module = f"{shim_path.stem}_{digest}"

    with tempfile.TemporaryDirectory(prefix="heactv_build_") as tmp:
        stage = Path(tmp)
        pkg = stage / package
        (pkg / "components").mkdir(parents=True)
        (pkg / "fmus").mkdir()
        (pkg / "__init__.py").write_text(f'"""heactv code carried by this FMU (hash {digest})."""\n')
        (pkg / "fmus" / "__init__.py").write_text("")
        for arc, path in _carried_files(comp, shim_path)[:-1]:
            shutil.copy2(path, pkg / arc)
        script = stage / f"{module}.py"
        script.write_text(_IMPORT.sub(lambda m: f"{m.group(1)}{package}.", shim_path.read_text()))
        dest = out / f"{fmu_name or name}.fmu"
        # build beside the destination and rename: a reader (or a concurrent build of the
        # same FMU) never sees a half-written archive
        partial = stage / f"{fmu_name or name}.fmu"
        saved_path = list(sys.path)
        saved_modules = set(sys.modules)
        try:
            FmuBuilder.build_FMU(script, dest=partial, project_files=[pkg],
                                 needsExecutionTool=False, canGetAndSetFMUstate=True,
                                 canSerializeFMUstate=True)
            tmp_dest = dest.with_name(f".{dest.name}.{os.getpid()}.partial")
            shutil.copyfile(partial, tmp_dest)
            os.replace(tmp_dest, dest)
        finally:
            sys.path[:] = saved_path
            for m in set(sys.modules) - saved_modules:
                if m == module or m.startswith(package):
                    del sys.modules[m]
    return dest


def _installed_pythonfmu_builder():
    """pythonfmu's FmuBuilder, taking the binaries from the *installed* pythonfmu.

    Every pythonfmu FMU carries a copy of the pythonfmu package (without the binaries)
    in its resources, and the FMU's resources folder comes first on sys.path while the
    FMU is instantiated.  A process that instantiated an FMU before importing pythonfmu
    itself therefore holds that copy in sys.modules, and a build would then write an FMU
    without binaries.  The builder reads its binaries from its module-level ``HERE``:
    point it at the installed distribution.
    """
    import importlib.metadata

    from pythonfmu import builder

    installed = Path(str(importlib.metadata.distribution("pythonfmu").locate_file("pythonfmu")))
    if not (installed / "resources" / "binaries").is_dir():
        raise HeactvError(f"pythonfmu at {installed} has no resources/binaries: reinstall pythonfmu")
    builder.HERE = installed
    return builder.FmuBuilder


def build_all(out_dir: str | Path | None = None, names: Iterable[str] | None = None) -> dict[str, Path]:
    """Build every FMU (or those named); returns ``{name: path}``."""
    return {n: build_fmu(n, out_dir) for n in (names or SHIMS)}


# ----------------------------------------------------------------------------------------
# freshness: build what is missing or stale, in a child process
# ----------------------------------------------------------------------------------------
def fmu_is_current(path: Path, name: str) -> bool:
    if not path.is_file():
        return False
    try:
        digest = carried_hash(COMPONENTS, HERE / SHIMS[name])
        with zipfile.ZipFile(path) as z:
            return any(n.startswith(f"resources/heactv_{digest}/") for n in z.namelist())
    except (OSError, zipfile.BadZipFile, KeyError):
        return False


def ensure_fmus(names: Sequence[str], build_dir: str | Path | None = None, *, build: bool = True) -> dict[str, Path]:
    """Paths of the FMUs ``names`` in ``build_dir``; (re)build those missing or stale.

    The build runs in a child Python process (:func:`build_in_subprocess`): a process that
    built pythonfmu FMUs (pythonfmu's builder executes each shim to write its model
    description) and then instantiated them aborted at exit with a corrupted heap in about
    1 of 15 runs here (never when the build ran in another process, 0 of 40).
    """
    out = Path(build_dir) if build_dir is not None else default_build_dir()
    paths, stale = {}, []
    for n in names:
        if n not in SHIMS:
            raise BuildError(f"no FMU shim for component {n!r} (known: {', '.join(SHIMS)})")
        p = out / f"{n}.fmu"
        if not fmu_is_current(p, n):
            if not build:
                raise BuildError(f"FMU {p} is missing or stale; run `heactv build-fmus`")
            stale.append(n)
        paths[n] = p
    if stale:
        build_in_subprocess(stale, out)
    return paths


def build_in_subprocess(names: Sequence[str | Path], out: Path, *, components_dir: str | Path | None = None,
                        fmu_name: str | None = None) -> list[Path]:
    """Build the FMUs ``names`` (subsystem names or shim paths) into ``out`` with
    :func:`heactv.fmus.build.build_fmu` (``components_dir``, ``fmu_name`` passed on; ``fmu_name``
    only with one name), in a child process of the same interpreter; returns their paths.  The
    child's error (its last lines) becomes :class:`BuildError`.  A process that builds with pythonfmu's
    builder and then runs FMUs may abort at exit (docs/reliability.md): build through this."""
    import json
    import subprocess
    import sys
    if fmu_name is not None and len(names) != 1:
        raise ValueError("fmu_name needs exactly one FMU to build")
    code = ("import json, sys\nfrom heactv.fmus.build import build_fmu\n"
            "a = json.loads(sys.argv[1])\n"
            "print(json.dumps([str(build_fmu(n, a['out'], components_dir=a['comp'], fmu_name=a['name']))"
            " for n in a['names']]))\n")
    args = json.dumps({"out": str(out), "names": [str(n) for n in names], "name": fmu_name,
                       "comp": None if components_dir is None else str(components_dir)})
    proc = subprocess.run([sys.executable, "-c", code, args], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        tail = " ".join((proc.stderr or proc.stdout).strip().splitlines()[-3:])
        raise BuildError(f"building the FMUs {', '.join(map(str, names))} into {out} failed "
                           f"(exit {proc.returncode}): {tail}")
    return [Path(p) for p in json.loads(proc.stdout.strip().splitlines()[-1])]
