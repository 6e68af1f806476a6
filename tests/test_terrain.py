"""Tests of the peat terramechanics component and its FMU (docs/models/terrain.md).

The reference result ``tests/reference/terrain.csv`` is written by :func:`write_reference`
(``/work/venv/bin/python tests/test_terrain.py --write-reference``) from the component
itself on :func:`reference_series`; the FMU test compares the FMU's output against it.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.integrate import quad
from scipy.optimize import minimize_scalar

from heactv.components import terrain as T
from heactv.components._subsystem import simulate
from heactv.components.errors import ParameterError

REFERENCE = Path(__file__).resolve().parent / "reference" / "terrain.csv"
D_H = T.hydraulic_diameter(0.254, 1.0)

#: the scenario of the reference run: a softer patch x in [15, 35) m, k_p and m_m halved
PATCH_PARAMS = {"patch1.enabled": True, "patch1.x_start": 15.0, "patch1.x_end": 35.0,
                "patch1.k_p": 59650.0 / 2, "patch1.m_m": 7420.0 / 2}


def reference_params() -> T.TerrainParams:
    return T.TerrainParams.from_flat(PATCH_PARAMS)


def reference_series():
    """Times and inputs (x, z, z_dot, slip, v, F_cushion, v_track, plate_clearance) of the reference run."""
    h, n = 0.05, 81
    times = 0.0 + np.arange(n) * h
    k = np.arange(n)
    x = 0.5 * k                               # 0 .. 40 m: through the patch
    z = 0.06 + 0.04 * np.sin(0.3 * k) - 0.07 * (k % 17 == 0)   # some steps out of contact
    z_dot = 0.05 * np.cos(0.7 * k)
    slip = -0.3 + 0.9 * k / (n - 1)           # braking to driving
    v = 2.78 * np.sin(0.05 * k)
    F_cushion = 1500.0 * (0.5 + 0.5 * np.sin(0.2 * k)) - 100.0 * (k % 13 == 0)
    v_track = v / np.clip(1.0 - slip, 0.5, None)   # consistent with the slip where driving
    # the plate from hovering 30 mm high to 60 mm below the undisturbed surface (contact)
    clearance = 0.03 - 0.09 * (0.5 + 0.5 * np.sin(0.15 * k))
    return times, np.column_stack([x, z, z_dot, slip, v, F_cushion, v_track, clearance])


def write_reference(path: Path = REFERENCE) -> None:
    from _fmi import write_reference_csv
    times, u = reference_series()
    write_reference_csv(path, T.Terrain(reference_params()), times, u, with_inputs=False)


# ----------------------------------------------------------------------------- pure functions
def test_hydraulic_diameter():
    assert_allclose(D_H, 0.405, atol=5e-4, err_msg="one-track D_h (P1 Eq. 6)")


def test_sinkage_for_given_pressure():
    k_p, m_m = 59650.0, 7420.0
    p = 3433.5 / 0.508
    a = 4 * m_m / D_H
    z_closed = (-k_p + math.sqrt(k_p ** 2 + 4 * a * p)) / (2 * a)   # + root, textbook form
    assert_allclose(T.sinkage(p, k_p, m_m, D_H), z_closed, rtol=1e-12, err_msg="sinkage + root")
    assert_allclose(z_closed, 0.1008, atol=1e-4, err_msg="about 0.101 m on 0.508 m2")
    ps = np.array([1e-3, 1.0, 100.0, 3263.8, 6759.0, 7700.0, 5e4, 1e6])
    for k_p, m_m in [(59650.0, 7420.0), (119650.0, 14420.0), (171540.0, 13590.0), (59650.0, 0.0)]:
        assert_allclose(T.pressure(T.sinkage(ps, k_p, m_m, D_H), k_p, m_m, D_H), ps, rtol=1e-12,
                        err_msg=f"pressure(sinkage(p)) == p for k_p={k_p}, m_m={m_m}")
    assert T.sinkage(0.0, k_p, m_m, D_H) == 0.0


def test_peak_bracket_maximum():
    res = minimize_scalar(lambda x: -T.traction_bracket_peak(x), bounds=(0.1, 10.0), method="bounded",
                          options={"xatol": 1e-10})
    assert_allclose(res.x, 1.793, atol=1e-3, err_msg="argmax of the P1 Eq. 5 bracket")
    # the exact maximum is 0.81120; the model notes print 0.8105 (7e-4 lower)
    assert_allclose(-res.fun, 0.8112, atol=1e-4, err_msg="max of the P1 Eq. 5 bracket")
    assert_allclose(-res.fun, 0.8105, atol=1e-3, err_msg="the notes' 0.8105 to its printed precision")


def test_peak_bracket_small_x_series_and_formula():
    x = np.array([1e-12, 1e-8, 1e-5, 1e-3, 0.0099999, 0.01, 0.02, 1.0, 5.0, 50.0])
    direct = math.e / x - (1 + 1 / x) * np.exp(1 - x)          # P1 Eq. 5 as printed
    ok = x >= 0.0099  # the printed form loses ~eps/x^2 to cancellation below
    assert_allclose(T.traction_bracket_peak(x)[ok], direct[ok], rtol=1e-10,
                    err_msg="series/stable form vs. the printed bracket")
    assert_allclose(T.traction_bracket_peak(x[:3]), math.e * x[:3] / 2, rtol=1e-4,
                    err_msg="bracket -> e x / 2 for x -> 0")
    assert T.traction_bracket_peak(0.0) == 0.0
    # continuity across the series switch at x = 0.01
    assert_allclose(T.traction_bracket_peak(0.01 - 1e-12), T.traction_bracket_peak(0.01), rtol=1e-9)


def test_janosi_limits():
    assert T.traction_bracket_janosi(0.0) == 0.0
    assert_allclose(T.traction_bracket_janosi(1e-9), 0.5e-9, rtol=1e-8, err_msg="x/2 for x -> 0")
    assert_allclose(T.traction_bracket_janosi(1e6), 1.0 - 1e-6, rtol=1e-12, err_msg="-> 1 - 1/x")
    x = np.linspace(0.0, 50.0, 2001)
    b = T.traction_bracket_janosi(x)
    assert np.all(np.diff(b) > 0) and np.all(b < 1.0), "monotone increasing below 1"
    direct = 1 - (1 / x[1:]) * (1 - np.exp(-x[1:]))
    assert_allclose(b[1:], direct, rtol=1e-10, atol=1e-15, err_msg="vs. the closed form")


def test_vehicle_ground_pressure():
    assert_allclose(T.vehicle_ground_pressure(3433.5, 0.508, 0.544), 3260.0, atol=5.0,
                    err_msg="3.26 kPa loaded")
    assert_allclose(T.vehicle_ground_pressure(2450.0), 2330.0, atol=5.0, err_msg="2.33 kPa dry")
    assert_allclose(T.vehicle_ground_pressure(3433.5), 3433.5 / 1.052, rtol=1e-15)


def test_internal_resistance_closed_form():
    W_t, v = 3433.5, 2.78
    expected = W_t / (1000 * 9.81) * (222 + 3 * (2.78 * 3.6))
    assert_allclose(T.internal_resistance(W_t, v), expected, rtol=1e-14, err_msg="P1 Eq. 7")
    assert_allclose(T.internal_resistance(W_t, -v), expected, rtol=1e-14, err_msg="magnitude")
    assert_allclose(T.internal_resistance(W_t, 0.0), 0.35 * 222, rtol=1e-12, err_msg="at rest")
    assert T.internal_resistance(-5.0, 1.0) == 0.0


def test_compaction_resistance_is_integral_of_pressure():
    for k_p, m_m in [(59650.0, 7420.0), (171540.0, 13590.0)]:
        for z in [0.01, 0.07, 0.1007, 0.3]:
            integral, _ = quad(lambda s: 2 * 0.254 * T.pressure(s, k_p, m_m, D_H), 0.0, z,
                               epsabs=0, epsrel=1e-13)
            assert_allclose(T.compaction_resistance(z, 0.254, k_p, m_m, D_H), integral, rtol=1e-12,
                            err_msg=f"R_c = 2B int p dz (P1 Eq. 6) at z={z}")
    assert T.compaction_resistance(-0.1, 0.254, 1.0, 1.0, D_H) == 0.0


def test_cushion_drag_and_geometry():
    assert_allclose(T.cushion_drag(1000.0, 20.0), 1000.0 * math.tan(math.radians(20.0)), rtol=1e-15)
    assert T.cushion_drag(-10.0, 20.0) == 0.0
    assert_allclose(T.contact_length(0.0, 1.0, 30.0, 0.1), 1.05, rtol=1e-15, err_msg="L_YZ + R sin")
    assert_allclose(T.contact_length(0.1, 1.0, 30.0, 0.1), 1.05 + 0.1 / math.tan(math.radians(30)),
                    rtol=1e-14, err_msg="z cot(theta) entry segment")
    assert_allclose(T.track_area(0.1, 0.254, 1.0, 30.0, 0.1),
                    0.508 * T.contact_length(0.1, 1.0, 30.0, 0.1), rtol=1e-15)


def test_static_track_sinkage():
    z = T.static_track_sinkage(3433.5)
    A = T.track_area(z, 0.254, 1.0, 30.0, 0.1)
    assert_allclose(A * T.pressure(z, 59650.0, 7420.0, D_H), 3433.5, rtol=1e-12,
                    err_msg="A_t(z) p(z) = W_t")
    assert_allclose(z, 0.08557, atol=1e-5)
    assert T.static_track_sinkage(0.0) == 0.0


def test_presets():
    assert T.SoilParams() == T.SARAWAK and T.TerrainParams().soil == T.SARAWAK
    assert (T.SEPANG.k_p, T.SEPANG.m_m, T.SEPANG.c, T.SEPANG.phi, T.SEPANG.K_w) == \
        (119650.0, 14420.0, 780.0, 12.64, 0.00635)
    assert T.SARAWAK_PHI_6_3.phi == 6.3 and T.SARAWAK.phi == 20.0
    assert (T.P1_SOIL.k_p, T.P1_SOIL.m_m) == (171540.0, 13590.0)
    # P1 studies Sarawak and gives no shear data: Sarawak's (P2 Table 1), not Sepang's
    assert (T.P1_SOIL.c, T.P1_SOIL.phi, T.P1_SOIL.K_w) == (T.SARAWAK.c, T.SARAWAK.phi, T.SARAWAK.K_w)


# ----------------------------------------------------------------------------- component
STEADY = {"shear_transient": False}   # the memoryless P1 Eq. 5 (closed-form checks)


def _out(model, x=1.0, z=0.08, z_dot=0.0, slip=0.2, v=1.0, F_cushion=500.0, v_track=1.25, clearance=1.0):
    return model.output_dict(0.0, np.zeros(1), np.array([x, z, z_dot, slip, v, F_cushion, v_track, clearance]))


def test_outputs_closed_form():
    m = T.Terrain(T.TerrainParams(**STEADY))
    y = _out(m, z=0.08, z_dot=0.02, slip=0.15, v=1.5, F_cushion=800.0)
    L = 1.05 + 0.08 / math.tan(math.radians(30.0))
    A = 0.508 * L
    p = 59650 * 0.08 + 4 * 7420 / D_H * 0.08 ** 2
    Fs = A * p + 3500 * 0.02
    cap = A * 380 + Fs * math.tan(math.radians(20))
    xx = 0.15 * L / 0.0124
    Ft = cap * (math.e / xx - (1 + 1 / xx) * math.exp(1 - xx))
    assert_allclose([y["contact_length"], y["A_t"], y["p_ground"], y["F_support"], y["shear_cap"],
                     y["F_traction"]], [L, A, p, Fs, cap, Ft], rtol=1e-12, err_msg="P1 Eq. 5")
    assert_allclose(y["R_motion"], y["R_c"] + y["R_in"] + y["R_drag"] + y["R_c_plate"], rtol=1e-15,
                    err_msg="P1 Eq. 9 (+ the plate's compaction)")
    assert_allclose(y["R_in"], T.internal_resistance(Fs, 1.5), rtol=1e-15)
    # the plate hovers (clearance 1 m): no contact, no drag (P2 Eq. 9)
    assert y["R_drag"] == 0.0 and y["F_plate_soil"] == 0.0 and y["R_c_plate"] == 0.0
    # P1 Eq. 8 as printed (drag_law 1): the whole cushion force slides
    y1 = _out(T.Terrain(T.TerrainParams(drag_law=1, **STEADY)), z=0.08, z_dot=0.02, slip=0.15, v=1.5,
              F_cushion=800.0)
    assert_allclose(y1["R_drag"], 800 * math.tan(math.radians(20)), rtol=1e-15)


def test_out_of_contact_and_support_nonnegative():
    m = T.Terrain(T.TerrainParams(**STEADY))
    for z in (0.0, -0.01):
        y = _out(m, z=z, z_dot=-0.5)
        assert y["F_support"] == 0.0 and y["F_traction"] == 0.0 and y["R_c"] == 0.0
    y = _out(m, z=0.001, z_dot=-10.0)   # soil cannot pull the track down
    assert y["F_support"] == 0.0


@pytest.mark.parametrize("law", [0, 1])
def test_traction_bounded_by_shear_cap_and_odd(law):
    m = T.Terrain(T.TerrainParams(traction_law=law, **STEADY))
    for z in np.linspace(0.005, 0.3, 7):
        for z_dot in (-0.1, 0.0, 0.1):
            for slip in np.linspace(-1.0, 1.0, 41):
                y = _out(m, z=z, z_dot=z_dot, slip=slip)
                yn = _out(m, z=z, z_dot=z_dot, slip=-slip)
                assert abs(y["F_traction"]) <= y["shear_cap"] * (1 + 1e-15), (law, z, slip)
                assert y["F_traction"] == -yn["F_traction"], "traction is odd in slip"
                assert math.copysign(1, y["F_traction"]) == math.copysign(1, slip) or y["F_traction"] == 0


def test_patch_changes_soil_only_inside():
    p = T.TerrainParams.from_flat({**PATCH_PARAMS, "patch1.phi": 10.0, "patch1.c": 200.0,
                                   "patch1.K_w": 0.02})
    m = T.Terrain(p)
    inside = (59650.0 / 2, 7420.0 / 2, 10.0, 200.0, 0.02)
    base = (59650.0, 7420.0, 20.0, 380.0, 0.0124)
    names = ("k_p_local", "m_m_local", "phi_local", "c_local", "K_w_local")
    for x, want in [(-1.0, base), (14.999999, base), (15.0, inside), (25.0, inside), (34.999999, inside),
                    (35.0, base), (100.0, base)]:
        y = _out(m, x=x)
        assert tuple(y[n] for n in names) == want, f"soil at x={x}"
    assert _out(m, x=20.0)["F_support"] < _out(m, x=10.0)["F_support"], "softer patch"
    # a disabled patch changes nothing
    q = T.TerrainParams.from_flat({**PATCH_PARAMS, "patch1.enabled": False})
    assert _out(T.Terrain(q), x=20.0) == _out(T.Terrain(), x=20.0)
    # patch priority: patch1 before patch2
    r = T.TerrainParams.from_flat({**PATCH_PARAMS, "patch2.enabled": True, "patch2.x_start": 30.0,
                                   "patch2.x_end": 40.0, "patch2.k_p": 1000.0})
    assert _out(T.Terrain(r), x=32.0)["k_p_local"] == 59650.0 / 2
    assert _out(T.Terrain(r), x=37.0)["k_p_local"] == 1000.0


@pytest.mark.parametrize("make, name", [
    (lambda: T.SoilParams(phi=90.0), "phi"),
    (lambda: T.SoilParams(k_p=-1.0), "k_p"),
    (lambda: T.SoilParams(K_w=0.0), "K_w"),
    (lambda: T.TerrainPatch(x_start=5.0, x_end=5.0), "x_end"),
    (lambda: T.TerrainPatch(x_start=5.0, x_end=4.0), "x_end"),
    (lambda: T.TerrainParams.from_flat({"patch2.x_end": 10.0}), "patch2.x_end"),
    (lambda: T.TerrainParams.from_flat({"soil.phi": 90.0}), "phi"),
    (lambda: T.TerrainParams.from_flat({"patch3.k_p": -5.0}), "patch3.k_p"),
    (lambda: T.TerrainParams(theta=0.0), "theta"),
    (lambda: T.TerrainParams(traction_law=2), "traction_law"),
])
def test_invalid_parameters(make, name):
    with pytest.raises(ParameterError) as info:
        make()
    assert info.value.parameter.endswith(name), info.value.parameter


def test_feedthrough_is_exact():
    p = T.TerrainParams.from_flat({**PATCH_PARAMS, "patch1.phi": 10.0, "patch1.c": 200.0,
                                   "patch1.K_w": 0.02})
    m = T.Terrain(p)
    p = p.replace(shear_transient=False)
    m = T.Terrain(p)
    # the plate 30 mm below the undisturbed surface, in contact (z_g = 15 mm under 919 Pa), and
    # hovering 10 mm above it: an output depends on an input iff it changes in one of the two
    delta = np.array([0.02, 0.01, 0.02, 0.05, 0.5, 100.0, 0.3, -0.005])
    names = [s.name for s in m.inputs]
    changed: dict = {}
    for clearance in (-0.03, 0.01):
        base = np.array([14.99, 0.08, 0.01, 0.2, 1.0, 500.0, 1.25, clearance])
        y0 = m.output_dict(0.0, np.zeros(1), base)
        for j, name in enumerate(names):
            u = base.copy()
            u[j] += delta[j]
            y1 = m.output_dict(0.0, np.zeros(1), u)
            for out in y0:
                changed[out, name] = changed.get((out, name), False) or y1[out] != y0[out]
    for (out, name), ch in changed.items():
        listed = name in m.feedthrough.get(out, ())
        if out == "slip_effective" and name == "z":
            continue  # listed for the transient mode (j / L(z)); this test runs the memoryless one
        assert ch == listed, f"{out} vs {name}: changed={ch}, listed={listed}"


# ----------------------------------------------------------------------------- FMU
fmpy = pytest.importorskip("fmpy")
from fmpy.validation import validate_fmu  # noqa: E402

from _fmi import (build_module_fmu, drive, fmu_series, free, open_slave,  # noqa: E402
                  output_dependencies, read_reference, rollback_step, set_and_step)

fmu = build_module_fmu("terrain")


def test_fmu_validates(fmu):
    assert validate_fmu(str(fmu)) == []


def test_fmu_model_structure(fmu):
    by_name = output_dependencies(fmu)
    for sig in T.Terrain.outputs:
        assert by_name[sig.name] == sorted(T.Terrain.feedthrough.get(sig.name, ())), sig.name


def test_fmu_matches_component_and_reference(fmu):
    times, u = reference_series()
    y = fmu_series(fmu, T.Terrain, times, u, "cmp", PATCH_PARAMS)
    want = simulate(T.Terrain(reference_params()), times, u)
    assert_allclose(y, want, rtol=1e-12, atol=1e-12, err_msg="FMU vs component")
    header, ref = read_reference(REFERENCE)
    assert header == ["time"] + [sig.name for sig in T.Terrain.outputs]
    assert_allclose(ref[:, 0], times, rtol=0, atol=1e-12)
    assert_allclose(y, ref[:, 1:], rtol=0, atol=1e-9, err_msg="FMU vs tests/reference/terrain.csv")


def test_fmu_rollback_and_serialize(fmu):
    times, u = reference_series()
    s, vr, _ = open_slave(fmu, "rollback", parameters=PATCH_PARAMS)
    try:
        ins = [vr[sig.name] for sig in T.Terrain.inputs]
        outs = [vr[sig.name] for sig in T.Terrain.outputs]
        drive(s, vr, T.Terrain, times[:10], u[:10])
        s.setReal(ins, list(map(float, u[12])))
        r = rollback_step(s, outs, times[9], 0.05,
                          perturb=set_and_step(s, ins, u[30], times[10], 0.05),
                          perturb_serialized=set_and_step(s, ins, u[40]))
    finally:
        free(s)
    assert_array_equal(r.first, r.again, err_msg="rollback is bit-identical")
    assert_array_equal(r.third, r.first, err_msg="serialize round trip is bit-identical")


def test_fmu_rejects_invalid_parameter(fmu):
    """phi = 90 deg: logged at status Error naming the parameter; every step is refused.

    exitInitializationMode itself returns OK: raising there would take pythonfmu 0.7.0's
    error path, which leaves the host interpreter corrupted (docs/fmus.md)."""
    from fmpy.fmi1 import FMICallException
    log: list = []
    s, vr, md = open_slave(fmu, "bad", parameters={"soil.phi": 90.0}, log=log)
    try:
        assert any("soil.phi" in m and "90" in m and "[0, 90)" in m for m in log), log
        with pytest.raises(FMICallException) as info:
            s.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
        assert info.value.status == 2, "a step of an instance with an invalid parameter is discarded"
    finally:
        free(s)


if __name__ == "__main__":
    if "--write-reference" in sys.argv:
        write_reference()
        print(f"wrote {REFERENCE}")


def test_transient_shear_reaches_the_steady_law():
    """dj/dt = (v_t - v) - |v_t| j / L: at constant slip j -> i L and the traction -> P1 Eq. 5."""
    transient = T.Terrain()
    steady = T.Terrain(T.TerrainParams(**STEADY))
    v_track, slip, z = 2.8, 0.02, 0.07
    u = np.array([1.0, z, 0.0, slip, v_track * (1 - slip), 0.0, v_track, 1.0])
    x = transient.advance(0.0, 20.0, np.zeros(1), u)      # 20 s >> L / v_track = 0.37 s
    L = transient.output_dict(0.0, x, u)["contact_length"]
    assert_allclose(x[0], slip * L, rtol=1e-9, err_msg="steady shear displacement j = i L")
    assert_allclose(transient.output_dict(0.0, x, u)["F_traction"],
                    steady.output_dict(0.0, np.zeros(1), u)["F_traction"], rtol=1e-9,
                    err_msg="transient traction must converge to the memoryless Eq. 5")
    # from rest, the shear builds up with the time constant L / v_track
    tau = L / v_track
    x_tau = transient.advance(0.0, tau, np.zeros(1), u)
    assert_allclose(x_tau[0], slip * L * (1 - math.exp(-1.0)), rtol=1e-6,
                    err_msg="first-order build-up of the shear displacement")
