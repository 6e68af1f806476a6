"""The batched exchange (one fmi2SetReal/fmi2GetReal per port group) gives exactly the
results of the per-variable exchange, for Jacobi and Gauss-Seidel, on the default system
with sensors and estimator (every recorded column, bit for bit)."""
from __future__ import annotations

import numpy as np
import pytest

from heactv.system.vehicle.scenario import default_system
from heactv.system.engine.algorithms import AfterStepJacobi
from heactv.system.engine.master import Master


class _PerVariableMaster(Master):
    """The exchange one fmi2SetReal/fmi2GetReal per variable (the path before batching)."""

    def exchange_plan(self, due):
        return None

    def component_ports(self):
        return None


@pytest.fixture(scope="module")
def system():
    return default_system(estimation=True)


@pytest.mark.parametrize("algorithm,sampling", [("jacobi", "consistent"), ("gauss-seidel", "consistent"),
                                                ("jacobi", "after-step")])
def test_batched_exchange_is_bit_identical(system, algorithm, sampling):
    kw = dict(step=0.01, stop_time=1.0, algorithm=algorithm, keep_in_memory=True, stop_condition=None,
              output_sampling=sampling)
    fast = Master(system, **kw).run()
    slow = _PerVariableMaster(system, **kw).run()
    assert fast.status == slow.status == "completed", (fast.reason, slow.reason)
    assert fast.columns == slow.columns
    for name in fast.columns:
        np.testing.assert_array_equal(fast.column(name), slow.column(name),
                                      err_msg=f"{algorithm}: column {name}")


def test_batched_ports_are_used(system):
    """The Gauss-Seidel loop runs on the batched ports here (not the per-variable path):
    one input op per component with connected inputs, together covering every connection."""
    seen = {}

    class _Spy(Master):
        def component_ports(self):
            seen["ports"] = super().component_ports()
            return seen["ports"]

    _Spy(system, step=0.01, stop_time=0.05, algorithm="gauss-seidel", keep_in_memory=False,
         stop_condition=None).run()
    ports = seen["ports"]
    assert ports is not None and set(ports) == set(system.components)
    n_in = sum(len(p.inputs.keys) for p in ports.values() if p.inputs is not None)
    assert n_in == len(system.connections), f"{n_in} batched inputs for {len(system.connections)} connections"


def test_lean_after_step_loop_keeps_the_master_state(system):
    """The lean after-step loop (algorithms.AfterStepJacobi) is the one used for plain Jacobi; run
    without observers it still leaves the published outputs, the inputs and the doStep counts
    exactly as the per-variable path does, also when stopped by a stop condition."""
    used = []

    class _Spy(Master):
        def stepping(self):
            algorithm = super().stepping()
            if isinstance(algorithm, AfterStepJacobi):
                used.append(True)
            return algorithm

    for cond in (None, "vehicle.x >= 0.5"):
        kw = dict(step=0.01, stop_time=2.0, keep_in_memory=False, output_sampling="after-step",
                  stop_condition=cond)
        fast, slow = _Spy(system, **kw), _PerVariableMaster(system, **kw)
        rf, rs = fast.run(), slow.run()
        assert used, "the lean loop was not used"
        assert (rf.status, rf.steps, rf.end_time) == (rs.status, rs.steps, rs.end_time), (rf.reason, rs.reason)
        assert rf.dosteps == rs.dosteps
        assert fast.published == slow.published, cond
        assert fast.inputs_now == slow.inputs_now, cond
        used.clear()
