"""Build the fault-injection FMUs: faulty.fmu and nodeps.fmu (its script imports a
module that does not exist)."""
from __future__ import annotations

import shutil
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def build_faulty_fmus(out_dir: str | Path) -> dict[str, Path]:
    from heactv.fmus.build import COMPONENTS, build_fmu
    out = Path(out_dir)
    with tempfile.TemporaryDirectory(prefix="heactv_faulty_") as tmp:
        comp = Path(tmp, "components")
        shutil.copytree(COMPONENTS, comp, ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copy2(HERE / "faulty.py", comp / "faulty.py")
        faulty = build_fmu(HERE / "faulty_fmu.py", out, components_dir=comp)
    nodeps = out / "nodeps.fmu"
    with zipfile.ZipFile(faulty) as zi, zipfile.ZipFile(nodeps, "w") as zo:
        module = zi.read("resources/slavemodule.txt").decode().strip()
        for n in zi.namelist():
            data = zi.read(n)
            if n == f"resources/{module}.py":
                data = b"import heactv_missing_dependency_xyz\n" + data
            zo.writestr(n, data)
    return {"faulty": faulty, "nodeps": nodeps}
