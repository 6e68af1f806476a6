"""Sensors: seeded reproducibility, noise statistics, sample-and-hold, dropout, FMU."""
from __future__ import annotations

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from heactv.components._subsystem import simulate
from heactv.components.sensors import SENSOR_NAMES, SOURCES, SensorParams, Sensors

from _fmi import build_module_fmu, free, open_slave, replay_from_saved_state

FMU_NAME = "sensors"
TRUTH = {"omega_sprocket": 28.0, "v": 2.7, "a_x": 0.3, "z": 0.065, "p_cushion": 2000.0,
         "v_bus": 12.4, "i_batt": 60.0}


def _inputs(n, model=Sensors):
    return np.tile([TRUTH[s.name] for s in model.inputs], (n, 1))


def _varying_inputs(times):
    u = _inputs(len(times))
    u[:, 1] = 2.0 + 0.5 * np.sin(times)          # v
    u[:, 2] = 0.5 * np.cos(times)                # a_x
    u[:, 3] = 0.06 + 0.01 * np.sin(3 * times)    # z
    return u


def _col(name):
    return Sensors.index("outputs")[name]


def test_params_documented():
    for name in SENSOR_NAMES:
        info = {i.name: i for i in SensorParams.info()}
        for suffix in ("sigma", "rate", "dropout_start", "dropout_end"):
            assert f"{name}_{suffix}" in info
        assert info[f"{name}_sigma"].source.startswith("datasheet class:")
        assert info[f"{name}_sigma"].default == SOURCES[name][0]
    assert SensorParams().v_sigma == 0.05 and SensorParams().z_sigma == 0.01


def test_same_seed_same_numbers_different_seed_different():
    t = np.arange(0.0, 2.0, 0.01)
    u = _varying_inputs(t)
    a = simulate(Sensors(SensorParams(seed=7)), t, u)
    b = simulate(Sensors(SensorParams(seed=7)), t, u)
    c = simulate(Sensors(SensorParams(seed=8)), t, u)
    assert np.array_equal(a, b)
    meas = [_col(f"{n}_meas") for n in SENSOR_NAMES]
    for j in meas:
        assert not np.array_equal(a[1:, j], c[1:, j])
    # a second run of the same model instance repeats the numbers (initial_state restarts the generators)
    m = Sensors(SensorParams(seed=7))
    assert np.array_equal(simulate(m, t, u), simulate(m, t, u))


def test_noise_statistics_match_parameters():
    n = 20000
    rates = {f"{s}_rate": 1000.0 for s in SENSOR_NAMES}
    p = SensorParams(seed=11, a_x_bias_q=0.0, **rates)
    h = 1e-3
    t = np.arange(n + 1) * h
    y = simulate(Sensors(p), t, _inputs(len(t)))[1:]   # samples 0..n-1 (the first output precedes sampling)
    for name in SENSOR_NAMES:
        err = y[:, _col(f"{name}_meas")] - TRUTH[name]
        sigma = getattr(p, f"{name}_sigma")
        if name == "a_x":
            bias = y[0, _col("a_x_bias")]
            assert np.all(y[:, _col("a_x_bias")] == bias)          # constant bias (q = 0)
            assert abs(err.mean() - bias) < 4 * sigma / np.sqrt(n)
            assert bias != 0.0 and abs(bias) < 5 * p.a_x_bias_sigma
            err = err - bias
        else:
            assert abs(err.mean()) < 4 * sigma / np.sqrt(n)
        assert abs(err.std(ddof=1) / sigma - 1.0) < 0.03, name


def test_bias_random_walk_statistics():
    # Var(b_k - b_0) = q k T_s, over many seeds
    q, T_s, k = 1e-4, 0.01, 100
    p0 = dict(a_x_bias_q=q, a_x_rate=100.0)
    t = np.arange(k + 2) * T_s
    ends = []
    for seed in range(200):
        y = simulate(Sensors(SensorParams(seed=seed, **p0)), t, _inputs(len(t)))
        ends.append(y[-1, _col("a_x_bias")] - y[1, _col("a_x_bias")])
    assert abs(np.std(ends) / np.sqrt(q * k * T_s) - 1.0) < 0.15


def test_sample_and_hold_on_the_grid_and_step_independent():
    t = np.arange(0.0, 3.0, 0.01)
    y = simulate(Sensors(SensorParams(seed=1)), t, _varying_inputs(t))
    v = y[:, _col("v_meas")]
    changes = t[1:][np.diff(v) != 0.0]
    # sample 0 (truth at t0) is taken in the first step; then GNSS at 10 Hz changes only on the 0.1 s grid
    assert changes[0] == pytest.approx(0.01)
    assert np.allclose(changes[1:] / 0.1, np.round(changes[1:] / 0.1), atol=1e-9)
    assert len(changes) == 30
    # constant truth: the outputs on common points do not depend on the step size
    t1, t2 = np.arange(0.0, 2.0, 0.01), np.arange(0.0, 2.0, 0.05)
    y1 = simulate(Sensors(SensorParams(seed=3)), t1, _inputs(len(t1)))
    y2 = simulate(Sensors(SensorParams(seed=3)), t2, _inputs(len(t2)))
    assert np.array_equal(y1[::5][1:], y2[1:])


def test_dropout_holds_last_value_and_flags_invalid():
    p = SensorParams(seed=2, v_dropout_start=1.0, v_dropout_end=2.0)
    t = np.arange(0.0, 3.0, 0.01)
    y = simulate(Sensors(p), t, _varying_inputs(t))
    v, ok = y[:, _col("v_meas")], y[:, _col("v_valid")]
    inside = (t > 1.0 + 1e-9) & (t < 2.0 - 1e-9)
    assert np.all(ok[inside] == 0.0)
    assert np.all(ok[(t > 0.0) & (t < 1.0 - 1e-9)] == 1.0) and np.all(ok[t >= 2.0 - 1e-9] == 1.0)
    assert np.all(np.isfinite(y))
    assert np.all(v[inside] == v[np.searchsorted(t, 1.0 - 1e-9) - 1])    # held last value
    # other sensors unaffected
    assert np.all(y[1:, _col("z_valid")] == 1.0)
    assert y[0, _col("v_valid")] == 0.0           # nothing sampled before the first step


# -- FMU -----------------------------------------------------------------------------------
fmu_path = build_module_fmu(FMU_NAME)


def test_fmu_validates(fmu_path):
    assert validate_fmu(str(fmu_path)) == []


def test_fmu_equals_component_and_rollback_is_bit_identical(fmu_path):
    params = {"seed": 5, "v_dropout_start": 0.5, "v_dropout_end": 0.8, "a_x_bias_q": 1e-4}
    times = np.arange(0.0, 1.5, 0.01)
    u = _varying_inputs(times)
    ref = simulate(Sensors(SensorParams(**params)), times, u)
    slave, vrs, _ = open_slave(fmu_path, "sens", parameters=params)
    try:
        first, again, third = replay_from_saved_state(slave, vrs, Sensors, times, u, k_save=60)
    finally:
        free(slave)
    np.testing.assert_allclose(first, ref, rtol=0, atol=1e-12)
    assert np.array_equal(again, first)
    assert np.array_equal(third, first)


def test_battery_current_range_fits_the_bus():
    """The current transducer's range covers the 300-370 A bus (issue 16) and clips beyond it."""
    p = SensorParams()
    assert p.i_batt_range >= 370.0 + 6 * p.i_batt_sigma
    j = SENSOR_NAMES.index("i_batt")
    times = np.arange(0.0, 1.0, 0.01)
    for true, expect_clipped in ((350.0, False), (900.0, True), (-900.0, True)):
        u = _inputs(len(times))
        u[:, j] = true
        y = simulate(Sensors(SensorParams(seed=3)), times, u)[:, _col("i_batt_meas")]
        if expect_clipped:
            assert np.all(np.abs(y[1:]) == p.i_batt_range)
        else:
            assert np.all(np.abs(y[1:] - true) < 6 * p.i_batt_sigma)
            assert np.std(y[1:]) > 0.2 * p.i_batt_sigma
