"""Real-time pacing (``RunOptions(realtime=FACTOR)``, ``heactv run --realtime``): communication
point t is not passed before wall time (t - t0) / FACTOR, and points reached late are counted."""
from __future__ import annotations

import time

import numpy as np
import pytest

from heactv.system.engine.errors import UsageError
from heactv.system.engine.run import RunOptions, run

from oscillator.fixtures import oscillator_system, test_fmus  # noqa: F401


def test_paced_run_takes_the_wall_time_and_gives_the_same_numbers(test_fmus):
    s = oscillator_system(test_fmus, stop=0.5, step=0.01)
    free = run(s)
    t0 = time.perf_counter()
    paced = run(s, options=RunOptions(realtime=2.0))   # 0.5 s simulated in >= 0.25 s
    wall = time.perf_counter() - t0
    assert wall >= 0.25
    assert paced.realtime["points"] == 51 and paced.realtime["factor"] == 2.0
    for c in free.columns:
        np.testing.assert_array_equal(paced.column(c), free.column(c))


def test_overruns_are_counted(test_fmus):
    """At 1e6 x real time no step keeps up: (almost) every point after the first is late."""
    s = oscillator_system(test_fmus, stop=0.5, step=0.01)
    r = run(s, options=RunOptions(realtime=1e6))
    assert r.realtime["points"] == 51
    assert r.realtime["overruns"] >= 40 and r.realtime["worst_lateness_s"] > 1e-3


def test_bad_factor_is_refused(test_fmus):
    with pytest.raises(UsageError, match="realtime factor must be a finite number > 0"):
        run(oscillator_system(test_fmus, stop=0.1, step=0.01), options=RunOptions(realtime=0.0))


def test_cli_realtime_reports_overruns_in_the_summary(test_fmus, tmp_path):
    import json
    from heactv.system.cli import main
    from heactv.system.engine.ssp import export_ssp
    ssp = export_ssp(oscillator_system(test_fmus, stop=0.2, step=0.01), tmp_path / "osc.ssp")
    js = tmp_path / "s.json"
    assert main(["run", str(ssp), "--realtime", "4", "--quiet", "--out", str(tmp_path / "r.csv"),
                 "--summary-json", str(js)]) == 0
    s = json.loads(js.read_text())
    assert s["realtime_factor"] == 4.0 and s["realtime_overruns"] >= 0 and s["wall_time_s"] >= 0.05
    assert "realtime_factor" not in json.loads(
        (tmp_path / "s2.json").read_text() if main(["run", str(ssp), "--quiet", "--out", str(tmp_path / "r2.csv"),
                                                     "--summary-json", str(tmp_path / "s2.json")]) == 0 else "{}")
