"""Estimator: steady-state gain = control.dlqe, outage behaviour, consistency, FMU."""
from __future__ import annotations

import copy

import control
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from heactv.components._subsystem import simulate
from heactv.components.estimator import IB, IV, IZ, IZD, Estimator, EstimatorParams
from heactv.components.sensors import SensorParams, Sensors

from _fmi import build_module_fmu, free, open_slave, replay_from_saved_state

FMU_NAME = "estimator"
R_SPROCKET = 0.1


def _col(name):
    return Estimator.index("outputs")[name]


def _scenario(t, seed=1, **sensor_params):
    """Truth (ramp to 2.78 m/s at 0.5 m/s2, 2 % slip, 65 mm sinkage) -> sensors -> estimator inputs."""
    v = np.minimum(0.5 * t, 2.78)
    a = np.where(0.5 * t < 2.78, 0.5, 0.0)
    slip = 0.02
    S = Sensors(SensorParams(seed=seed, **sensor_params))
    U = np.zeros((len(t), 7))
    U[:, 0] = v / (R_SPROCKET * (1 - slip))
    U[:, 1] = v
    U[:, 2] = a
    U[:, 3] = 0.065
    U[:, 5] = 12.0
    Y = simulate(S, t, U)
    o = Sensors.index("outputs")
    ui = np.column_stack([Y[:, o[n]] for n in (
        "omega_sprocket_meas", "omega_sprocket_valid", "v_meas", "v_valid",
        "a_x_meas", "a_x_valid", "z_meas", "z_valid")])
    return ui, Y[:, o["a_x_bias"]], v


@pytest.mark.parametrize("filter_type", [0, 1])
def test_linear_case_gain_equals_dlqe(filter_type):
    # encoder invalid: the filter is linear (v, b with GNSS; z, z_dot with the ultrasonic)
    p = EstimatorParams(filter_type=filter_type, rate_v=100.0, rate_z=100.0)
    m = Estimator(p)
    t = np.arange(0.0, 30.0, 0.01)
    u = np.zeros((len(t), 8))
    u[:, 3] = u[:, 5] = u[:, 7] = 1.0
    simulate(m, t, u)
    T, F, Q, _, _ = m._matrices()
    idx = [IV, IZ, IZD, IB]
    A, QN = F[np.ix_(idx, idx)], Q[np.ix_(idx, idx)]
    C = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    RN = np.diag([p.sigma_v ** 2, p.sigma_z ** 2])
    L, P, _ = control.dlqe(A, np.eye(4), C, QN, RN)
    # the filter's converged gain (one column per scalar update; the two blocks are decoupled)
    K = np.column_stack([m.last_K["v"][idx], m.last_K["z"][idx]])
    # dlqe is the predictor form x[n+1] = A x[n] + L (y - C x): L = A K
    np.testing.assert_allclose(A @ K, L, rtol=1e-6, atol=1e-9 * np.abs(L).max())
    np.testing.assert_allclose(K, P @ C.T @ np.linalg.inv(C @ P @ C.T + RN), rtol=1e-6,
                               atol=1e-9 * np.abs(K).max())


@pytest.mark.parametrize("filter_type", [0, 1])
def test_gnss_outage_slip_std_grows_monotonically(filter_type):
    t = np.arange(0.0, 30.0, 0.01)
    ui, bias, v = _scenario(t, seed=4, v_dropout_start=15.0, v_dropout_end=25.0)
    y = simulate(Estimator(EstimatorParams(filter_type=filter_type)), t, ui)
    s = y[:, _col("slip_std")]
    outage = (t >= 15.2) & (t <= 25.0)
    # monotonic on the 0.1 s grid; between single 10 ms instants an encoder update (whose
    # Jacobian depends on the estimate) may shave off a few 1e-4 of the value
    assert np.all(np.diff(s[outage][::10]) > 0.0)
    step = np.diff(s[outage]) / s[outage][:-1]
    assert step.min() > -1e-3
    assert s[outage][-1] > 2.0 * s[np.searchsorted(t, 14.9)]
    assert y[np.searchsorted(t, 24.9), _col("v_std")] > 2.0 * y[np.searchsorted(t, 14.9), _col("v_std")]
    # after the outage the GNSS brings it back down
    assert s[-1] < 0.5 * s[outage][-1]


@pytest.mark.parametrize("filter_type", [0, 1])
def test_estimates_consistent(filter_type):
    t = np.arange(0.0, 30.0, 0.01)
    ui, bias, v = _scenario(t, seed=2)
    y = simulate(Estimator(EstimatorParams(filter_type=filter_type)), t, ui)
    late = t > 10.0
    for name, truth in (("v", v), ("slip", 0.02), ("z", 0.065), ("bias", bias)):
        err = y[late, _col(f"{name}_hat")] - (truth[late] if np.ndim(truth) else truth)
        std = y[late, _col(f"{name}_std")]
        # |error| within 3 sigma for >= 95 % of the time
        assert np.mean(np.abs(err) < 3 * std) > 0.95, name
    for m in ("nis_v", "nis_omega", "nis_z"):
        assert 0.3 < np.mean(y[late, _col(m)]) < 3.0, m


def test_ekf_and_ukf_agree_on_this_mildly_nonlinear_case():
    t = np.arange(0.0, 10.0, 0.01)
    ui, _, _ = _scenario(t, seed=3)
    a = simulate(Estimator(EstimatorParams(filter_type=0)), t, ui)
    b = simulate(Estimator(EstimatorParams(filter_type=1)), t, ui)
    np.testing.assert_allclose(a[-1, :10], b[-1, :10], rtol=1e-3, atol=1e-5)


@pytest.mark.parametrize("filter_type", [0, 1])
def test_extra_state_round_trip_is_exact(filter_type):
    t = np.arange(0.0, 4.01, 0.01)
    ui, _, _ = _scenario(t, seed=5)
    m = Estimator(EstimatorParams(filter_type=filter_type))
    x = m.initial_state()
    for k in range(200):
        x = m.advance(t[k], 0.01, x, ui[k])
    saved = (x.copy(), m.get_extra_state())
    saved = copy.deepcopy(saved)
    runs = []
    for _ in range(2):
        m.set_extra_state(copy.deepcopy(saved[1]))
        xx = saved[0].copy()
        out = []
        for k in range(200, 400):
            xx = m.advance(t[k], 0.01, xx, ui[k])
            out.append(m.outputs_of(t[k + 1], xx, ui[k]))
        runs.append(np.array(out))
    assert np.array_equal(runs[0], runs[1])


# -- FMU -----------------------------------------------------------------------------------
fmu_path = build_module_fmu(FMU_NAME)


def test_fmu_validates(fmu_path):
    assert validate_fmu(str(fmu_path)) == []


@pytest.mark.parametrize("filter_type", [0, 1])
def test_fmu_equals_component_and_rollback_is_bit_identical(fmu_path, filter_type):
    times = np.arange(0.0, 3.0, 0.01)
    ui, _, _ = _scenario(times, seed=6, v_dropout_start=1.0, v_dropout_end=2.0)
    ref = simulate(Estimator(EstimatorParams(filter_type=filter_type)), times, ui)
    slave, vrs, _ = open_slave(fmu_path, f"est{filter_type}", parameters={"filter_type": filter_type})
    try:
        first, again, third = replay_from_saved_state(slave, vrs, Estimator, times, ui, k_save=120)
    finally:
        free(slave)
    np.testing.assert_allclose(first, ref, rtol=0, atol=1e-12)
    assert np.array_equal(again, first)
    assert np.array_equal(third, first)
