"""Every command and study runs the default scenario's own experiment (its algorithm at its
step) unless told otherwise: each builds its master through heactv.system.engine.run.make_master,
which is spied on here (the spy stops the run at once: only the experiment it was given is
looked at).  The accuracy study and the bench's overhead modes compare algorithms on purpose
and are not in the list."""
from __future__ import annotations

import warnings

import pytest

import heactv.system.engine.run as run_module
from heactv.system.vehicle.scenario import SCENARIO, default_system, plain_system

OWN = (SCENARIO["algorithm"], SCENARIO["step_s"])


class _Stop(Exception):
    pass


@pytest.fixture
def seen(monkeypatch):
    got = []
    real = run_module.make_master

    def spy(system, experiment=None, options=None):
        ex = experiment or system.experiment
        got.append((ex.algorithm, ex.step))
        real(system, experiment, options)   # builds (checks) the master, then stops
        raise _Stop

    monkeypatch.setattr(run_module, "make_master", spy)
    return got


def test_validation_runs(seen):
    from heactv.system.studies import validation
    with pytest.raises(_Stop):
        validation._run_summary(plain_system())
    with pytest.raises(_Stop):
        validation.steady_run(3433.5, 10.0, fast=True)
    assert seen == [OWN, OWN]


def test_estimator_evaluation_run(seen):
    from heactv.system.studies import estimation
    with pytest.raises(_Stop):
        estimation.run_one({"seed": 0, "distance_m": 1.0})
    assert seen == [OWN]


def test_sweep_run(seen):
    from heactv.system.studies.sweep import build_tasks, parse_spec, run_one
    spec = parse_spec({"sweep": {"stop_time": 1.0}, "parameters": {"vehicle.W": {"values": [3433.5]}},
                       "outputs": {"summary": ["distance_m"]}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, tasks = build_tasks(spec)
    row = run_one(tasks[0])
    assert row["status"] == "failed" and "_Stop" in row["error"]   # the spy ended it
    assert seen == [OWN]


def test_bench_real_time_run(seen):
    from heactv.system.studies import bench
    with pytest.raises(_Stop):
        bench._run_for(default_system(), 0.1)
    assert seen == [OWN]


def test_cli_run_and_compare(seen, tmp_path):
    from heactv.system.cli import main
    from heactv.fmus.build import ensure_fmus
    with pytest.raises(_Stop):
        main(["run", "--out", str(tmp_path / "r.csv"), "--quiet"])
    with pytest.raises(_Stop):
        main(["compare", "--replace", f"propeller={ensure_fmus(['propeller'])['propeller']}",
              "--out", str(tmp_path / "cmp")])
    assert seen == [OWN, OWN]
