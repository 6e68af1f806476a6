"""Build the test FMUs (mass.fmu, gain.fmu) with the project builder."""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def build_test_fmus(out_dir: str | Path) -> dict[str, Path]:
    from heactv.fmus.build import COMPONENTS, build_fmu
    out = Path(out_dir)
    with tempfile.TemporaryDirectory(prefix="heactv_osc_") as tmp:
        comp = Path(tmp, "components")
        shutil.copytree(COMPONENTS, comp, ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copy2(HERE / "oscillator.py", comp / "oscillator.py")
        return {name: build_fmu(HERE / f"{name}_fmu.py", out, components_dir=comp)
                for name in ("mass", "gain")}
