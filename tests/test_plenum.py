"""Air cushion (components/plenum.py, fmus/plenum_fmu.py, fmus/plenum_qs_fmu.py).

The reference result tests/reference/plenum.csv is written by :func:`write_reference`
(``python tests/test_plenum.py``) from :func:`reference_case`.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
import pytest
from fmpy.validation import validate_fmu

from heactv.components._subsystem import simulate
from heactv.components.errors import ParameterError
from heactv.components.plenum import (G, Plenum, PlenumParams, QuasiStaticPlenum, compression,
                                      cushion_stiffness, fan_flow, final_pressure,
                                      free_surface_stiffness, ground_sinkage, leak_gap, leakage_flow,
                                      natural_frequency_fixed, natural_frequency_free,
                                      series_stiffness, steady_state_pressure, total_heave)

from _fmi import (build_module_fmus, compare_reference_csv, fmu_series, free, open_slave,
                  rollback_step, write_reference_csv)

REFERENCE = Path(__file__).parent / "reference" / "plenum.csv"


# -- reference case ------------------------------------------------------------------------
def reference_case():
    """Dynamic plenum with defaults, 0.4 s at h = 10 ms: fan spun up from 0 to 300 rad/s
    command, the plate riding 0..10 mm above the ground and heaving (gap rate consistent); the
    ground under the cushion rigid, then Sarawak peat from 0.3 s."""
    times = np.round(np.arange(41) * 0.01, 12)
    cmd = np.where(times < 0.2, 300.0, 220.0)
    gap = 0.005 + 0.005 * np.sin(2 * np.pi * 2.5 * times)
    rate = 0.005 * 2 * np.pi * 2.5 * np.cos(2 * np.pi * 2.5 * times)
    # rigid ground, then from 0.3 s Sarawak peat under the cushion (the gap grows by its sinkage)
    k_p = np.where(times < 0.3, 0.0, 59650.0)
    m_m = np.where(times < 0.3, 0.0, 7420.0)
    return Plenum(PlenumParams(omega_fan0=250.0)), times, np.column_stack([cmd, gap, rate, k_p, m_m])


def write_reference(path: Path = REFERENCE) -> None:
    """Write the reference CSV: time, inputs, outputs (17 significant digits)."""
    model, times, inputs = reference_case()
    write_reference_csv(path, model, times, inputs)


# -- physics ------------------------------------------------------------------------------------
def _run(model, u, t_end, h):
    x = model.initial_state()
    n = int(round(t_end / h))
    xs = [x]
    for k in range(n):
        x = model.advance(k * h, h, x, u)
        xs.append(x)
    return np.array(xs)


@pytest.mark.parametrize("cmd,gap", [(300.0, 0.0), (250.0, 0.01), (200.0, -0.02)])
def test_dynamic_steady_state_is_eq11_balance(cmd, gap):
    par = PlenumParams(omega_fan0=cmd)
    model = Plenum(par)
    xs = _run(model, np.array([cmd, gap, 0.0, 0.0, 0.0]), 1.0, 0.02)
    h = leak_gap(gap, par)
    p_ss = steady_state_pressure(cmd, h, par)
    assert xs[-1, 0] == pytest.approx(p_ss, rel=1e-9)
    # the closed form is the Eq. 11 balance: fan inflow = h L_c D_c sqrt(2 p / rho)
    q_leak = h * par.L_c * par.D_c * math.sqrt(2 * p_ss / par.rho)
    assert fan_flow(p_ss, cmd, par) == pytest.approx(q_leak, rel=1e-12)
    assert leakage_flow(p_ss, h, par) == pytest.approx(q_leak, rel=1e-14)


def test_default_fan_reaches_delta_0_8():
    """Issue 16: the fan reaches P1 Figs. 9-11's delta = 0.8 (5.05 kPa on A_C for 3433.5 N) with the
    skirt sealed; the closed form p = Q_max^2 / (Q_max^2/dp_max + c^2) at full speed."""
    par = PlenumParams()
    h = leak_gap(0.0, par)
    p_ss = steady_state_pressure(par.omega_max, h, par)
    c = h * par.L_c * par.D_c * math.sqrt(2.0 / par.rho)
    assert p_ss == pytest.approx(par.Q_max ** 2 / (par.Q_max ** 2 / par.dp_max + c * c), rel=1e-12)
    assert p_ss * par.A_C / 3433.5 >= 0.8
    assert p_ss >= 0.8 * 3433.5 / 0.544
    # and its electrical power there is what docs/models/plenum.md says (5.47 kW)
    P_el = p_ss * fan_flow(p_ss, par.omega_max, par) / (par.eta_fan * par.eta_motor)
    assert P_el == pytest.approx(5475.0, rel=2e-3)


def test_leak_gap_seals_and_opens():
    par = PlenumParams()
    assert leak_gap(-0.1, par) == pytest.approx(par.h_c, abs=1e-6)  # eps^2/(4|g|) tail
    assert leak_gap(0.05, par) == pytest.approx(par.h_c + 0.05, abs=2e-6)
    assert leak_gap(0.0, par) == pytest.approx(par.h_c + par.gap_smooth / 2, rel=1e-15)


def test_cushion_equations_15_to_24_with_numbers():
    W_ac, A_C, h_i = 1100.0, 0.544, 0.30
    p_f = final_pressure(W_ac, A_C)  # Eq. 17
    assert p_f == pytest.approx(101325.0 + 1100.0 / 0.544, rel=1e-15)
    assert p_f == pytest.approx(103347.0588235294, rel=1e-12)
    k_C = cushion_stiffness(p_f, A_C, h_i)  # Eq. 18
    assert k_C == pytest.approx(103347.0588235294 * 1.4 * 0.544 / 0.30, rel=1e-12)
    assert k_C == pytest.approx(262363.7333, rel=1e-6)
    dz = compression(W_ac, k_C)  # Eq. 19
    assert dz == pytest.approx(1100.0 / 262363.7333, rel=1e-6)
    assert dz == pytest.approx(4.19265e-3, rel=1e-5)
    M = W_ac / G
    f = natural_frequency_fixed(k_C, M)  # Eq. 20
    assert f == pytest.approx(math.sqrt(262363.7333 / (1100 / 9.80665)) / (2 * math.pi), rel=1e-6)
    assert f == pytest.approx(7.6968, rel=1e-4)
    k_F = free_surface_stiffness(A_C)  # Eq. 21
    assert k_F == pytest.approx(1000 * 9.80665 * 0.544, rel=1e-15)
    k_T = series_stiffness(k_C, k_F)  # Eq. 22
    assert 1 / k_T == pytest.approx(1 / k_C + 1 / k_F, rel=1e-14)
    assert k_T < k_F < k_C  # the free surface is the soft spring (paper's statement)
    assert total_heave(W_ac, k_C, k_F) == pytest.approx(W_ac / k_T, rel=1e-14)  # Eq. 23
    f_free = natural_frequency_free(k_T, M)  # Eq. 24 with M_A = M_ac
    assert f_free == pytest.approx(math.sqrt(k_T / (2 * M)) / (2 * math.pi), rel=1e-14)


def test_outputs_k_cushion_and_f_fixed_use_absolute_pressure():
    par = PlenumParams()
    model = Plenum(par)
    p = 1100.0 / par.A_C
    y = model.output_dict(0.0, np.array([p, 0.0]), np.zeros(5))
    k_C = cushion_stiffness(par.p_atm + p, par.A_C, par.h_i, par.n_poly)
    assert y["k_cushion"] == pytest.approx(k_C, rel=1e-14)
    assert y["f_fixed"] == pytest.approx(natural_frequency_fixed(k_C, 1100.0 / G), rel=1e-12)
    assert y["F_lift"] == pytest.approx(1100.0, rel=1e-14)
    assert model.output_dict(0.0, np.array([0.0, 0.0]), np.zeros(5))["f_fixed"] == 0.0


def test_fan_power_chain():
    par = PlenumParams(eta_fan=1.0, eta_motor=1.0)
    model = Plenum(par)
    y = model.output_dict(0.0, np.array([2000.0, 280.0]), np.array([280.0, 0.0, 0.0, 0.0, 0.0]))
    # eta = 1 reproduces P1 Eq. 12, P_c = p Q
    assert y["P_fan_electric"] == pytest.approx(2000.0 * y["Q_fan"], rel=1e-15)
    par = PlenumParams()
    y = Plenum(par).output_dict(0.0, np.array([2000.0, 280.0]), np.array([280.0, 0.0, 0.0, 0.0, 0.0]))
    assert y["P_fan_electric"] == pytest.approx(y["P_fan_air"] / 0.6 / 0.85, rel=1e-14)


@pytest.mark.parametrize("h", [1e-3, 5e-3, 2e-2])
def test_pressure_never_negative_fan_stopped_gap_opening(h):
    model = Plenum(PlenumParams(p0=3000.0, omega_fan0=0.0))
    u = np.array([0.0, 0.05, 0.5, 0.0, 0.0])  # fan stopped, plate lifting off at 0.5 m/s
    xs = _run(model, u, 0.2, h)
    assert np.all(xs[:, 0] >= 0.0)
    assert xs[-1, 0] == 0.0
    # within a macro step too (sub-step results are clamped)
    x = np.array([3000.0, 0.0])
    for k in range(200):
        x = model.advance(k * 1e-4, 1e-4, x, u)
        assert x[0] >= 0.0


def test_pressure_never_negative_decay_by_leakage():
    model = Plenum(PlenumParams(p0=2000.0))
    xs = _run(model, np.array([0.0, 0.0, 0.0, 0.0, 0.0]), 0.5, 0.02)
    assert np.all(xs[:, 0] >= 0.0)
    assert np.all(np.diff(xs[:, 0]) <= 0.0)  # monotone decay, no RK4 ringing near p = 0
    assert xs[-1, 0] < 1.0


def _radau_reference(model, u, times):
    """The same derivatives integrated by scipy's Radau at rtol 1e-11 (independent reference)."""
    sol = solve_ivp(lambda t, x: model.derivatives(t, x, u), (times[0], times[-1]), model.initial_state(),
                    method="Radau", rtol=1e-11, atol=1e-9, t_eval=times)
    return sol.y.T


#: the fan before issue 16 (2.97 kPa at full speed) and the default one (5.20 kPa)
FORMER_FAN = {"dp_max": 4000.0, "Q_max": 0.8}


@pytest.mark.parametrize("fan", ["former", "default"])
@pytest.mark.parametrize("h", [1e-3, 2e-3, 5e-3, 1e-2, 2e-2])
def test_stable_and_accurate_at_macro_steps_up_to_20ms(h, fan):
    """Spin-up from ambient at full speed (pressure eigenvalue down to -7.6e3 1/s): monotone,
    no overshoot, the Eq. 11 steady state, and within 0.5 Pa of ~3 kPa (1.7e-4 of the steady
    pressure: 0.5 Pa for the former fan, 0.87 Pa for the default 5.2 kPa one) of a Radau
    solution at every macro step (exponential Rosenbrock-Euler with error-controlled
    sub-steps)."""
    par = PlenumParams(omega_fan0=300.0, **(FORMER_FAN if fan == "former" else {}))
    model = Plenum(par)
    u = np.array([300.0, 0.0, 0.0, 0.0, 0.0])
    xs = _run(model, u, 0.2, h)
    p_ss = steady_state_pressure(300.0, leak_gap(0.0, par), par)
    assert np.all(np.diff(xs[:, 0]) >= 0.0)
    assert np.all(xs[:, 0] <= p_ss * (1 + 1e-12))
    assert xs[-1, 0] == pytest.approx(p_ss, rel=1e-9)
    times = np.arange(len(xs)) * h
    ref = _radau_reference(model, u, times)
    # 0.5 Pa at the former fan's 2970 Pa: the same relative accuracy for every fan
    np.testing.assert_allclose(xs[:, 0], ref[:, 0], rtol=0.0, atol=0.5 * p_ss / 2969.47,
                               err_msg=f"pressure vs Radau, macro step {h}")
    np.testing.assert_allclose(xs[:, 1], ref[:, 1], rtol=1e-9, atol=1e-9,
                               err_msg=f"fan speed vs Radau (exact lag), macro step {h}")


@pytest.mark.parametrize("fan", ["former", "default"])
def test_accurate_on_a_heaving_plate(fan):
    """The reference case's heave and fan-command step: each 10 ms step within 1 Pa of a Radau
    step from the same state (local error; both restart from the Radau state) with the former fan
    (2.2 kPa peak), and within the same 4.5e-4 of the peak pressure with the default fan (3.9 kPa
    peak: 1.75 Pa)."""
    _, times, inputs = reference_case()
    model = Plenum(PlenumParams(omega_fan0=250.0, **(FORMER_FAN if fan == "former" else {})))
    start = model.initial_state()
    worst = peak = 0.0
    for k in range(len(times) - 1):
        u = inputs[k]
        x = model.advance(times[k], times[k + 1] - times[k], start, u)
        sol = solve_ivp(lambda t, xx, u=u: model.derivatives(t, xx, u), (times[k], times[k + 1]), start,
                        method="Radau", rtol=1e-11, atol=1e-9)
        ref = sol.y[:, -1]
        worst = max(worst, abs(x[0] - ref[0]))
        peak = max(peak, ref[0])
        start = ref
    bound = 1.0 if fan == "former" else 1.0 * peak / 2210.6
    assert worst <= bound, f"local pressure error {worst:.3g} Pa above {bound:.3g} Pa"


def test_stable_with_heave_and_fan_stall():
    """Compression beyond the fan shut-off pressure (no backflow) and back: bounded, finite."""
    model = Plenum(PlenumParams(p0=3000.0, omega_fan0=300.0))
    x = model.initial_state()
    for k in range(100):
        t = k * 0.02
        rate = -0.05 if k < 50 else 0.05
        x = model.advance(t, 0.02, x, np.array([300.0, 0.02 + rate * (t - 1.0), rate, 0.0, 0.0]))
        assert np.all(np.isfinite(x)) and x[0] >= 0.0 and x[0] < 20000.0


def test_quasi_static_equals_dynamic_steady_state():
    par = PlenumParams(omega_fan0=260.0)
    u = np.array([260.0, 0.004, 0.0, 0.0, 0.0])
    dyn = Plenum(par)
    xs = _run(dyn, u, 1.0, 0.02)
    qs = QuasiStaticPlenum(par)
    y_qs = qs.output_dict(0.0, np.array([260.0]), u)
    y_dyn = dyn.output_dict(0.0, xs[-1], u)
    for name in ("p_cushion", "F_lift", "Q_fan", "Q_leak", "P_fan_electric", "k_cushion", "f_fixed"):
        assert y_qs[name] == pytest.approx(y_dyn[name], rel=1e-9), name
    assert y_qs["p_cushion"] == pytest.approx(steady_state_pressure(260.0, leak_gap(0.004, par), par),
                                              rel=1e-12)


def test_quasi_static_volume_change_and_floor():
    par = PlenumParams()
    qs = QuasiStaticPlenum(par)
    p0 = qs.pressure(300.0, np.array([300.0, 0.0, 0.0, 0.0, 0.0]))
    assert qs.pressure(300.0, np.array([300.0, 0.0, -0.2, 0.0, 0.0])) > p0  # compression raises p
    assert qs.pressure(300.0, np.array([300.0, 0.0, 0.1, 0.0, 0.0])) < p0
    assert qs.pressure(300.0, np.array([300.0, 0.0, 5.0, 0.0, 0.0])) == 0.0  # lift-off faster than the fan
    assert qs.pressure(0.0, np.array([0.0, 0.0, 0.0, 0.0, 0.0])) == 0.0
    # fan stopped, plate pressed down: the squeezed air leaks out, Q_leak = -A_C dg/dt
    p_sq = qs.pressure(0.0, np.array([0.0, 0.0, -0.01, 0.0, 0.0]))
    assert leakage_flow(p_sq, leak_gap(0.0, par), par) == pytest.approx(0.01 * par.A_C, rel=1e-12)


def test_fan_speed_lag_and_clip():
    par = PlenumParams(tau_fan=0.5)
    model = Plenum(par)
    xs = _run(model, np.array([1000.0, 0.0, 0.0, 0.0, 0.0]), 0.5, 0.01)
    assert xs[-1, 1] == pytest.approx(300.0 * (1 - math.exp(-1.0)), rel=1e-9)
    xs = _run(model, np.array([-50.0, 0.0, 0.0, 0.0, 0.0]), 0.1, 0.01)
    assert np.all(xs[:, 1] == 0.0)


def test_feedthrough_declared():
    gap_deps = ("plate_gap", "ground_k_p", "ground_m_m")
    assert Plenum.feedthrough == {"Q_leak": gap_deps, "h_leak": gap_deps, "gap_to_ground": gap_deps,
                                  "z_ground": ("ground_k_p", "ground_m_m")}
    names = {s.name for s in Plenum.outputs}
    assert set(QuasiStaticPlenum.feedthrough) == names - {"fan_speed"}
    assert Plenum.outputs == QuasiStaticPlenum.outputs and Plenum.inputs == QuasiStaticPlenum.inputs
    assert [s.name for s in Plenum.states] == ["p", "omega_fan"]
    assert [s.name for s in Plenum.inputs] == ["fan_speed_cmd", "plate_gap", "plate_gap_rate", "ground_k_p",
                                               "ground_m_m"]
    # exact for the dynamic plenum: an output changes with an input iff it is declared
    m = Plenum()
    x = np.array([2000.0, 280.0])
    base = np.array([280.0, 0.004, 0.01, 59650.0, 7420.0])
    y0 = m.output_dict(0.0, x, base)
    for j, sig in enumerate(Plenum.inputs):
        u = base.copy()
        u[j] *= 1.1
        y1 = m.output_dict(0.0, x, u)
        for out in y0:
            assert (y1[out] != y0[out]) == (sig.name in Plenum.feedthrough.get(out, ())), (out, sig.name)


def test_gap_to_the_ground_the_cushion_presses_down():
    """Issue 16: the leakage gap is measured to the ground under the cushion, which sinks under the
    cushion pressure by Wong's law on the footprint (the terrain's cushion_ground_sinkage)."""
    from heactv.components import terrain as T
    par = PlenumParams()
    D_hc = 4 * 0.8 * 0.68 / (2 * (0.8 + 0.68))
    k_p, m_m, p, g0 = 59650.0, 7420.0, 2000.0, -0.01
    z_g = (-k_p + math.sqrt(k_p ** 2 + 16 * m_m * p / D_hc)) / (8 * m_m / D_hc)   # textbook root
    assert ground_sinkage(p, k_p, m_m, par) == pytest.approx(z_g, rel=1e-12)
    assert ground_sinkage(p, k_p, m_m, par) == pytest.approx(
        T.cushion_ground_sinkage(p, k_p, m_m, T.TerrainParams().D_hc), rel=1e-13)
    assert ground_sinkage(p, 0.0, 0.0, par) == 0.0   # rigid
    y = Plenum(par).output_dict(0.0, np.array([p, 280.0]), np.array([280.0, g0, 0.0, k_p, m_m]))
    assert y["z_ground"] == pytest.approx(z_g, rel=1e-12)
    assert y["gap_to_ground"] == pytest.approx(g0 + z_g, rel=1e-12)
    assert y["Q_leak"] == pytest.approx(leakage_flow(p, leak_gap(g0 + z_g, par), par), rel=1e-12)
    # the quasi-static balance with the yielding ground is below the rigid one (more leakage)
    qs = QuasiStaticPlenum(par)
    p_rigid = qs.pressure(300.0, np.array([300.0, g0, 0.0, 0.0, 0.0]))
    p_soft = qs.pressure(300.0, np.array([300.0, g0, 0.0, k_p, m_m]))
    assert p_soft < p_rigid
    h = leak_gap(g0 + ground_sinkage(p_soft, k_p, m_m, par), par)
    assert fan_flow(p_soft, 300.0, par) == pytest.approx(leakage_flow(p_soft, h, par), rel=1e-9)


@pytest.mark.parametrize("changes", [{"D_c": 0.0}, {"D_c": 1.5}, {"omega_fan0": 400.0},
                                     {"A_C": 1.0}, {"rho": -1.0}, {"h_c": 0.0}])
def test_invalid_parameters(changes):
    with pytest.raises(ParameterError):
        PlenumParams().replace(**changes)


def test_reference_component():
    model, times, inputs = reference_case()
    out = simulate(model, times, inputs)
    compare_reference_csv(out, REFERENCE, model.outputs, rtol=0, atol=1e-9)


# -- FMUs -----------------------------------------------------------------------------------
fmus = build_module_fmus("plenum", "plenum_qs")


@pytest.mark.parametrize("name", ["plenum", "plenum_qs"])
def test_fmu_validates(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.parametrize("name,cls", [("plenum", Plenum), ("plenum_qs", QuasiStaticPlenum)])
def test_fmu_equals_component(fmus, name, cls):
    model, times, inputs = reference_case()
    model = cls(model.params)
    out = fmu_series(fmus[name], cls, times, inputs, parameters={"omega_fan0": 250.0})
    np.testing.assert_allclose(out, simulate(model, times, inputs), rtol=1e-12, atol=1e-12)
    if cls is Plenum:
        compare_reference_csv(out, REFERENCE, cls.outputs, rtol=0, atol=1e-9)


def test_fmu_rollback_and_serialize(fmus):
    slave, vrs, _ = open_slave(fmus["plenum"])
    try:
        names = [s.name for s in Plenum.outputs]
        out_vr = [vrs[n] for n in names]
        slave.setReal([vrs["fan_speed_cmd"], vrs["plate_gap"]], [300.0, 0.002])
        for k in range(5):
            slave.doStep(k * 0.02, 0.02)
        y1, y2, y3, _ = rollback_step(slave, out_vr, 0.1, 0.02,
                                      perturb_serialized=lambda: slave.doStep(0.12, 0.02))
    finally:
        free(slave)
    assert y1 == y2  # bit-identical
    assert y3 == y1


if __name__ == "__main__":
    write_reference()
    print(f"wrote {REFERENCE}")


def test_leak_gap_and_leakage_accept_arrays():
    # the estimator's Gauss-Hermite nodes go through leak_gap and leakage_flow as one array
    from heactv.components.plenum import PlenumParams, leak_gap, leakage_flow
    pp = PlenumParams()
    g = np.linspace(-0.01, 0.01, 41)
    want = np.array([leakage_flow(2000.0, leak_gap(float(v), pp), pp) for v in g])
    np.testing.assert_allclose(leakage_flow(2000.0, leak_gap(g, pp), pp), want, rtol=1e-15, atol=0,
                               err_msg="array path = scalar path")
