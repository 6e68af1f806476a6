"""Smoke test of ``heactv bench --quick`` (keys only; speed is never asserted in tests).

About 20 s here: it starts two LocalClusters and runs libcosim in a child process.
"""
from __future__ import annotations

import json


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
                                    "gs_logic_ratio", "jacobi_logic_ratio", "libcosim_whole_process_ratio"}
