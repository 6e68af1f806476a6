"""Repeated runs in one process reuse instances (fmi2Reset) instead of instantiating again.

Every fmi2Instantiate of a pythonfmu FMU executes the FMU's Python module again and pythonfmu
keeps each class it made, so before the instance pool repeated ``simulate()`` calls grew RSS
by about 0.07 MiB a call (docs/reliability.md).  A reset instance must give the same numbers
as a fresh one, a failed run's instances are never reused, and an FMU whose fmi2Reset fails
is freed instead.
"""
from __future__ import annotations

import gc

import numpy as np
import pytest

from heactv.system.engine.description import Experiment, System
from heactv.system.engine.errors import SimulationError
from heactv.system.engine.fmu import Instance, load_fmu
from heactv.system.engine.master import simulate

from cfault.build import build_cfault_fmu, compiler
from oscillator.fixtures import oscillator_system, test_fmus  # noqa: F401


@pytest.fixture(scope="module")
def cfault(tmp_path_factory):
    if compiler() is None:
        pytest.skip("no C compiler (gcc/cc or $CC): the C FMU tests/cfault cannot be built")
    return build_cfault_fmu(tmp_path_factory.mktemp("cfault"))


def _columns(res) -> np.ndarray:
    return np.array([res.column(c) for c in res.columns], dtype=float)


def _classes_named(name: str) -> int:
    gc.collect()
    return sum(1 for o in gc.get_objects() if isinstance(o, type) and o.__name__ == name)


def test_released_instance_is_handed_back_reset(test_fmus):
    fmu = load_fmu(test_fmus["gain"])
    a = Instance.acquire(fmu, "reuse_g")
    a.set("k", 7.0)
    a.setup_experiment(0.0, 1.0)
    a.enter_initialization_mode()
    a.exit_initialization_mode()
    a.terminate()
    a.release()
    b = Instance.acquire(fmu, "reuse_g")
    assert b is a
    # fmi2Reset: the parameter is back at its start value
    assert b.get("k") == pytest.approx(float(fmu.variables["k"].start), abs=0.0)
    other = Instance.acquire(fmu, "another_name")
    assert other is not b  # an instance keeps its instance name: reused only under it
    other.free()
    b.free()
    assert Instance.acquire(fmu, "reuse_g") is not b  # a freed instance is never handed out
    Instance.acquire(fmu, "reuse_g").free()


def test_repeated_runs_are_identical_and_make_no_classes(test_fmus):
    system = oscillator_system(test_fmus, stop=1.0, step=0.01)
    first = _columns(simulate(system))
    before = _classes_named("HeactvTestMass")
    for _ in range(5):
        np.testing.assert_array_equal(_columns(simulate(system)), first)  # bit-identical after fmi2Reset
    # an fmi2Instantiate of a pythonfmu FMU makes a class that stays alive; the reused
    # instances make none
    assert _classes_named("HeactvTestMass") == before


def test_failed_run_does_not_reuse_and_reset_failure_frees(cfault):
    def system(mode, fail_time=1e30):
        s = System("cfault", experiment=Experiment(stop_time=0.5, step=0.1))
        s.add("f", cfault, dict(fail_mode=float(mode), fail_time=fail_time, x0=1.0))
        return s

    good = _columns(simulate(system(0)))
    # fmi2Reset refused (mode 6): the run completes, its instance is freed, not pooled, and
    # the next run instantiates afresh with the same numbers
    res6 = simulate(system(6))
    assert res6.status == "completed"
    np.testing.assert_array_equal(_columns(simulate(system(0))), good)
    fresh = Instance.acquire(load_fmu(cfault), "f")
    assert fresh.get("fail_mode") == 0.0  # not the mode-6 instance (its fail_mode is 6)
    fresh.free()
    # a run that fails (mode 5: fmi2Error at t = 0.2 s) frees its instance
    with pytest.raises(SimulationError) as ei:
        simulate(system(5, fail_time=0.2))
    assert ei.value.result.status == "failed"
    inst = Instance.acquire(load_fmu(cfault), "f")
    assert inst.get("fail_mode") == 0.0
    inst.free()
    np.testing.assert_array_equal(_columns(simulate(system(0))), good)


def test_reuse_can_be_switched_off(test_fmus, monkeypatch):
    fmu = load_fmu(test_fmus["gain"])
    a = Instance.acquire(fmu, "off_g")
    a.setup_experiment(0.0, 1.0)
    a.enter_initialization_mode()
    a.exit_initialization_mode()
    a.terminate()
    monkeypatch.setenv("HEACTV_REUSE_INSTANCES", "0")
    a.release()  # freed: reuse is off
    b = Instance.acquire(fmu, "off_g")
    assert b is not a
    b.free()
