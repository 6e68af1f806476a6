"""Electrical system (components/electrical.py, fmus/electrical_fmu.py).

The reference result tests/reference/electrical.csv is written by :func:`write_reference`
(``python tests/test_electrical.py``) from :func:`reference_case`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from scipy.integrate import simpson

from heactv.components._subsystem import simulate
from heactv.components.electrical import Electrical, ElectricalParams, battery_current, ocv
from heactv.components.errors import ModelError, ParameterError

from _fmi import (build_module_fmu, compare_reference_csv, fmu_series, free, open_slave,
                  reference_columns, rollback_step, write_reference_csv)

REFERENCE = Path(__file__).parent / "reference" / "electrical.csv"
REF_PARAMS = {"soc0": 0.30001}


def reference_case():
    """Defaults with soc0 = 0.30001, 2 s at h = 50 ms: track command ramp 0 -> 12 V (then 14 V,
    above the bus: saturated), 200 N traction load, fan 1.3 kW, propeller 1 kW.  The SOC
    crosses 0.3 at ~0.1 s, so the engine switches on inside the run."""
    times = np.round(np.arange(41) * 0.05, 12)
    cmd = np.where(times < 1.5, np.minimum(times, 1.0) * 12.0, 14.0)
    F = np.full_like(times, 200.0)
    fan = np.full_like(times, 1300.0)
    prop = np.where(times < 1.0, 1000.0, 500.0)
    return (Electrical(ElectricalParams(**REF_PARAMS)), times, np.column_stack([cmd, F, fan, prop]))


def write_reference(path: Path = REFERENCE) -> None:
    """Write the reference CSV: time, inputs, outputs (17 significant digits)."""
    model, times, inputs = reference_case()
    write_reference_csv(path, model, times, inputs)


def _series(model, u_of_t, t_end, h):
    """Outputs at t = k h (simulate) for inputs u_of_t(t)."""
    times = np.round(np.arange(int(round(t_end / h)) + 1) * h, 12)
    inputs = np.array([u_of_t(t) for t in times])
    out = simulate(model, times, inputs)
    return times, inputs, {s.name: out[:, j] for j, s in enumerate(model.outputs)}


# -- battery --------------------------------------------------------------------------------------
def test_coulomb_counting_constant_current():
    """Flat OCV and a negligible RC branch make the current of a constant-power load constant:
    SOC(t) = SOC0 - I t / (3600 C)."""
    par = ElectricalParams(soc0=0.9, v_oc_empty=12.5, v_oc_full=12.5 + 1e-9, R1=1e-12, C1=1e10)
    model = Electrical(par)
    times, _, y = _series(model, lambda t: [0.0, 0.0, 2000.0, 1000.0], 120.0, 1.0)
    I = y["i_batt"][0]
    assert np.ptp(y["i_batt"]) < 1e-9 * I
    expected = 0.9 - I * times / (3600.0 * 8 * 75.0)
    np.testing.assert_allclose(y["soc"], expected, rtol=0, atol=1e-10)
    drop = 0.9 - y["soc"][-1]
    assert drop == pytest.approx(I * 120.0 / (3600.0 * 600.0), rel=1e-9)
    assert np.all(y["engine_on"] == 0.0)


def test_soc_is_charge_integral_default_battery():
    # a smooth current (the chopper's current limit, issue 16, puts a kink in i(t) that Simpson's
    # rule and RK4 integrate to ~2e-7 only): 4 V from rest draws 200 A per motor, under 5 x rated
    model = Electrical(ElectricalParams(soc0=0.7, overload=5.0))
    times, _, y = _series(model, lambda t: [4.0, 50.0, 1500.0, 800.0], 60.0, 0.01)
    assert np.max(y["i_motor"]) < model.params.i_motor_max
    q = simpson(y["i_batt"], x=times)
    assert 0.7 - y["soc"][-1] == pytest.approx(q / (3600.0 * 600.0), rel=1e-7)  # Simpson error


@pytest.mark.parametrize("soc0,loads", [(0.9, (10.0, 100.0, 1000.0, 800.0)),   # discharge
                                        (0.25, (10.0, 100.0, 1000.0, 800.0)),  # engine on, net discharge
                                        (0.25, (0.0, 0.0, 300.0, 0.0))])       # engine charges the pack
def test_energy_balance_closes(soc0, loads):
    par = ElectricalParams(soc0=soc0, overload=1.5)
    model = Electrical(par)
    T = 60.0
    times, inputs, y = _series(model, lambda t: list(loads), T, 0.01)
    s0, sT = y["soc"][0], y["soc"][-1]
    # chemical energy released: integral of v_oc i dt = 3600 C * integral of v_oc(s) ds (linear OCV)
    v0, v1 = par.v_oc_empty, par.v_oc_full
    chem = par.capacity_C * (v0 * (s0 - sT) + (v1 - v0) * (s0 ** 2 - sT ** 2) / 2.0)
    chem_quad = simpson(y["v_oc"] * y["i_batt"], x=times)
    # Simpson over the 36 ms motor transient, sampled at 10 ms, and RK4 at the model's
    # max_step (10 ms: measured 1.07e-6 in the engine-on case, 0.4e-6 at 5 ms), with the current
    # limit at 1.5x rated, where the 10 V step's transient was measured (at 2.5x its larger
    # current gives 3-4e-6)
    assert chem == pytest.approx(chem_quad, rel=2e-6)
    # losses R0 i^2 + v_rc i = (v_oc - v_bus) i
    losses = simpson((y["v_oc"] - y["v_bus"]) * y["i_batt"], x=times)
    assert losses > 0.0
    assert chem == pytest.approx(y["E_drawn"][-1] + losses, rel=1e-6)
    # the bus: battery (net) + alternator = loads
    loads_E = simpson(y["P_track_electric"] + inputs[:, 2] + inputs[:, 3], x=times)
    assert y["E_drawn"][-1] + y["E_charged"][-1] == pytest.approx(loads_E, rel=1e-6)
    assert y["E_drawn_Wh"][-1] == pytest.approx(y["E_drawn"][-1] / 3600.0, rel=1e-15)
    if loads[2] == 300.0:
        assert y["E_drawn"][-1] < 0.0 and sT > s0  # charging


def test_bus_equations_hold():
    par = ElectricalParams(soc0=0.6)
    model = Electrical(par)
    x = np.array([0.6, 0.05, 10.0, 1.0, 0.0, 0.0])
    for cmd in (5.0, 12.0, 20.0):  # the last is above the bus voltage: motors on the bus
        y = model.output_dict(0.0, x, np.array([cmd, 0.0, 900.0, 700.0]))
        R0 = par.R0 / 8
        assert y["v_bus"] == pytest.approx(ocv(0.6, par) - 0.05 - R0 * y["i_batt"], rel=1e-14)
        P = y["P_track_electric"] + 900.0 + 700.0 - 1500.0
        assert y["v_bus"] * y["i_batt"] == pytest.approx(P, rel=1e-12)
        v_m = y["P_track_electric"] / (2 * y["i_motor"])
        e = par.K_e * par.G * 10.0
        # the chopper's current limit (issue 16) caps the motor voltage at e + R_a i_max
        assert v_m == pytest.approx(min(cmd, y["v_bus"], e + par.R_a * par.i_motor_max), rel=1e-12)
        assert y["i_motor"] == pytest.approx((v_m - e) / par.R_a, rel=1e-12)
        assert y["i_motor"] <= par.i_motor_max * (1 + 1e-12)
        assert y["tau_motor"] == pytest.approx(par.K_e * y["i_motor"], rel=1e-15)
    # well below the limit: the command sets the motor voltage
    y = model.output_dict(0.0, np.array([0.6, 0.05, 25.0, 1.0, 0.0, 0.0]), np.array([10.5, 0.0, 0.0, 0.0]))
    assert y["i_motor"] == pytest.approx((10.5 - par.K_e * par.G * 25.0) / par.R_a, rel=1e-12)
    assert y["i_motor"] < par.i_motor_max


def test_track_motor_current_limit_from_the_rating():
    """i_max = overload x tau_rated / K_t (0.5 kW @ 2.94 N m, P1/P2): 45.2 A rated, 113 A at 2.5x."""
    par = ElectricalParams()
    assert par.overload == 2.5
    assert par.i_motor_rated == pytest.approx(2.94 / 0.065, rel=1e-15)
    assert par.i_motor_max == pytest.approx(2.5 * 2.94 / 0.065, rel=1e-15)
    model = Electrical(par)
    for omega in (0.0, 5.0, 20.0):
        for cmd in (12.0, 30.0):
            y = model.output_dict(0.0, np.array([0.9, 0.0, omega, 0.0, 0.0, 0.0]), np.array([cmd, 0.0, 0.0, 0.0]))
            assert y["i_motor"] == pytest.approx(par.i_motor_max, rel=1e-12)
            assert y["tau_motor"] == pytest.approx(2.5 * 2.94, rel=1e-12)
    # a stronger overload factor lets more current through
    y = Electrical(ElectricalParams(overload=3.0)).output_dict(
        0.0, np.array([0.9, 0.0, 0.0, 0.0, 0.0, 0.0]), np.array([12.0, 0.0, 0.0, 0.0]))
    assert y["i_motor"] == pytest.approx(3.0 * 2.94 / 0.065, rel=1e-12)


def test_battery_current_root_and_limit():
    i = battery_current(2000.0, 12.5, 0.001)
    assert 0.001 * i * i - 12.5 * i + 2000.0 == pytest.approx(0.0, abs=1e-9)
    assert i < 12.5 / (2 * 0.001)  # the smaller root
    with pytest.raises(ModelError):
        battery_current(12.5 ** 2 / (4 * 0.001) * 1.01, 12.5, 0.001)
    with pytest.raises(ModelError):
        Electrical().outputs_of(0.0, Electrical().initial_state(), np.array([0.0, 0.0, 1e6, 0.0]))


# -- engine ---------------------------------------------------------------------------------------
def test_engine_hysteresis():
    par = ElectricalParams(n_batt=1, C_Ah=0.1, soc0=0.35)
    model = Electrical(par)

    def u(t):
        return [0.0, 0.0, 2000.0 if (t < 1.0 or t >= 4.0) else 0.0, 0.0]

    times, _, y = _series(model, u, 5.0, 0.01)
    soc, on = y["soc"], y["engine_on"]
    assert on[0] == 0.0
    k_on = int(np.argmax(on == 1.0))
    assert 0 < k_on and soc[k_on] < 0.3 <= soc[k_on - 1] + 1e-3
    # stays on while the SOC rises through the band, switches off above 0.8
    band_up = (times > 1.0) & (times < 4.0) & (soc > 0.35) & (soc < 0.79)
    assert band_up.any() and np.all(on[band_up] == 1.0)
    k_off = k_on + int(np.argmax(on[k_on:] == 0.0))
    assert k_off > k_on and soc[k_off] > 0.8 and soc[k_off - 1] <= 0.8 + 0.01
    # off while falling through the band again (hysteresis)
    band_down = (times > 4.0) & (soc < 0.75) & (soc > 0.35)
    assert band_down.any() and np.all(on[band_down] == 0.0)
    assert np.all(y["P_charge"] == on * 2500.0 * 0.6)
    assert np.all((soc >= 0.0) & (soc <= 1.0))


def test_initial_engine_state():
    assert Electrical(ElectricalParams(soc0=0.2)).initial_state()[3] == 1.0
    assert Electrical(ElectricalParams(soc0=0.5)).initial_state()[3] == 0.0


def test_flat_battery_disconnects_track_motors():
    par = ElectricalParams(soc0=0.0, P_engine=0.0)
    model = Electrical(par)
    times, _, y = _series(model, lambda t: [12.0, 0.0, 100.0, 0.0], 1.0, 0.1)
    assert np.all(y["soc"] == 0.0)
    assert np.all(y["battery_flat"] == 1.0)
    assert np.all(y["i_motor"] == 0.0) and np.all(y["omega_sprocket"] == 0.0)


# -- track drive ----------------------------------------------------------------------------------
@pytest.mark.parametrize("b", [0.0, 0.05])
def test_no_load_motor_speed(b):
    par = ElectricalParams(b=b, soc0=0.9)
    model = Electrical(par)
    V = 10.0
    times, _, y = _series(model, lambda t: [V, 0.0, 0.0, 0.0], 3.0, 0.05)
    k = 2 * par.G * par.eta_g * par.K_e / par.R_a
    expected = k * V / (b + k * par.K_e * par.G)  # = V / (K_e G) for b = 0
    assert y["omega_sprocket"][-1] == pytest.approx(expected, rel=1e-9)
    if b == 0.0:
        assert y["omega_sprocket"][-1] == pytest.approx(V / par.K_e / par.G, rel=1e-9)


def test_rated_point_and_vehicle_speed():
    """12 V: about 3 m/s (11 km/h) no load at r = 0.1 m; ~2.94 N m per motor near 170 rad/s."""
    par = ElectricalParams()
    assert 12.0 / par.K_e / par.G * par.r_sprocket == pytest.approx(3.08, rel=1e-2)
    tau_rated = par.K_e * (12.0 - par.K_e * 170.1) / par.R_a
    assert tau_rated == pytest.approx(2.94, rel=0.05)


def test_loaded_steady_state_and_no_regeneration():
    par = ElectricalParams(soc0=0.9)
    model = Electrical(par)
    times, _, y = _series(model, lambda t: [12.0, 400.0, 0.0, 0.0], 3.0, 0.05)
    tau = y["tau_motor"][-1]
    w = y["omega_sprocket"][-1]
    assert 2 * par.G * par.eta_g * tau == pytest.approx(400.0 * par.r_sprocket + par.b * w, rel=1e-9)
    assert y["P_track_electric"][-1] > y["P_track_mech"][-1] > 0
    # coasting faster than the command: no regeneration
    y0 = model.output_dict(0.0, np.array([0.9, 0.0, 40.0, 0.0, 0.0, 0.0]), np.array([5.0, 0.0, 0.0, 0.0]))
    assert y0["i_motor"] == 0.0 and y0["P_track_electric"] == 0.0


@pytest.mark.parametrize("changes", [{"n_batt": 0}, {"soc_engine_off": 0.2}, {"v_oc_full": 11.0},
                                     {"C_Ah": 0.0}, {"eta_g": 1.5}, {"overload": 0.9}])
def test_invalid_parameters(changes):
    with pytest.raises(ParameterError):
        ElectricalParams().replace(**changes)


def test_names_and_feedthrough():
    assert [s.name for s in Electrical.states] == ["soc", "v_rc", "omega_sprocket", "engine_on",
                                                   "E_drawn", "E_charged"]
    assert [s.name for s in Electrical.inputs] == ["track_voltage_cmd", "F_traction", "P_fan_electric",
                                                   "P_prop_electric"]
    for deps in Electrical.feedthrough.values():
        assert "F_traction" not in deps
    assert "omega_sprocket" not in Electrical.feedthrough and "soc" not in Electrical.feedthrough


def test_reference_component():
    model, times, inputs = reference_case()
    out = simulate(model, times, inputs)
    ref = reference_columns(REFERENCE)
    assert ref["engine_on"][0] == 0.0 and ref["engine_on"][-1] == 1.0
    compare_reference_csv(out, REFERENCE, model.outputs, rtol=0, atol=1e-9, ref=ref)


# -- FMU -------------------------------------------------------------------------------------------
fmu = build_module_fmu("electrical")


def test_fmu_validates(fmu):
    assert validate_fmu(str(fmu)) == []


def test_fmu_equals_component_and_reference(fmu):
    model, times, inputs = reference_case()
    out = fmu_series(fmu, model, times, inputs, parameters=REF_PARAMS)
    np.testing.assert_allclose(out, simulate(model, times, inputs), rtol=1e-12, atol=1e-12)
    compare_reference_csv(out, REFERENCE, model.outputs, rtol=0, atol=1e-9)


def test_fmu_rollback_over_engine_switch_and_serialize(fmu):
    slave, vrs, _ = open_slave(fmu, parameters=REF_PARAMS)
    try:
        out_vr = [vrs[s.name] for s in Electrical.outputs]
        on = vrs["engine_on"]
        slave.setReal([vrs[n] for n in ("track_voltage_cmd", "F_traction", "P_fan_electric",
                                        "P_prop_electric")], [0.0, 0.0, 1300.0, 1000.0])
        slave.doStep(0.0, 0.05)
        # the SOC crosses 0.3 in the step (0.05, 0.2); engine_on is probed around it
        y1, y2, y3, engine_on = rollback_step(slave, out_vr, 0.05, 0.2,
                                              perturb_serialized=lambda: slave.doStep(0.25, 0.1),
                                              probe=lambda: slave.getReal([on]))
    finally:
        free(slave)
    assert engine_on["saved"] == [0.0]
    assert engine_on["stepped"] == [1.0]
    assert engine_on["restored"] == [0.0]
    assert y2 == y1
    assert engine_on["deserialized"] == [0.0]
    assert y3 == y1


def test_fmu_overload_is_discard(fmu):
    slave, vrs, _ = open_slave(fmu)
    try:
        slave.doStep(0.0, 0.05)
        soc = slave.getReal([vrs["soc"]])
        slave.setReal([vrs["P_fan_electric"]], [1e6])  # more than the pack can deliver
        with pytest.raises(FMICallException) as exc:
            slave.doStep(0.05, 0.05)
        assert exc.value.status == 2  # fmi2Discard
        slave.setReal([vrs["P_fan_electric"]], [100.0])
        assert slave.getReal([vrs["soc"]]) == soc  # state unchanged
        slave.doStep(0.05, 0.05)
    finally:
        free(slave)


if __name__ == "__main__":
    write_reference()
    print(f"wrote {REFERENCE}")
