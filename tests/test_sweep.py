"""Parameter sweeps (heactv.system.studies.sweep): cluster == serial, failures reported, SPEC checks."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from heactv.components.errors import HeactvError
from heactv.system.engine.errors import UsageError
from heactv.system.studies.sweep import TaskFailure, expand, parse_spec, run_sweep, run_tasks, write_table

#: per-run bookkeeping that legitimately differs between the serial and the cluster run
VOLATILE = ("wall_time_s", "worker_pid", "worker_fmu_extractions", "worker_instantiations")


def _spec(**sweep):
    return {"sweep": {"stop_time": 1.0, "step": 0.01, "stop_condition": "none", **sweep},
            "parameters": {"vehicle.W": {"values": [3000.0, -5.0, 3433.5, 4000.0]}},
            "outputs": {"summary": ["distance_m", "max_sinkage_m", "mean_slip"],
                        "columns": ["final:vehicle.v", "final:vehicle.z", "mean:plenum.p_cushion"]}}


@pytest.fixture(scope="module")
def sweeps():
    spec = parse_spec(_spec())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        serial = run_sweep(spec, workers=0, progress=False)
        cluster = run_sweep(spec, workers=2, progress=False)
    return spec, serial, cluster


def test_cluster_equals_serial_bit_for_bit(sweeps):
    spec, serial, cluster = sweeps
    assert [r["run_id"] for r in cluster] == [0, 1, 2, 3]
    for a, b in zip(serial, cluster):
        keys = [k for k in a if k not in VOLATILE]
        assert keys == [k for k in b if k not in VOLATILE]
        for k in keys:
            assert a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k])), \
                f"run {a['run_id']}: {k}: serial {a[k]!r} != cluster {b[k]!r}"
    ok = [r for r in serial if r["status"] == "completed"]
    assert len(ok) == 3
    # the heavier vehicle sinks deeper (after 1 s: every run starts at the default static sinkage z0)
    assert ok[2]["final:vehicle.z"] > ok[0]["final:vehicle.z"]


def test_failed_run_reported_with_its_parameters(sweeps):
    _, serial, cluster = sweeps
    for rows in (serial, cluster):
        bad = [r for r in rows if r["status"] == "failed"]
        assert len(bad) == 1
        assert bad[0]["vehicle.W"] == -5.0 and bad[0]["run_id"] == 1
        assert "W" in bad[0]["error"] and "-5" in bad[0]["error"], bad[0]["error"]
        assert bad[0]["distance_m"] is None
        assert all(r["status"] == "completed" and r["error"] is None for r in rows if r is not bad[0])


def test_fmus_extracted_once_per_worker(sweeps):
    from heactv.system.studies.sweep import build_tasks
    spec, _, cluster = sweeps
    system, _ = build_tasks(spec)
    n_files = len({str(c.fmu) for c in system.components.values()})
    pids = [r["worker_pid"] for r in cluster]
    assert len(set(pids)) <= 2
    # a worker extracts each FMU file once, whatever the number of runs it does (4 runs, 2 workers)
    for r in cluster:
        assert r["worker_fmu_extractions"] == n_files, (r["run_id"], r["worker_fmu_extractions"], n_files)


def test_runs_reuse_the_instances_of_the_run_before(sweeps):
    """The serial sweep's runs are one process's runs in run_id order: a run after a completed
    one instantiates nothing (its FMUs were reset and handed back); after the failed run (its
    instances freed) the next run instantiates every component again.  The cluster's rows equal
    the serial ones bit for bit (test above), reuse included."""
    from heactv.system.studies.sweep import build_tasks
    spec, serial, _ = sweeps
    system, _ = build_tasks(spec)
    n = len(system.components)
    counts = [r["worker_instantiations"] for r in serial]
    for before, after, prev in zip(counts, counts[1:], serial):
        made = after - before
        assert made == (0 if prev["status"] == "completed" else n), (prev["run_id"], prev["status"], made)


def test_table_parquet_and_csv(sweeps, tmp_path):
    import pyarrow.parquet as pq
    spec, serial, _ = sweeps
    pq_path, csv_path = write_table(serial, tmp_path)
    t = pq.read_table(pq_path).to_pylist()
    assert len(t) == 4
    assert t[2]["final:vehicle.z"] == serial[2]["final:vehicle.z"]
    assert t[1]["status"] == "failed" and t[1]["distance_m"] is None
    lines = csv_path.read_text().splitlines()
    assert len(lines) == 5 and lines[0].startswith("run_id,vehicle.W,")


def _square(x):
    if x == 3:
        raise ValueError("three is not allowed")
    return x * x


def test_run_tasks_serial_failure_is_reported():
    out = run_tasks(_square, [1, 2, 3, 4], workers=0, progress=False)
    assert out[:2] == [1, 4] and out[3] == 16
    assert isinstance(out[2], TaskFailure) and out[2].params == 3
    assert "three is not allowed" in out[2].error


def test_expand_grid_times_seeded_draws():
    spec = parse_spec({"sweep": {"samples": 3, "seed": 7},
                       "parameters": {"vehicle.W": {"grid": {"start": 3000.0, "stop": 4000.0, "num": 2}},
                                      "terrain.soil.k_p": {"distribution": "lognormal", "mean": 11.0,
                                                           "sigma": 0.1}},
                       "outputs": {"summary": ["distance_m"]}})
    runs = expand(spec)
    assert len(runs) == 6
    rng = np.random.default_rng(7)
    draws = rng.lognormal(11.0, 0.1, 3)
    np.testing.assert_array_equal([r["terrain.soil.k_p"] for r in runs], np.tile(draws, 2),
                                  err_msg="draws reproducible from the seed")
    assert [r["vehicle.W"] for r in runs] == [3000.0] * 3 + [4000.0] * 3
    assert expand(spec) == runs


@pytest.mark.parametrize("data, message", [
    ({"parameters": {}, "outputs": {"summary": ["distance_m"]}}, "[parameters] is missing"),
    ({"parameters": {"W": {"values": [1.0]}}, "outputs": {"summary": ["distance_m"]}}, "component.parameter"),
    ({"parameters": {"vehicle.W": {"values": [1.0], "grid": {}}}, "outputs": {"summary": ["distance_m"]}},
     "exactly one of"),
    ({"parameters": {"vehicle.W": {"distribution": "cauchy"}}, "outputs": {"summary": ["distance_m"]}},
     "unknown distribution"),
    ({"parameters": {"vehicle.W": {"distribution": "normal", "mean": 1.0}}, "outputs": {"summary": ["x"]}},
     "needs exactly mean, std"),
    ({"parameters": {"vehicle.W": {"distribution": "uniform", "low": 1.0, "high": 2.0}},
      "outputs": {"summary": ["distance_m"]}}, "sweep.samples"),
    ({"parameters": {"vehicle.W": {"values": [1.0]}}, "outputs": {"summary": ["speed"]}}, "unknown quantity"),
    ({"parameters": {"vehicle.W": {"values": [1.0]}}, "outputs": {"columns": ["avg:vehicle.z"]}},
     "STAT:component.variable"),
    ({"parameters": {"vehicle.W": {"values": ["heavy"]}}, "outputs": {"summary": ["distance_m"]}},
     "not a number"),
    ({"sweep": {"step": -1.0}, "parameters": {"vehicle.W": {"values": [1.0]}},
      "outputs": {"summary": ["distance_m"]}}, "sweep.step must be > 0"),
    ({"sweep": {"system": "nowhere.ssp"}, "parameters": {"vehicle.W": {"values": [1.0]}},
      "outputs": {"summary": ["distance_m"]}}, "file not found"),
    ({"sweeps": {}}, "unknown section"),
])
def test_spec_errors(data, message):
    with pytest.raises(HeactvError) as exc:
        parse_spec(data, "spec.toml")
    assert message in str(exc.value), str(exc.value)


def test_unknown_parameter_name_is_refused_before_running():
    spec = parse_spec({"parameters": {"vehicle.no_such": {"values": [1.0]}},
                       "outputs": {"summary": ["distance_m"]}}, "spec.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(HeactvError, match="component 'vehicle' has no variable 'no_such'"):
            run_sweep(spec, workers=0)


def test_cli_sweep(tmp_path):
    from heactv.system.cli import main
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nstop_time = 0.2\nstep = 0.01\nstop_condition = "none"\n'
                    '[parameters."vehicle.W"]\nvalues = [3000.0, 3500.0]\n'
                    '[outputs]\nsummary = ["distance_m"]\ncolumns = ["max:vehicle.z"]\n')
    rc = main(["sweep", str(spec), "--workers", "0", "--out", str(tmp_path / "o"), "--quiet"])
    assert rc == 0
    assert (tmp_path / "o" / "sweep.parquet").is_file() and (tmp_path / "o" / "sweep.png").is_file()
    bad = tmp_path / "bad.toml"
    bad.write_text("[parameters]\n")
    assert main(["sweep", str(bad)]) == 2


def test_isolated_sweep_equals_the_in_process_one(sweeps):
    """`heactv sweep --isolate`: every run's chosen FMUs in child processes, the same rows."""
    spec, serial, _ = sweeps
    small = parse_spec(_spec(stop_time=0.2))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = run_sweep(small, workers=0, progress=False)
        isolated = run_sweep(small, workers=0, progress=False, isolate=["propeller", "plenum"], step_timeout=30.0)
    strip = lambda rows: [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]  # noqa: E731
    assert strip(isolated) == strip(plain)
    assert [r["status"] for r in isolated].count("failed") == 1   # W = -5: refused, as in process
    with pytest.raises(UsageError, match="unknown component 'nope'"):
        run_sweep(small, workers=0, progress=False, isolate=["nope"])
