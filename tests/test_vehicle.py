"""Tests of the vehicle body component and its FMU (docs/models/vehicle.md).

The reference result ``tests/reference/vehicle.csv`` is written by :func:`write_reference`
(``/work/venv/bin/python tests/test_vehicle.py --write-reference``) from the component
itself on :func:`reference_series`; the FMU test compares the FMU's output against it.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from heactv.components import terrain as T
from heactv.components import vehicle as V
from heactv.components._subsystem import simulate
from heactv.components.errors import ParameterError

REFERENCE = Path(__file__).resolve().parent / "reference" / "vehicle.csv"
M = 3433.5 / 9.81   # 350 kg


def reference_series():
    """Times and inputs (F_traction, R_motion, T_prop, F_support, F_lift, omega_sprocket, F_plate_soil)."""
    h, n = 0.02, 151
    times = 0.0 + np.arange(n) * h
    k = np.arange(n)
    F_traction = np.where(k < 20, 100.0, 900.0 + 300.0 * np.sin(0.1 * k))   # stick, then drive
    F_traction = np.where(k > 120, -600.0, F_traction)                       # braking
    R_motion = 300.0 + 50.0 * np.cos(0.05 * k)
    T_prop = np.where(k > 60, 150.0, 0.0)
    F_support = 3433.5 - 1200.0 * (k > 40) + 200.0 * np.sin(0.3 * k)
    F_lift = np.where(k > 40, 1200.0, 0.0)
    omega = np.minimum(k * 0.5, 30.0)
    F_plate_soil = np.where(k > 80, 300.0 + 100.0 * np.sin(0.2 * k), 0.0)   # the plate touches down
    return times, np.column_stack([F_traction, R_motion, T_prop, F_support, F_lift, omega, F_plate_soil])


def write_reference(path: Path = REFERENCE) -> None:
    from _fmi import write_reference_csv
    times, u = reference_series()
    write_reference_csv(path, V.VehicleBody(), times, u, with_inputs=False)


def _inputs(**kw):
    return V.VehicleBody().inputs_vector(kw)


# ----------------------------------------------------------------------------- component
def test_mass_and_default_z0():
    p = V.VehicleParams()
    assert_allclose(p.M, 350.0, rtol=1e-15)
    assert_allclose(p.M_b, 300.0, rtol=1e-14)
    assert_allclose(p.z0, T.static_track_sinkage(p.W), rtol=1e-12,
                    err_msg="default z0 = static sinkage without cushion on the default terrain")
    assert p.r_sprocket == T.TerrainParams().R_rs and p.L_YZ == T.TerrainParams().L_YZ


def test_static_equilibrium_coupled_with_terrain():
    """No cushion: the body settles on the terrain at static_track_sinkage(W) (direct coupling)."""
    veh = V.VehicleBody(V.VehicleParams(z0=0.0))
    ter = T.Terrain(T.TerrainParams(shear_transient=False))
    zero = np.zeros(1)

    def f(t, X):
        pos, v, z, w, s = X
        yv = veh.output_dict(t, X, _inputs())   # slip, v for the terrain (no input feedthrough)
        yt = ter.output_dict(t, zero, np.array([pos, z, w, yv["slip"], v, 0.0, yv["v_track"], 1.0]))
        u = _inputs(F_traction=yt["F_traction"], R_motion=yt["R_motion"], F_support=yt["F_support"])
        return veh.derivatives(t, X, u)

    X = veh.initial_state()
    dt = 2e-3
    for k in range(3500):   # 7 s: heave damping ratio ~0.45 at ~11 rad/s
        t = k * dt
        k1 = f(t, X)
        k2 = f(t + dt / 2, X + dt / 2 * k1)
        k3 = f(t + dt / 2, X + dt / 2 * k2)
        k4 = f(t + dt, X + dt * k3)
        X = X + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    z_static = T.static_track_sinkage(3433.5)
    assert_allclose(X[2], z_static, rtol=1e-6, err_msg="static sinkage A_t(z) p(z) = W")
    assert abs(X[3]) < 1e-6
    assert X[0] == 0.0 and X[1] == 0.0, "no drive: the vehicle does not move"


def test_axle_loads_sum():
    for a_prime in (0.0, 0.2, -0.3):
        p = V.VehicleParams(a_prime=a_prime, a=0.45, b=0.55)
        for a_x in (-2.0, 0.0, 1.3):
            for F_c in (0.0, 1200.0, 3000.0):
                F_zf, F_zr = V.axle_loads(p, a_x, F_c)
                assert_allclose(2 * (F_zf + F_zr), p.W - F_c, rtol=1e-12, atol=1e-9,
                                err_msg=f"2(F_zf+F_zr) = W - F_c (a'={a_prime}, a_x={a_x})")
    p = V.VehicleParams()
    F_zf, F_zr = V.axle_loads(p, 1.0, 0.0)
    assert F_zr > F_zf, "acceleration shifts load to the rear"
    # through the component outputs
    m = V.VehicleBody()
    y = m.output_dict(0.0, m.initial_state(), _inputs(F_traction=800.0, R_motion=200.0, F_lift=1000.0))
    assert_allclose(2 * (y["F_zf"] + y["F_zr"]), 3433.5 - 1000.0, rtol=1e-12)
    assert_allclose(y["load_ratio"], 1000.0 / 3433.5, rtol=1e-15, err_msg="P1 Eq. 3")


@pytest.mark.parametrize("F_traction, T_prop", [(100.0, 50.0), (-200.0, 0.0), (0.0, 299.0), (300.0, 0.0)])
def test_at_rest_with_small_force_stays_at_rest(F_traction, T_prop):
    m = V.VehicleBody()
    x = m.initial_state()
    u = _inputs(F_traction=F_traction, T_prop=T_prop, R_motion=300.0, F_support=3433.5)
    for k in range(50):
        x = m.advance(0.1 * k, 0.1, x, u)
    assert x[0] == 0.0 and x[1] == 0.0, f"moved: x={x[0]}, v={x[1]}"
    assert m.output_dict(5.0, x, u)["a_x"] == 0.0


def test_constant_net_force():
    m = V.VehicleBody()
    u = _inputs(F_traction=1000.0, T_prop=50.0, R_motion=300.0, F_support=3433.5)
    x = m.initial_state()
    t = 0.0
    for _ in range(40):
        x = m.advance(t, 0.05, x, u)
        t += 0.05
    a = 750.0 / M
    assert_allclose(x[1], a * t, rtol=1e-12, err_msg="v = F t / M")
    assert_allclose(x[0], 0.5 * a * t * t, rtol=1e-12, err_msg="x = F t^2 / (2M)")
    # reverse drive: the resistance still opposes the motion
    u = _inputs(F_traction=-1000.0, R_motion=300.0, F_support=3433.5)
    x = m.advance(0.0, 2.0, m.initial_state(), u)
    assert_allclose(x[1], -700.0 / M * 2.0, rtol=1e-12)


def test_resistance_never_drives():
    """Coasting with resistance only: decelerates at R/M, stops, and never reverses."""
    m = V.VehicleBody(V.VehicleParams(v0=1.0))
    u = _inputs(R_motion=350.0, F_support=3433.5)
    x = m.initial_state()
    vs = []
    for k in range(300):
        x = m.advance(0.01 * k, 0.01, x, u)
        vs.append(x[1])
    vs = np.array(vs)
    assert np.all(vs >= 0.0) and np.all(np.diff(vs) <= 0.0)
    assert_allclose(vs[49], 1.0 - 1.0 * 0.5, rtol=1e-12, err_msg="Coulomb deceleration R/M = 1 m/s2")
    assert vs[-1] < 1e-12


def test_slip():
    r, eps = 0.1, 0.05
    assert_allclose(V.slip_ratio(r * 20.0, 1.5, eps), 1 - 1.5 / 2.0, rtol=1e-15, err_msg="driving")
    assert_allclose(V.slip_ratio(1.0, 2.0, eps), 1.0 / 2.0 - 1.0, rtol=1e-15, err_msg="skidding")
    assert V.slip_ratio(0.0, 0.0, eps) == 0.0
    assert_allclose(V.slip_ratio(0.01, 0.0, eps), 0.2, rtol=1e-15, err_msg="regularised at rest")
    m = V.VehicleBody()
    y = m.output_dict(0.0, np.array([0.0, 1.5, 0.08, 0.0, 0.0]), _inputs(omega_sprocket=20.0))
    assert_allclose([y["v_track"], y["slip"]], [2.0, 0.25], rtol=1e-15)


def test_plate_and_heave():
    p = V.VehicleParams()
    m = V.VehicleBody(p)
    u = _inputs(F_lift=1200.0, F_support=3433.5 - 1200.0)
    x = m.advance(0.0, 2.0, m.initial_state(), u)
    assert_allclose(x[4], 1200.0 / (4 * p.k_s), rtol=1e-10, err_msg="s -> F_lift / (4 k_s)")
    y = m.output_dict(2.0, x, u)
    assert_allclose(y["plate_clearance"], p.H0 - x[2] + x[4], rtol=1e-15)
    assert y["F_plate"] == 1200.0
    assert_allclose(x[2], p.z0, rtol=1e-15, err_msg="balanced heave: no motion")
    # heave acceleration and plate rate closed forms
    X = np.array([0.0, 0.0, 0.05, 0.1, 0.01])
    u = _inputs(F_lift=500.0, F_support=2000.0)
    d = m.derivatives(0.0, X, u)
    s_dot = (500.0 - 4 * p.k_s * 0.01) / (4 * p.c_s)
    assert_allclose(d, [0.0, 0.0, 0.1, (3433.5 - 2000.0 - 500.0) / M, s_dot], rtol=1e-14)
    y = m.output_dict(0.0, X, u)
    assert_allclose(y["plate_gap_rate"], -0.1 + s_dot, rtol=1e-14)
    assert_allclose(4 * (p.k_s * 0.01 + p.c_s * s_dot), y["F_plate"], rtol=1e-14,
                    err_msg="F_plate = 4(k_s s + c_s ds/dt)")
    # with a soil reaction on the plate: the springs carry air + soil, the body feels both
    u = _inputs(F_lift=500.0, F_support=2000.0, F_plate_soil=300.0)
    d = m.derivatives(0.0, X, u)
    s_dot = (800.0 - 4 * p.k_s * 0.01) / (4 * p.c_s)
    assert_allclose(d, [0.0, 0.0, 0.1, (3433.5 - 2000.0 - 800.0) / M, s_dot], rtol=1e-14)
    y = m.output_dict(0.0, X, u)
    assert_allclose([y["F_plate"], y["load_ratio"]], [800.0, 800.0 / 3433.5], rtol=1e-14)


@pytest.mark.parametrize("kw, name", [
    ({"M_t": 200.0}, "M_t"), ({"k_s": 0.0}, "k_s"), ({"c_s": -1.0}, "c_s"), ({"W": 0.0}, "W"),
    ({"a_prime": 0.6}, "a_prime"), ({"v_eps": 0.0}, "v_eps"), ({"r_sprocket": 0.0}, "r_sprocket"),
])
def test_invalid_parameters(kw, name):
    with pytest.raises(ParameterError) as info:
        V.VehicleParams(**kw)
    assert info.value.parameter == f"VehicleParams.{name}"


def test_feedthrough_is_exact():
    """An output changes with an input iff the input is listed (checked moving and sticking)."""
    m = V.VehicleBody()
    cases = [(np.array([1.0, 0.5, 0.08, 0.01, 0.005]), np.array([800.0, 300.0, 50.0, 3000.0, 400.0, 10.0, 200.0])),
             (np.array([1.0, 0.001, 0.08, 0.01, 0.005]), np.array([100.0, 300.0, 50.0, 3000.0, 400.0, 10.0, 200.0]))]
    changed = {}
    for X, base in cases:
        y0 = m.output_dict(0.0, X, base)
        for j, sig in enumerate(m.inputs):
            u = base.copy()
            u[j] *= 1.1
            y1 = m.output_dict(0.0, X, u)
            for out in y0:
                changed[out, sig.name] = changed.get((out, sig.name), False) or y1[out] != y0[out]
    for (out, name), ch in changed.items():
        assert ch == (name in m.feedthrough.get(out, ())), f"{out} vs {name}: changed={ch}"


# ----------------------------------------------------------------------------- FMU
fmpy = pytest.importorskip("fmpy")
from fmpy.validation import validate_fmu  # noqa: E402

from _fmi import (build_module_fmu, drive, fmu_series, free, open_slave,  # noqa: E402
                  output_dependencies, read_reference, rollback_step, set_and_step)

fmu = build_module_fmu("vehicle")


def test_fmu_validates(fmu):
    assert validate_fmu(str(fmu)) == []


def test_fmu_model_structure(fmu):
    by_name = output_dependencies(fmu)
    for sig in V.VehicleBody.outputs:
        assert by_name[sig.name] == sorted(V.VehicleBody.feedthrough.get(sig.name, ())), sig.name


def test_fmu_matches_component_and_reference(fmu):
    times, u = reference_series()
    y = fmu_series(fmu, V.VehicleBody, times, u, "cmp")
    want = simulate(V.VehicleBody(), times, u)
    assert_allclose(y, want, rtol=1e-12, atol=1e-12, err_msg="FMU vs component")
    header, ref = read_reference(REFERENCE)
    assert header == ["time"] + [sig.name for sig in V.VehicleBody.outputs]
    assert_allclose(ref[:, 0], times, rtol=0, atol=1e-12)
    assert_allclose(y, ref[:, 1:], rtol=0, atol=1e-9, err_msg="FMU vs tests/reference/vehicle.csv")


def test_fmu_parameters_and_start_time(fmu):
    times = 10.0 + np.arange(30) * 0.03
    _, u = reference_series()
    params = {"z0": 0.05, "k_s": 15000.0, "v0": 1.0}
    y = fmu_series(fmu, V.VehicleBody, times, u[:30], "params", params, start_time=10.0)
    want = simulate(V.VehicleBody(V.VehicleParams(**params)), times, u[:30])
    assert_allclose(y, want, rtol=1e-12, atol=1e-12, err_msg="FMU with parameters vs component")


def test_fmu_rollback_and_serialize(fmu):
    times, u = reference_series()
    s, vr, _ = open_slave(fmu, "rollback")
    try:
        ins = [vr[sig.name] for sig in V.VehicleBody.inputs]
        outs = [vr[sig.name] for sig in V.VehicleBody.outputs]
        drive(s, vr, V.VehicleBody, times[:50], u[:50])
        t = times[49]
        r = rollback_step(s, outs, t, 0.02, perturb=set_and_step(s, ins, u[100], t + 0.02, 0.02),
                          perturb_serialized=set_and_step(s, ins, u[120], t + 0.02, 0.02))
    finally:
        free(s)
    assert_array_equal(r.first, r.again, err_msg="rollback is bit-identical")
    assert_array_equal(r.third, r.first, err_msg="serialize round trip is bit-identical")


if __name__ == "__main__":
    if "--write-reference" in sys.argv:
        write_reference()
        print(f"wrote {REFERENCE}")
