"""Propeller on a DC motor (components/propeller.py, fmus/propeller_fmu.py).

The reference result tests/reference/propeller.csv is written by :func:`write_reference`
(``python tests/test_propeller.py``) from :func:`reference_case`.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from heactv.components._subsystem import simulate
from heactv.components.errors import ParameterError
from heactv.components.propeller import (Propeller, PropellerParams, ideal_power, induced_velocity,
                                         shaft_power)

from _fmi import (build_module_fmu, compare_reference_csv, fmu_series, free, open_slave,
                  rollback_step, write_reference_csv)

REFERENCE = Path(__file__).parent / "reference" / "propeller.csv"


def reference_case():
    """Default propeller, 3 s at h = 50 ms: spin-up at 12 V on a 12.5 V bus, a bus sag to
    11 V (clips the command), vehicle speed 0 -> 2.78 m/s, then the command drops to 0."""
    times = np.round(np.arange(61) * 0.05, 12)
    cmd = np.where(times < 2.2, 12.0, 0.0)
    v_bus = np.where((times > 1.0) & (times < 1.5), 11.0, 12.5)
    v_air = np.minimum(times, 1.0) * 2.78
    return Propeller(), times, np.column_stack([np.minimum(cmd, v_bus), v_air])


def write_reference(path: Path = REFERENCE) -> None:
    """Write the reference CSV: time, inputs, outputs (17 significant digits)."""
    model, times, inputs = reference_case()
    write_reference_csv(path, model, times, inputs)


def _run(model, u, t_end, h, x0=None):
    x = model.initial_state() if x0 is None else np.array(x0, float)
    xs = [x]
    for k in range(int(round(t_end / h))):
        x = model.advance(k * h, h, x, u)
        xs.append(x)
    return np.array(xs)


@pytest.mark.parametrize("T", [1.0, 50.0, 100.0, 540.0])
def test_ideal_static_power(T):
    par = PropellerParams()
    A = math.pi * par.D ** 2 / 4
    assert ideal_power(T, 0.0, par.rho, A) == pytest.approx(T ** 1.5 / math.sqrt(2 * par.rho * A), rel=1e-12)


def test_momentum_theory_with_inflow():
    rho, A, T, V = 1.2, 0.95, 120.0, 2.78
    v_i = induced_velocity(T, V, rho, A)
    # actuator disc: T = 2 rho A (V + v_i) v_i
    assert 2 * rho * A * (V + v_i) * v_i == pytest.approx(T, rel=1e-13)
    assert induced_velocity(T, V, rho, A) < induced_velocity(T, 0.0, rho, A)
    assert shaft_power(T, V, rho, A, 1.0) == pytest.approx(ideal_power(T, V, rho, A), rel=1e-14)
    assert shaft_power(T, V, rho, A, 0.72) > ideal_power(T, V, rho, A)


def test_p2_claim_not_reachable():
    """P2: 0.54 kN for 1.8 kW needs a 5.1 m disc even with no losses."""
    A = (540.0 ** 1.5 / 1800.0) ** 2 / (2 * 1.2)
    assert A == pytest.approx(20.25, rel=1e-3)
    assert math.sqrt(4 * A / math.pi) == pytest.approx(5.08, rel=1e-2)
    assert ideal_power(540.0, 0.0, 1.2, PropellerParams().area) > 8000.0


@pytest.mark.parametrize("V,v_air", [(12.0, 0.0), (8.0, 0.0), (12.0, 2.78), (4.0, 4.0)])
def test_steady_state_torque_balance(V, v_air):
    par = PropellerParams()
    model = Propeller(par)
    u = np.array([V, v_air])
    xs = _run(model, u, 40.0, 0.1)
    w = model.steady_speed(V, v_air)
    assert xs[-1, 0] == pytest.approx(w, rel=1e-9)
    y = model.output_dict(0.0, np.array([w]), u)
    # K_t i = Q_aero + b omega at steady state
    assert y["torque"] == pytest.approx(y["P_shaft"] / w + par.b * w, rel=1e-9)
    assert y["current"] == pytest.approx((V - par.K_e * w) / par.R_a, rel=1e-12)
    assert y["thrust"] == pytest.approx(par.k_T * w * w, rel=1e-15)
    assert y["P_electric"] >= y["P_shaft"]
    assert y["P_electric"] == pytest.approx(y["P_shaft"] + par.b * w * w + par.R_a * y["current"] ** 2,
                                            rel=1e-9)


def test_design_point():
    """Sized to P2's 1.8-2.2 kW (issue 16): about 150 N static thrust at 12 V, 2.03 kW electrical,
    2.16 kW at 10 km/h."""
    model = Propeller()
    for v_air, (T_lo, T_hi) in ((0.0, (148.0, 158.0)), (2.78, (145.0, 155.0))):
        w = model.steady_speed(12.0, v_air)
        y = model.output_dict(0.0, np.array([w]), np.array([12.0, v_air]))
        assert T_lo < y["thrust"] < T_hi
        assert 1800.0 <= y["P_electric"] <= 2200.0, y["P_electric"]
        assert y["current"] < model.params.i_max


def test_current_limit_at_spin_up():
    """The ESC caps the current at i_max: a start from rest at 12 V draws i_max, not 12 V / R_a."""
    par = PropellerParams()
    model = Propeller(par)
    y = model.output_dict(0.0, np.array([0.0]), np.array([12.0, 0.0]))
    assert y["current"] == par.i_max
    assert y["P_electric"] == pytest.approx(par.R_a * par.i_max ** 2, rel=1e-12)
    xs = _run(model, np.array([12.0, 0.0]), 3.0, 0.01)
    for x in xs:
        yk = model.output_dict(0.0, x, np.array([12.0, 0.0]))
        assert yk["current"] <= par.i_max and yk["P_electric"] <= 12.0 * par.i_max


def test_zero_voltage_spins_down():
    model = Propeller(PropellerParams(omega0=150.0))
    u = np.array([0.0, 0.0])
    xs = _run(model, u, 60.0, 0.5)
    assert np.all(np.diff(xs[:, 0]) < 0.0)
    # aero drag ~ omega^2: roughly hyperbolic decay, 150 / (1 + 0.136 t) -> ~16 rad/s at 60 s
    assert 0.0 <= xs[-1, 0] < 0.15 * 150.0
    y = model.output_dict(0.0, xs[5], u)
    assert y["current"] == 0.0 and y["P_electric"] == 0.0  # no regeneration


def test_command_clipped_to_v_max():
    model = Propeller()
    v_max = model.params.v_max
    a = model.output_dict(0.0, np.array([50.0]), np.array([20.0, 0.0]))
    b = model.output_dict(0.0, np.array([50.0]), np.array([v_max, 0.0]))
    assert a == b
    c = model.output_dict(0.0, np.array([50.0]), np.array([-5.0, 0.0]))
    assert c["current"] == 0.0


def test_feedthrough_and_names():
    assert [s.name for s in Propeller.states] == ["omega"]
    assert [s.name for s in Propeller.inputs] == ["voltage_cmd", "v_air"]
    assert "thrust" not in Propeller.feedthrough and "omega" not in Propeller.feedthrough


@pytest.mark.parametrize("changes", [{"D": 0.0}, {"FM": 1.2}, {"R_a": 0.0}, {"J": -1.0}])
def test_invalid_parameters(changes):
    with pytest.raises(ParameterError):
        PropellerParams().replace(**changes)


def test_reference_component():
    model, times, inputs = reference_case()
    out = simulate(model, times, inputs)
    compare_reference_csv(out, REFERENCE, model.outputs, rtol=0, atol=1e-9)


# -- FMU ------------------------------------------------------------------------------------------
fmu = build_module_fmu("propeller")


def test_fmu_validates(fmu):
    assert validate_fmu(str(fmu)) == []


def test_fmu_equals_component_and_reference(fmu):
    model, times, inputs = reference_case()
    out = fmu_series(fmu, model, times, inputs)
    np.testing.assert_allclose(out, simulate(model, times, inputs), rtol=1e-12, atol=1e-12)
    compare_reference_csv(out, REFERENCE, model.outputs, rtol=0, atol=1e-9)


def test_fmu_parameter_is_applied(fmu):
    slave, vrs, _ = open_slave(fmu, parameters={"omega0": 100.0})
    try:
        assert slave.getReal([vrs["omega"]]) == [100.0]
    finally:
        free(slave)


def test_fmu_rollback_and_serialize(fmu):
    slave, vrs, _ = open_slave(fmu)
    try:
        out_vr = [vrs[s.name] for s in Propeller.outputs]
        slave.setReal([vrs["voltage_cmd"], vrs["v_air"]], [12.0, 1.0])
        for k in range(5):
            slave.doStep(k * 0.05, 0.05)
        y1, y2, y3, _ = rollback_step(slave, out_vr, 0.25, 0.05,
                                      perturb_serialized=lambda: slave.doStep(0.3, 0.05))
    finally:
        free(slave)
    assert y2 == y1
    assert y3 == y1


if __name__ == "__main__":
    write_reference()
    print(f"wrote {REFERENCE}")
