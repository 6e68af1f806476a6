"""Build the test FMUs (mass.fmu, gain.fmu) with the project builder."""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def build_test_fmus(out_dir: str | Path) -> dict[str, Path]:
    """Built in a child process (docs/reliability.md: building and running in one process)."""
    from heactv.fmus.build import COMPONENTS
    from heactv.fmus.build import build_in_subprocess
    out = Path(out_dir)
    names = ("mass", "gain")
    with tempfile.TemporaryDirectory(prefix="heactv_osc_") as tmp:
        comp = Path(tmp, "components")
        shutil.copytree(COMPONENTS, comp, ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copy2(HERE / "oscillator.py", comp / "oscillator.py")
        paths = build_in_subprocess([HERE / f"{n}_fmu.py" for n in names], out, components_dir=comp)
        return dict(zip(names, paths))
