"""The lean loops (engine/algorithms.py: LeanJacobi with multi-rate, LeanGaussSeidel,
AfterStepJacobi) against an independent reference: two first-order lags (the C test FMU
``first_order``, dx/dt = (K u - x)/tau, y = x, integrated exactly for a held input) coupled
crosswise, whose co-simulation is a closed-form discrete recurrence for each algorithm:

    x_i(t + H) = K_i u_i + (x_i(t) - K_i u_i) exp(-H / tau_i)

with ``u_i`` the other lag's output as the algorithm delivers it (Jacobi: both at t_k; Gauss-
Seidel in the order a, b: b sees a at t_k+1; multi-rate: b steps 2h from its own points, its
output held for a in between).  The recurrence below makes the FMU's floating-point operations
in the same order (the C FMUs are compiled with -ffp-contract=off and call the same libm
``exp``), so the results agree bit for bit: the tolerance is 0.

The default scenario's CSV before and after the lean loops was compared by hand (md5,
docs/performance.md): a test cannot keep the old loops.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from heactv.system.engine.algorithms import AfterStepJacobi, LeanGaussSeidel, LeanJacobi
from heactv.system.engine.description import Experiment, System
from heactv.system.engine.master import Master

from cfmu.build import build_all as build_c_fmus
from cfmu.build import unsupported_reason

REASON = unsupported_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=REASON or "")

A = dict(K=2.0, tau=0.5, x0=1.0)
B = dict(K=-0.7, tau=0.2, x0=-0.5)
#: the recurrence makes the FMU's operations in the FMU's order: bit-identical
TOL = 0.0


@pytest.fixture(scope="module")
def first_order(tmp_path_factory):
    return build_c_fmus(tmp_path_factory.mktemp("lean c fmus"))["first_order"]


def two_lags(fmu, stop: float, rate_b: int = 1) -> System:
    s = System("two lags", experiment=Experiment(stop_time=stop))
    s.add("a", fmu, dict(A))
    s.add("b", fmu, dict(B), rate=rate_b)
    s.connect("a.y", "b.u")
    s.connect("b.y", "a.u")
    return s


def lag(x: float, u: float, p: dict, h: float) -> float:
    """first_order.c's model_do_step: the exact step for the input held at u."""
    target = p["K"] * u
    return target + (x - target) * math.exp(-h / p["tau"])


def reference(algorithm: str, h: float, n: int, rate_b: int = 1) -> np.ndarray:
    """Rows (t, a.y, b.y) at the communication points 0..n of the recurrence."""
    xa, xb = A["x0"], B["x0"]
    ya, yb = xa, xb                  # the published outputs
    ua_hold = yb                     # b's output as a sees it (held between b's points)
    rows = [(0.0, ya, yb)]
    for k in range(n):
        if algorithm == "jacobi":
            xa_new = lag(xa, ua_hold, A, h)
            if k % rate_b == 0:      # b steps from its own point with a's output there
                xb = lag(xb, ya, B, rate_b * h)
            xa = xa_new
        else:  # gauss-seidel: a first, then b with a's new output
            xa = lag(xa, yb, A, h)
            xb = lag(xb, xa, B, h)
        ya = xa
        if (k + 1) % rate_b == 0:    # b publishes when it reaches its next point
            yb = xb
            ua_hold = yb
        rows.append(((k + 1) * h, ya, yb))
    return np.array(rows)


def run(system, **kw):
    used = []

    class _Spy(Master):
        def stepping(self):
            algorithm = super().stepping()
            used.append(algorithm)
            return algorithm

    m = _Spy(system, keep_in_memory=True, **kw)
    res = m.run()
    assert res.status == "completed", res.reason
    return m, res, used[0]


@pytest.mark.parametrize("algorithm,sampling,lean", [("jacobi", "consistent", LeanJacobi),
                                                     ("jacobi", "after-step", AfterStepJacobi),
                                                     ("gauss-seidel", "consistent", LeanGaussSeidel),
                                                     ("gauss-seidel", "after-step", LeanGaussSeidel)])
def test_lean_loops_follow_the_closed_form_recurrence(first_order, algorithm, sampling, lean):
    h, n = 0.05, 40
    m, res, used = run(two_lags(first_order, n * h), step=h, algorithm=algorithm, output_sampling=sampling)
    assert type(used) is lean
    ref = reference(algorithm, h, n)
    got = np.column_stack([res.column("time"), res.column("a.y"), res.column("b.y")])
    np.testing.assert_allclose(got, ref, rtol=0, atol=TOL, err_msg=f"{algorithm}, {sampling}")
    # the master's dictionaries are up to date at the end (synced from the flat lists)
    assert m.published[("a", "y")] == ref[-1, 1] and m.published[("b", "y")] == ref[-1, 2]
    assert m.inputs_now[("b", "u")] == ref[-1, 1] and m.inputs_now[("a", "u")] == ref[-1, 2]
    assert res.dosteps == {"a": n, "b": n}


def test_lean_multi_rate_jacobi_follows_the_recurrence(first_order):
    """b steps 2h from its own points with a's output there; a sees b's output held."""
    h, n, rate = 0.025, 80, 2
    m, res, used = run(two_lags(first_order, n * h, rate_b=rate), step=h, algorithm="jacobi")
    assert type(used) is LeanJacobi and len(used.programs) == rate
    ref = reference("jacobi", h, n, rate_b=rate)
    got = np.column_stack([res.column("time"), res.column("a.y"), res.column("b.y")])
    np.testing.assert_allclose(got, ref, rtol=0, atol=TOL)
    assert res.dosteps == {"a": n, "b": n // rate}
    # b's output is held between its points, a's moves every step
    assert got[1, 2] == got[0, 2] and got[2, 2] != got[1, 2] and got[1, 1] != got[0, 1]


def test_lean_loop_without_observers_and_with_a_stop_condition(first_order):
    """No observer (nothing synced per step) and a stop condition (synced every step) give the
    same end state as the recurrence at the point where the run ends."""
    h, n = 0.05, 40
    ref = reference("gauss-seidel", h, n)
    m = Master(two_lags(first_order, n * h), step=h, algorithm="gauss-seidel", keep_in_memory=False)
    res = m.run()
    assert (res.status, res.steps) == ("completed", n)
    assert m.published[("a", "y")] == ref[-1, 1] and m.published[("b", "y")] == ref[-1, 2]
    threshold = float(ref[10, 1])   # a.y falls from x0 = 1 towards K u: crosses this first at row 10
    assert np.all(ref[:10, 1] > threshold)
    m = Master(two_lags(first_order, n * h), step=h, algorithm="gauss-seidel", keep_in_memory=True,
               stop_condition=f"a.y <= {threshold!r}")
    res = m.run()
    assert res.status == "stopped" and res.steps == 10, res.reason
    np.testing.assert_allclose(res.column("a.y"), ref[:11, 1], rtol=0, atol=TOL)


def test_recording_inputs_and_parameters(first_order):
    """Recording reads the flat lists: an input (its value set), an output and a parameter (read
    from the FMU) in one row."""
    h, n = 0.05, 20
    m, res, used = run(two_lags(first_order, n * h), step=h, algorithm="gauss-seidel",
                       record=["b.u", "a.y", "a.K"])
    assert type(used) is LeanGaussSeidel and res.columns == ["time", "b.u", "a.y", "a.K"]
    ref = reference("gauss-seidel", h, n)
    np.testing.assert_allclose(res.column("a.y"), ref[:, 1], rtol=0, atol=TOL)
    # b's input after the exchange at t_k is a's output at t_k
    np.testing.assert_allclose(res.column("b.u"), ref[:, 1], rtol=0, atol=TOL)
    np.testing.assert_allclose(res.column("a.K"), A["K"], rtol=0, atol=TOL)
