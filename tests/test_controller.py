"""Controller: designed poles, closed-loop settling, anti-windup, slip limiter, cushion, propeller, FMU
(the sampled controller: commands held from the end of each step, no direct feedthrough), margins with
the co-simulation's latencies."""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import control
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from heactv.components import _gains
from heactv.components._subsystem import simulate
from heactv.components.controller import (F_PEAK, X_PEAK, Controller, ControllerParams, slip_reference,
                                          wong_bracket)

from _fmi import build_module_fmu, free, open_slave, output_dependencies, replay_from_saved_state

FMU_NAME = "controller"
ROOT = Path(__file__).resolve().parents[1]


def _design():
    spec = importlib.util.spec_from_file_location("control_design", ROOT / "docs" / "control_design.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _out(y, name):
    return y[Controller.index("outputs")[name]]


def test_traction_peak_constants():
    xs = np.linspace(0.5, 4.0, 350001)
    f = np.array([wong_bracket(x) for x in xs])
    assert xs[f.argmax()] == pytest.approx(X_PEAK, abs=2e-5)
    assert f.max() == pytest.approx(F_PEAK, rel=1e-12)
    p = ControllerParams()
    # the slip limit from the plant's contact length L(z) (P1 Eq. 5), at the set point 65 mm:
    # L = 0.065 / tan 30 deg + 1.0 + 0.1 sin 30 deg = 1.1626 m (issue 16; it was the assumed 1.0 m)
    L65 = 0.065 / math.tan(math.radians(30.0)) + 1.0 + 0.1 * 0.5
    assert p.L_track == pytest.approx(L65, rel=1e-14)
    assert slip_reference(p) == pytest.approx(0.9 * X_PEAK * 0.0124 / L65, rel=1e-12)
    for z in (0.0, 0.03, 0.1, 0.15):
        L = z / math.tan(math.radians(30.0)) + 1.05
        assert slip_reference(p, z) == pytest.approx(0.9 * X_PEAK * 0.0124 / L, rel=1e-12)
        # always below the plant's true traction peak at that sinkage
        assert slip_reference(p, z) < X_PEAK * 0.0124 / L
    # mode 1 (tractive-efficiency optimum) lies below the traction peak
    i_te = slip_reference(p.replace(slip_ref_mode=1))
    assert 0.0 < i_te < X_PEAK * 0.0124


def test_gains_are_generated_and_give_the_designed_poles():
    d = _design()
    cp = ControllerParams()
    sd, cd = d.speed_design(cp), d.cushion_design(cp)
    sl = d.slip_design(cp, sd)
    assert (_gains.KP_V, _gains.KI_V, _gains.KP_Z, _gains.KI_Z, _gains.K_SLIP) == pytest.approx(
        (sd["kp"], sd["ki"], cd["kp"], cd["ki"], sl["k_slip"]), rel=1e-12)
    assert "GENERATED" in (ROOT / "components" / "_gains.py").read_text().splitlines()[0]
    # reduced speed model with the controller's PI: poles = P_SPEED
    b, dd, M = sd["b"], sd["d"], sd["M_eq"]
    A = np.array([[-(dd + b * cp.kp_v) / M, b * cp.ki_v / M], [-1.0, 0.0]])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A).real), np.sort(_gains.P_SPEED), rtol=1e-9)
    # cushion: tau w' = w_cmd - w, dz = -g w, PI on z - z_ref
    g, tau = cd["g"], cd["tau"]
    A = np.array([[(-1.0 - cp.kp_z * g) / tau, cp.ki_z / tau], [-g, 0.0]])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A).real), np.sort(_gains.P_CUSHION), rtol=1e-9)
    # margins on the full models are healthy
    assert sd["pm"] > 45.0 and cd["pm"] > 45.0 and cd["gm"] > 2.0


def _run_speed_loop(p, t_end, h=1e-3, v_bus=lambda t: 12.0, R=0.0):
    """Controller in closed loop with the reduced linear plant M_eq v' = b V - d v - R (slip 0)."""
    d = _design().speed_design(p)
    b, dd, M = d["b"], d["d"], d["M_eq"]
    ctl = Controller(p)
    x = ctl.initial_state()
    v = 0.0
    t = np.arange(0.0, t_end + h / 2, h)
    vs, xis, Vs = [], [], []
    for tk in t:
        u = np.array([v, 0.0, 0.0, 0.0, v_bus(tk)])
        V = ctl.outputs_of(tk, x, u)[0]
        vs.append(v)
        xis.append(x[0])
        Vs.append(V)
        x = ctl.advance(tk, h, x, u)
        # plant, RK4 with V held
        f = lambda vv: (b * V - dd * vv - R) / M  # noqa: E731
        k1 = f(v); k2 = f(v + h / 2 * k1); k3 = f(v + h / 2 * k2); k4 = f(v + h * k3)
        v = v + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return t, np.array(vs), np.array(xis), np.array(Vs), d


def test_closed_loop_reaches_target_with_designed_dynamics():
    step = 0.2   # small enough that neither the slip limiter nor the bus voltage acts
    p = ControllerParams(v_target=step, ramp_rate=1e6)
    t, v, xi, V, d = _run_speed_loop(p, 4.0)
    assert np.all(V < 12.0)
    # linear closed loop of the design model (PI + back-EMF feed-forward), step on v_ref
    b, dd, M = d["b"], d["d"], d["M_eq"]
    ff = p.K_e * p.gear / p.r_sprocket
    A = [[-(dd + b * p.kp_v) / M, b * p.ki_v / M], [-1.0, 0.0]]
    B = [[b * (ff + p.kp_v) / M], [1.0]]
    sys = control.ss(A, B, [[1.0, 0.0]], [[0.0]])
    np.testing.assert_allclose(np.sort(control.poles(sys).real), np.sort(_gains.P_SPEED), rtol=1e-9)
    lin = control.forced_response(sys, t, step * np.ones_like(t)).outputs
    assert np.max(np.abs(v - lin)) < 0.01 * step
    info = control.step_info(sys * (1.0 / control.dcgain(sys)), T=t, SettlingTimeThreshold=0.02)
    ts = info["SettlingTime"]
    assert 0.5 < ts < 2.0           # dominant pole -3 1/s
    after = t >= ts + 0.05
    assert np.all(np.abs(v[after] - step) < 0.02 * step)
    assert abs(v[-1] - step) < 1e-3 * step


def test_anti_windup_keeps_the_integrator_bounded():
    p = ControllerParams()
    # bus sagging to 6 V for 30 s: the target 2.78 m/s cannot be reached, then back to 12 V
    t, v, xi, V, d = _run_speed_loop(p, 45.0, h=2e-3, v_bus=lambda t: 6.0 if t < 30.0 else 12.0,
                                     R=170.0)
    sat = (t > 5.0) & (t < 30.0)
    assert np.all(V[sat] <= 6.0 + 1e-12)
    assert np.max(np.abs(xi)) < 1.0                   # without anti-windup: ~1.2 m/s * 25 s = 30 m
    assert np.ptp(xi[(t > 20.0) & (t < 30.0)]) < 1e-3  # settled, not drifting
    assert np.max(v[t > 30.0]) < 1.05 * p.v_target     # no wind-up overshoot on recovery
    assert abs(v[-1] - p.v_target) < 0.01


def test_slip_limiter_reduces_voltage_when_slip_exceeds_reference():
    ctl = Controller()
    x = ctl.initial_state()
    i_ref = ctl.slip_ref   # at the set point z_ref = 65 mm, which the inputs give
    p = ctl.params
    z = p.z_ref
    ys = [ctl.outputs_of(10.0, x, np.array([2.0, s, z, 0.0, 12.0])) for s in (i_ref, i_ref + 0.02, i_ref + 0.05)]
    V = [_out(y, "track_voltage_cmd") for y in ys]
    assert all(_out(y, "slip_limit_active") == 1.0 for y in ys)
    assert V[0] > V[1] > V[2]
    assert V[0] - V[1] == pytest.approx(ctl.params.k_slip * 0.02, rel=1e-9)
    # at the reference slip the limit is back-EMF of the sprocket speed plus the drop of the traction current
    emf = p.K_e * p.gear * 2.0 / (p.r_sprocket * (1 - i_ref))
    # traction at i_ref with L(z) and all weight on the tracks (p_cushion = 0), P1 Eq. 5:
    L = z / math.tan(math.radians(30.0)) + 1.05
    F_ref = (2 * 0.254 * L * 380.0 + 3433.5 * math.tan(math.radians(20.0))) * wong_bracket(i_ref * L / 0.0124)
    v_trac = p.R_a * p.r_sprocket * F_ref / (p.n_motors * p.gear * p.eta_g * p.K_t)
    assert V[0] == pytest.approx(emf + v_trac, rel=1e-12)
    # the cushion's share of the load lowers the traction cap, hence the limiter's current
    pc = 1500.0
    y = ctl.outputs_of(10.0, x, np.array([2.0, i_ref, z, pc, 12.0]))
    F_ref_c = (2 * 0.254 * L * 380.0 + (3433.5 - 0.544 * pc) * math.tan(math.radians(20.0))) * wong_bracket(
        i_ref * L / 0.0124)
    assert _out(y, "F_traction_cap") == pytest.approx(F_ref_c / wong_bracket(i_ref * L / 0.0124) * F_PEAK, rel=1e-12)
    assert _out(y, "track_voltage_cmd") == pytest.approx(
        emf + p.R_a * p.r_sprocket * F_ref_c / (p.n_motors * p.gear * p.eta_g * p.K_t), rel=1e-12)
    # standstill: no slip feedback, the stall voltage gives the traction F(i_ref)
    y = ctl.outputs_of(0.0, x, np.array([0.0, 1.0, z, 0.0, 12.0]))
    assert _out(y, "track_voltage_cmd") == pytest.approx(0.0)  # v_ref(0) = 0
    y = ctl.outputs_of(1.0, x, np.array([0.0, 1.0, z, 0.0, 12.0]))
    assert _out(y, "track_voltage_cmd") == pytest.approx(v_trac, rel=1e-12)


def test_slip_limit_follows_the_sinkage():
    """slip_ref = 0.9 X_PEAK K_w / L(z): lower at deeper sinkage (longer contact), as the plant's peak."""
    ctl = Controller()
    x = ctl.initial_state()
    refs = []
    for z in (0.03, 0.065, 0.12):
        y = ctl.outputs_of(10.0, x, np.array([2.0, 0.0, z, 0.0, 12.0]))
        L = z / math.tan(math.radians(30.0)) + 1.05
        assert _out(y, "contact_length") == pytest.approx(L, rel=1e-14)
        assert _out(y, "slip_ref") == pytest.approx(0.9 * X_PEAK * 0.0124 / L, rel=1e-12)
        refs.append(_out(y, "slip_ref"))
    assert refs[0] > refs[1] > refs[2]


def test_fan_off_below_limit_and_cushion_loop_holds_sinkage():
    ctl = Controller()
    x = ctl.initial_state()
    assert _out(ctl.outputs_of(0.0, x, np.array([0.0, 0.0, 0.03, 0.0, 12.0])), "fan_speed_cmd") == 0.0
    # quasi-static plant: W = A_t (k_p z + 4 m_m z^2 / D_h) + kappa w^2 A_C, fan lag tau
    d = _design()
    kappa, tau = d.fan_gain()
    A_t, Dh = 2 * d.B_T * d.L_T, d.D_H

    def sinkage(w):
        pc = kappa * w * w
        F = max(d.W - pc * 0.544, 0.0)
        a, b_ = 4 * d.M_M / Dh, d.K_P
        return (-b_ + math.sqrt(b_ * b_ + 4 * a * F / A_t)) / (2 * a)

    assert sinkage(0.0) > 0.095           # ~101 mm without the cushion
    h, w = 2e-3, 0.0
    zs, ws = [], []
    for k in range(int(15.0 / h)):
        z = sinkage(w)
        u = np.array([0.0, 0.0, z, kappa * w * w, 12.0])
        cmd = ctl.outputs_of(k * h, x, u)[1]
        assert 0.0 <= cmd <= ctl.params.omega_fan_max
        x = ctl.advance(k * h, h, x, u)
        w += h * (cmd - w) / tau
        zs.append(z)
        ws.append(cmd)
    zs = np.array(zs)
    assert abs(zs[-1] - ctl.params.z_ref) < 1e-4
    assert np.all(zs[int(6.0 / h):] <= ctl.params.z_limit)
    # saturation: an impossible sinkage keeps the command at the limit with a bounded integrator
    x = ctl.initial_state()
    for k in range(2000):
        x = ctl.advance(k * 0.01, 0.01, x, np.array([0.0, 0.0, 0.3, 0.0, 12.0]))
    y = ctl.outputs_of(20.0, x, np.array([0.0, 0.0, 0.3, 0.0, 12.0]))
    assert _out(y, "fan_speed_cmd") == ctl.params.omega_fan_max
    assert abs(x[1]) < 1.0


def test_propeller_commanded_at_the_traction_limit():
    """prop_mode 0 (default): no thrust below prop_slip_on x slip_ref, a linear ramp to prop_T_max at slip_ref."""
    p = ControllerParams()
    ctl = Controller(p)
    x = ctl.initial_state()
    i_ref = ctl.slip_ref
    for frac, want in ((0.0, 0.0), (0.5, 0.0), (0.7, 0.0), (0.85, 0.5), (1.0, 1.0), (2.0, 1.0)):
        y = ctl.outputs_of(5.0, x, np.array([2.5, frac * i_ref, p.z_ref, 1500.0, 12.0]))
        assert _out(y, "thrust_cmd") == pytest.approx(want * p.prop_T_max, rel=1e-9, abs=1e-9), frac
        if want == 0.0:
            assert _out(y, "prop_voltage_cmd") == 0.0
    # faded in with speed like the slip feedback
    y = ctl.outputs_of(5.0, x, np.array([0.15, i_ref, p.z_ref, 0.0, 12.0]))
    assert _out(y, "thrust_cmd") == pytest.approx(0.5 * p.prop_T_max, rel=1e-12)


def test_propeller_inverse_and_clipping():
    from scipy.optimize import brentq
    p = ControllerParams(prop_mode=1)
    ctl = Controller(p)
    x = ctl.initial_state()
    x[2] = 48.0  # sampled bus voltage (state): a high bus so the inverse is not clipped
    pc, v_air = 600.0, 2.5
    y = ctl.outputs_of(0.0, x, np.array([v_air, 0.0, 0.0, pc, 48.0]))
    T = _out(y, "thrust_cmd")
    assert T == pytest.approx(pc * p.A_C * math.tan(math.radians(p.phi)), rel=1e-12)
    V = _out(y, "prop_voltage_cmd")
    assert 0.0 < V < 48.0
    # forward steady state: K_e w + R_a Q(w)/K_t = V, Q = k_T w (v + v_i/FM) + b w, T = k_T w^2
    def residual(w):
        return p.K_e_prop * w + p.R_a_prop * ctl.prop_torque(w, p.k_T * w * w, v_air) / p.K_t_prop - V
    w = brentq(residual, 0.0, V / p.K_e_prop, xtol=1e-14)
    assert p.k_T * w * w == pytest.approx(T, rel=1e-9)
    # clipped to the (sampled) bus, never negative
    x[2] = 12.0
    assert _out(ctl.outputs_of(0.0, x, np.array([0.0, 0.0, 0.0, 1e5, 12.0])), "prop_voltage_cmd") == 12.0
    assert _out(ctl.outputs_of(0.0, x, np.array([0.0, 0.0, 0.0, -50.0, 12.0])), "prop_voltage_cmd") == 0.0


def test_propeller_inverse_matches_propeller_component():
    prop_mod = pytest.importorskip("heactv.components.propeller")
    prop = prop_mod.Propeller()
    ctl = Controller(ControllerParams(prop_mode=1))
    for pc, v_air in ((150.0, 0.0), (400.0, 2.78)):
        y = ctl.outputs_of(0.0, ctl.initial_state(), np.array([v_air, 0.0, 0.0, pc, 12.0]))
        V, T = _out(y, "prop_voltage_cmd"), _out(y, "thrust_cmd")
        assert V < 12.0
        w = prop.steady_speed(V, v_air)
        thrust = prop.outputs_of(0.0, np.array([w]), np.array([V, v_air]))[0]
        assert thrust == pytest.approx(T, rel=1e-6)


def test_outputs_always_within_actuator_ranges():
    rng = np.random.default_rng(0)
    ctl = Controller()
    for _ in range(2000):
        x = np.append(rng.normal(0.0, 2.0, size=2), rng.uniform(-1, 14))  # integrators, sampled bus
        u = np.array([rng.uniform(-1, 5), rng.uniform(-1, 1.0), rng.uniform(0, 0.3),
                      rng.uniform(-100, 5000), rng.uniform(-1, 14)])
        y = ctl.outputs_of(rng.uniform(0, 20), x, u)
        vb = max(x[2], 0.0)
        assert 0.0 <= y[0] <= vb and 0.0 <= y[2] <= vb
        assert 0.0 <= y[1] <= ctl.params.omega_fan_max


def test_feedthrough_declared_exactly():
    ctl = Controller()
    x = np.array([0.1, 0.01, 12.0])
    u0 = np.array([1.0, 0.01, 0.068, 800.0, 12.0])
    y0 = ctl.outputs_of(5.0, x, u0)
    names = [s.name for s in Controller.inputs]
    for j, name in enumerate(names):
        u = u0.copy()
        u[j] += 0.003 if name in ("slip", "z") else 0.5
        changed = {s.name for s, a, b in zip(Controller.outputs, y0, ctl.outputs_of(5.0, x, u)) if a != b}
        declared = {o for o, deps in Controller.feedthrough.items() if name in deps}
        assert changed <= declared, (name, changed - declared)


# -- FMU -----------------------------------------------------------------------------------
fmu_path = build_module_fmu(FMU_NAME)


def test_fmu_validates_and_declares_dependencies(fmu_path):
    assert validate_fmu(str(fmu_path)) == []
    deps = output_dependencies(fmu_path)
    # the FMU holds the commands of the end of each step: no output depends on an input
    # (the component's feedthrough is the continuous law's, for the monolithic reference)
    assert set(deps) == {s.name for s in Controller.outputs}
    assert all(d == [] for d in deps.values()), deps


def _held_reference(times, u):
    """What the FMU outputs at t_k: the component's outputs at t_k evaluated with the inputs held over
    the step that ended there (u_k-1; at t_0 the default inputs, set when initialization ended)."""
    ctl = Controller()
    x = ctl.initial_state()
    out = np.empty((len(times), len(Controller.outputs)))
    prev = ctl.default_inputs()
    for k, t in enumerate(times):
        out[k] = ctl.outputs_of(t, x, prev)
        if k + 1 < len(times):
            x = ctl.advance(t, times[k + 1] - t, x, u[k])
            prev = u[k]
    return out


def test_fmu_holds_the_commands_of_the_end_of_each_step(fmu_path):
    """Setting inputs does not change the outputs; the next step's end does, with the inputs held
    over that step: the command computed from one step's inputs acts over the next step."""
    slave, vrs, _ = open_slave(fmu_path, "ctl_hold")
    try:
        ins = [vrs[s.name] for s in Controller.inputs]
        outs = [vrs[s.name] for s in Controller.outputs]
        u1 = [2.0, 0.01, 0.068, 900.0, 12.2]
        u2 = [1.0, 0.05, 0.080, 2500.0, 11.5]
        y0 = slave.getReal(outs)
        slave.setReal(ins, u2)
        assert slave.getReal(outs) == y0                   # held from the end of initialization
        slave.setReal(ins, u1)
        slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=5.0)
        y1 = slave.getReal(outs)
        slave.setReal(ins, u2)
        assert slave.getReal(outs) == y1                   # no direct feedthrough
        ctl = Controller()
        x = ctl.advance(0.0, 5.0, ctl.initial_state(), np.array(u1))
        np.testing.assert_allclose(y1, ctl.outputs_of(5.0, x, np.array(u1)), rtol=0, atol=1e-12)
        assert y1 != list(ctl.outputs_of(5.0, x, np.array(u2)))   # the feedthrough the FMU does not have
    finally:
        free(slave)


def test_fmu_equals_component_and_rollback_is_bit_identical(fmu_path):
    times = np.arange(0.0, 6.0, 0.01)
    u = np.column_stack([np.minimum(0.45 * times, 2.6), 0.01 + 0.02 * np.sin(times),
                         0.06 + 0.02 * np.sin(0.7 * times), 1500 + 500 * np.sin(times),
                         12.0 - 0.5 * np.sin(2 * times)])
    ref = _held_reference(times, u)
    slave, vrs, _ = open_slave(fmu_path, "ctl")
    try:
        first, again, third = replay_from_saved_state(slave, vrs, Controller, times, u, k_save=250)
    finally:
        free(slave)
    np.testing.assert_allclose(first, ref, rtol=0, atol=1e-12)
    assert np.array_equal(again, first)
    assert np.array_equal(third, first)


def test_sampled_loops_keep_their_margins_with_the_cosimulation_latency():
    """The design's sampling check (docs/control_design.py digital_check): the loops as the FMU runs
    them at the 10 ms step (the PI integrates the held error, the command of the end of the step is
    held: C(z) = kp z^-1 + ki T / (z - 1)) on the ZOH-discretised full models, with a measurement
    latency of 0 (Gauss-Seidel) to 2 steps (Jacobi: libcosim, ecos), keep their margins: the gains
    need no re-design for the sample delay."""
    d = _design()
    cp = ControllerParams()
    sd = d.speed_design(cp)
    chk = d.digital_check(cp, sd, d.slip_design(cp, sd), d.cushion_design(cp))
    assert set(chk) == {"speed", "cushion", "slip"}
    for lat in (0, 1, 2):
        sp, cu, sl = chk["speed"][lat], chk["cushion"][lat], chk["slip"][lat]
        assert max(sp["max_pole"], cu["max_pole"], sl["max_pole"]) < 1.0
        assert sp["pm"] > 75.0 and sp["gm"] > 7.5       # continuous design: PM 90.7 deg, GM inf
        assert cu["pm"] > 80.0 and cu["gm"] > 5.0       # continuous design: PM 87.2 deg, GM 6.9
        assert sl["gm"] > 2.5 and sl["max_pole"] < 0.8  # static loop gain 0.5
