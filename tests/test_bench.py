"""Smoke test of ``heactv bench --quick`` (keys only; speed is never asserted in tests).

About 20 s here: it starts two LocalClusters and runs libcosim in a child process.
"""
from __future__ import annotations

import json

from oscillator.fixtures import test_fmus  # noqa: F401


def test_bench_quick_json_keys(tmp_path):
    from heactv.system.studies.bench import KEYS
    from heactv.system.cli import main
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    for k in KEYS:
        assert k in data, k
    assert {"cpu", "cores", "python", "versions"} <= set(data["machine"])
    assert set(data["targets"]) == {"master_overhead_ratio", "libcosim_speed_ratio", "realtime_factor",
                                    "sweep_speedup_2_workers", "startup_s", "estimator_step_us",
                                    "gs_logic_ratio", "jacobi_logic_ratio", "libcosim_whole_process_ratio",
                                    "adaptive_wall_ratio"}


def test_adaptive_wall_ratio_is_taken_at_equal_error(test_fmus):
    """bench_adaptive on the coupled oscillators: the reference is the fixed step's algorithm at a
    tenth of the step; the chosen adaptive run's error is at most the fixed step's, and the ratio is
    its wall time over the fixed step's."""
    from heactv.system.studies import bench
    from oscillator.fixtures import oscillator_system
    s = oscillator_system(test_fmus, stop=2.0, step=0.01)
    r = bench.bench_adaptive(s, 2.0, tolerances=(1e-2, 1e-3), variables=("m1.x", "m2.x"))
    assert r["adaptive_fixed_steps"] == 200 and r["adaptive_fixed_error"] > 0.0
    ok = [x for x in r["adaptive_runs"] if x["error"] <= r["adaptive_fixed_error"]]
    if ok:
        best = min(ok, key=lambda x: x["wall_s"])
        assert r["adaptive_wall_ratio"] == best["wall_s"] / r["adaptive_fixed_wall_s"]
    else:
        assert r["adaptive_wall_ratio"] is None
