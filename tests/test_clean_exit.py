"""`heactv` exits cleanly every time: 200 consecutive short runs of FMUs that import numpy,
scipy and filterpy (the sensors and the estimator) exit 0 with complete results.

pythonfmu 0.7.0 FMUs can corrupt the heap at interpreter teardown (libgfortran's exit handlers
after pythonfmu's Python shutdown: docs/fmus.md, "Teardown"); the console script therefore
flushes and ends with ``os._exit`` once every file is written and closed.  The runs go through
the installed ``heactv`` console script, two at a time.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from heactv.fmus.build import ensure_fmus
from heactv.system.engine.description import Experiment, System
from heactv.system.engine.ssp import export_ssp

RUNS = 200


@pytest.fixture(scope="module")
def teardown_ssp(tmp_path_factory):
    p = ensure_fmus(["sensors", "estimator"])
    s = System("teardown", experiment=Experiment(stop_time=0.05, step=0.01))
    s.add("sensors", p["sensors"])
    s.add("estimator", p["estimator"])
    for n in ("omega_sprocket", "v", "a_x", "z", "p_cushion"):
        for kind in ("meas", "valid"):
            s.connect(f"sensors.{n}_{kind}", f"estimator.{n}_{kind}")
    return export_ssp(s, tmp_path_factory.mktemp("teardown") / "teardown.ssp")


def test_200_consecutive_runs_exit_0(teardown_ssp, tmp_path):
    exe = shutil.which("heactv", path=os.path.dirname(sys.executable))
    if exe is None:
        pytest.skip("the heactv console script is not installed beside this Python")
    codes, pending = [], []
    for i in range(RUNS):
        out = tmp_path / f"r{i % 2}.csv"
        pending.append((subprocess.Popen([exe, "run", str(teardown_ssp), "--quiet", "--out", str(out)],
                                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE), out))
        if len(pending) == 2 or i == RUNS - 1:
            for proc, path in pending:
                _, err = proc.communicate(timeout=300)
                codes.append(proc.returncode)
                assert proc.returncode == 0, f"run {len(codes)}: exit {proc.returncode}: {err.decode()[-500:]}"
                rows = np.loadtxt(path, delimiter=",", skiprows=1)
                assert rows.shape[0] == 6, rows.shape   # t = 0, 0.01, ..., 0.05: every row written
            pending = []
    assert codes == [0] * RUNS
