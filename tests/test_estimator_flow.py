"""Estimator, sinkage_model 3: the plenum's flow balance as a sinkage-rate measurement.

The reference plant is the project's own Plenum component (fan lag, mass balance with
compressibility, skirt leakage) coupled at 1 ms to the vehicle's plate equation
``4 (k_s s + c_s s') = A_C p``, driven by a prescribed sinkage ``z(t)`` and a fan command
held over each 10 ms step; the estimator sees the exact pressure at 100 Hz (or the sensors'
noisy one), the command, and the ultrasonic only where stated.
"""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from heactv.components.estimator import Estimator, EstimatorParams
from heactv.components.plenum import Plenum, PlenumParams
from heactv.components.vehicle import VehicleParams

T = 0.01
H0 = 0.05  # the default system's plate height (scenario_parameters)
VP = VehicleParams(H0=H0)
#: the fan these checks were sized on (before issue 16: 4 kPa shut-off, 0.8 m3/s free delivery);
#: the estimator's copies below follow it.  The flow balance's equations do not depend on the fan
#: curve; the default fan (6.5 kPa, 1.2 m3/s) spins the pressure up ~2x faster, which moves the
#: transient checks' numbers, not the equations they check.
PP = PlenumParams(dp_max=4000.0, Q_max=0.8)
N_IN = len(Estimator.inputs)
IN = {s.name: i for i, s in enumerate(Estimator.inputs)}
OUT = Estimator.index("outputs")


def _truth(t, z, cmd, sub=10, pp=PP, s0=VP.s0):
    """Pressure, fan speed and plate compression at the grid ``t`` (plant: Plenum + plate springs).

    ``z`` is the prescribed sinkage at ``t`` (linear in between), ``cmd[k]`` the fan command over
    ``[t_k, t_k+1]``.
    """
    pl = Plenum(pp)
    x = pl.initial_state()
    s = s0
    P, W, S = [x[0]], [x[1]], [s]
    dt = T / sub
    for k in range(len(t) - 1):
        zr = (z[k + 1] - z[k]) / T
        for j in range(sub):
            tj = t[k] + j * dt
            zj = z[k] + zr * j * dt
            # plate: s' = (A_C p - 4 k_s s) / (4 c_s), explicit at 1 ms (time constant 50 ms)
            s_dot = (PP.A_C * x[0] - 4.0 * VP.k_s * s) / (4.0 * VP.c_s)
            gap, gap_rate = H0 - zj + s, s_dot - zr
            # rigid ground under the cushion (ground_k_p = 0): the estimator's cushion_soil = 0
            x = pl.advance(tj, dt, x, np.array([cmd[k], gap, gap_rate, 0.0, 0.0]))
            s += dt * s_dot
        P.append(x[0])
        W.append(x[1])
        S.append(s)
    return np.array(P), np.array(W), np.array(S)


def _inputs(t, z, p, cmd, z_valid, p_delay=0, cmd_delay=0, seed=3):
    """Estimator inputs: the ultrasonic (1 cm, seeded) where ``z_valid``, the pressure ``p_delay``
    rows old, the command ``cmd_delay`` rows old; no speed sensors."""
    rng = np.random.default_rng(seed)
    u = np.zeros((len(t), N_IN))
    u[:, IN["z_meas"]] = z + 0.01 * rng.standard_normal(len(t))
    u[:, IN["z_valid"]] = z_valid
    u[:, IN["p_cushion_meas"]] = p[np.maximum(np.arange(len(t)) - p_delay, 0)]
    u[:, IN["p_cushion_valid"]] = 1.0
    u[:, IN["fan_speed_cmd"]] = cmd[np.maximum(np.arange(len(t)) - cmd_delay, 0)]
    return u


def _params(**kw):
    # the plant above has rigid ground under the cushion and no plate contact: cushion_soil = 0
    base = dict(input_delay=0.0, rate_z=100.0, sinkage_model=3, vehicle_H0=H0, cushion_soil=0,
                plenum_dp_max=PP.dp_max, plenum_Q_max=PP.Q_max)
    return EstimatorParams(**{**base, **kw})


def _run(p, t, u):
    m = Estimator(p)
    x = m.initial_state()
    out = np.zeros((len(t), len(Estimator.outputs)))
    out[0] = m.outputs_of(t[0], x, u[0])
    for k in range(1, len(t)):
        x = m.update_discrete(t[k], x, u[k])
        out[k] = m.outputs_of(t[k], x, u[k])
    return out


def _scenario(t_end=8.0):
    """The fan spun up from rest (250 rad/s from 0.2 s, 280 from 4 s), the sinkage held at 65 mm."""
    t = np.arange(0.0, t_end + T / 2, T)
    cmd = np.where(t < 0.2, 0.0, np.where(t < 4.0, 250.0, 280.0))
    z = np.full(len(t), 0.065)
    # 0.33 ms sub-steps: the issue-16 fan (6.5 kPa shut-off) spins the pressure up faster, and the
    # truth's explicit plate integration must stay well inside the plate model's 2 um check
    p, w, s = _truth(t, z, cmd, sub=30)
    return t, z, cmd, p, w, s


OMEGA = 250.0


def _steady_start(z0=0.075):
    """Plenum pressure and plate compression in equilibrium at fan speed OMEGA and sinkage z0."""
    from heactv.components.plenum import leak_gap, steady_state_pressure
    s = 0.0
    for _ in range(200):
        p = steady_state_pressure(OMEGA, leak_gap(H0 - z0 + s, PP), PP)
        s = PP.A_C * p / (4.0 * VP.k_s)
    return p, s


def _step_scenario(t_end=8.0):
    """In equilibrium at OMEGA from the start (constant pressure at rest), then a 40 mm sinkage step in
    0.4 s at 5 s (a soft patch); the fan command held.  At 75 mm the plate sits on the ground (gap
    -11 mm): the skirt seals to h_c and the leakage does not depend on the sinkage."""
    t = np.arange(0.0, t_end + T / 2, T)
    cmd = np.full(len(t), OMEGA)
    z = 0.075 + 0.040 * np.clip((t - 5.0) / 0.4, 0.0, 1.0)
    p0, s0 = _steady_start()
    p, w, s = _truth(t, z, cmd, pp=PlenumParams(dp_max=PP.dp_max, Q_max=PP.Q_max, p0=p0, omega_fan0=OMEGA), s0=s0)
    return t, z, cmd, p, w, s


def _step_params(**kw):
    # the filter starts from the true sinkage (prior z0 = 75 mm, 2 mm std): these tests are about the
    # flow balance, not the initialisation (a first ultrasonic sample 2.5 sigma off, with the plate near
    # the kink of the leak gap, is in docs/estimation.md, "Known limits")
    p0, s0 = _steady_start()
    return _params(**{"plenum_omega_fan0": OMEGA, "vehicle_s0": s0, "z_init": 0, "z0": 0.075, "std_z0": 0.002,
                      **kw})


@pytest.fixture(scope="module")
def scenario():
    return _scenario()


@pytest.fixture(scope="module")
def step():
    return _step_scenario()


@pytest.mark.parametrize("lag", [1, 2])
def test_fan_and_plate_models_reproduce_the_plant(scenario, lag):
    # lag 1 (Gauss-Seidel): at instant k the pressure of t_k and the command that drives [t_k, t_k+1];
    # lag 2 (Jacobi): the pressure of t_k-2 and the command that drove [t_k-1, t_k].  The models then
    # describe the plant at the time of the newest pressure sample, t_k-(2 (lag - 1))
    t, z, cmd, p, w, s = scenario
    sh = 2 * (lag - 1)
    u = _inputs(t, z, p, cmd, z_valid=1.0, p_delay=sh, cmd_delay=lag - 1)
    y = _run(_params(fan_cmd_lag=lag), t, u)
    n = len(t) - sh
    np.testing.assert_allclose(y[sh + 1:, OUT["fan_speed_model"]], w[1:n], rtol=0, atol=1e-9,
                               err_msg=f"fan model = the plenum's fan lag (fan_cmd_lag={lag})")
    # the plate model is exact for a pressure linear over each period; the plant integrates at 0.33 ms;
    # where the plate lifts off the ground (t ~ 1 s) the pressure's slope changes inside a period: 2.1 um
    np.testing.assert_allclose(y[sh + 1:, OUT["plate_s_model"]], s[1:n], rtol=0, atol=3e-6,
                               err_msg=f"plate compression (fan_cmd_lag={lag})")


def test_flow_measurement_is_unbiased_at_rest(step):
    # exact pressures, exact command, sinkage at rest: the flow balance's innovation is model error
    # only, so the bias estimate stays within 1 mm/s and the flow NIS is far below 1
    t, z, cmd, p, w, s = step
    y = _run(_step_params(), t, _inputs(t, z, p, cmd, z_valid=1.0))
    rest = (t > 0.5) & (t < 5.0)
    bias = np.max(np.abs(y[rest, OUT["flow_bias_hat"]]))
    assert bias < 1e-3, bias
    assert np.mean(y[rest, OUT["nis_flow"]]) < 0.05, np.mean(y[rest, OUT["nis_flow"]])


def test_flow_balance_follows_a_step_without_the_ultrasonic(step):
    # the ultrasonic is lost at 4.5 s, before the 40 mm step at 5-5.4 s: the flow balance integrates the
    # sinkage rate (model 3), the pressure input alone (model 2) cannot see the step
    t, z, cmd, p, w, s = step
    u = _inputs(t, z, p, cmd, z_valid=(t < 4.5).astype(float))
    err = {}
    for sm in (2, 3):
        y = _run(_step_params(sinkage_model=sm), t, u)
        after = (t > 5.5) & (t < 6.5)
        err[sm] = float(np.max(np.abs(y[after, OUT["z_hat"]] - z[after])))
    assert err[3] < 0.004, err  # within 4 mm after a 40 mm step, 1-2 s without the ultrasonic
    assert err[2] > 0.02, err


def _gaussian_moments(f, mean, var):
    """E f, Cov(z, f), Var f for z ~ N(mean, var) by adaptive quadrature (scipy), independent of the
    component's Gauss-Hermite nodes."""
    from scipy.integrate import quad
    sd = math.sqrt(var)

    def pdf(zz):
        return math.exp(-0.5 * ((zz - mean) / sd) ** 2) / (sd * math.sqrt(2 * math.pi))
    lo, hi = mean - 9 * sd, mean + 9 * sd
    Ef = quad(lambda zz: f(zz) * pdf(zz), lo, hi, limit=200, epsabs=1e-14)[0]
    C = quad(lambda zz: (zz - mean) * (f(zz) - Ef) * pdf(zz), lo, hi, limit=200, epsabs=1e-16)[0]
    V = quad(lambda zz: (f(zz) - Ef) ** 2 * pdf(zz), lo, hi, limit=200, epsabs=1e-16)[0]
    return Ef, C, V


@pytest.mark.parametrize("flow_update", [0, 1], ids=["ekf", "gauss_hermite"])
def test_flow_update_equals_its_equations(step, flow_update):
    # one flow update by hand on the component's own IMM: the measurement, the update of each model
    # (linearised, or with the leakage's moments over the sinkage distribution) and the likelihood
    # re-weighting (docs/estimation.md, "Sinkage model 3"), right after the sinkage step
    from heactv.components.estimator import _BIAS, _CMD_1, _FAN, _K_EST, _P_PREV, _PLATE
    from heactv.components.plenum import fan_flow, leak_gap, leakage_flow
    t, z, cmd, p, w, s = step
    u = _inputs(t, z, p, cmd, z_valid=1.0)
    par = _step_params(flow_update=flow_update)
    m = Estimator(par)
    x = m.initial_state()
    k_stop = 510  # inside the step
    for k in range(1, k_stop):
        x = m.update_discrete(t[k], x, u[k])
    assert int(x[_K_EST]) == k_stop - 1
    filters = [(kf.x.copy(), kf.P.copy()) for kf in m.imm.filters]
    mu = m.imm.mu.copy()
    zc = float(m.imm.x[0, 0])
    c, omega, sp, p0, p1, b = (float(x[_CMD_1]), float(x[_FAN]), float(x[_PLATE]), float(x[_P_PREV]),
                               float(u[k_stop, IN["p_cushion_meas"]]), float(x[_BIAS]))
    # expected: m = (s1 - s0)/T - [Q_fan(p_bar, omega_mid) - V/(n T) ln((p1 + pa)/(p0 + pa))] / A_C - b
    w_mid = c + (omega - c) * math.exp(-0.5 * T / PP.tau_fan)
    pb = 0.5 * (p0 + p1)
    # the plate over the period, exact for p linear in it: s1 = q1 + (s0 - q0) e^{-a T} - (q1 - q0)(1 - e^{-a T})/(a T)
    a = VP.k_s / VP.c_s
    q0, q1 = PP.A_C * p0 / (4 * VP.k_s), PP.A_C * p1 / (4 * VP.k_s)
    s1 = q1 + (sp - q0) * math.exp(-a * T) - (q1 - q0) * (1 - math.exp(-a * T)) / (a * T)
    s_dot = (s1 - sp) / T
    V = PP.A_C * (PP.h_i + max(H0 - zc + sp, 0.0))
    meas = s_dot - (fan_flow(pb, w_mid, PP) - V / PP.n_poly * math.log((p1 + PP.p_atm) / (p0 + PP.p_atm)) / T) \
        / PP.A_C - b

    def f(zz):
        # the leakage's share of the sinkage rate: f(z) = Q_leak(p_bar, h(H0 - z + s)) / A_C
        return leakage_flow(pb, leak_gap(H0 - zz + sp, PP), PP) / PP.A_C
    xs, lik = [], []
    for (xj, Pj) in filters:
        g = H0 - xj[0, 0] + sp
        dh = 0.5 * (1 + g / math.sqrt(g * g + PP.gap_smooth ** 2))
        R = par.sigma_flow ** 2 + (par.sigma_flow_gap * dh) ** 2
        if flow_update == 0:
            # h(x) = z_dot - f(z): H = [-f'(z), 1], f' by central differences; S = H P H' + R; K = P H'/S
            d = 1e-7
            H = np.array([-(f(xj[0, 0] + d) - f(xj[0, 0] - d)) / (2 * d), 1.0])
            Ef, S, Pxy = f(xj[0, 0]), H @ Pj @ H + R, Pj @ H
        else:
            Ef, C, Vf = _gaussian_moments(f, xj[0, 0], Pj[0, 0])
            Cd = Pj[0, 1] / Pj[0, 0] * C
            S = Pj[1, 1] + Vf - 2 * Cd + R
            Pxy = np.array([Pj[0, 1] - C, Pj[1, 1] - Cd])
        y = meas - (xj[1, 0] - Ef)
        K = Pxy / S
        xs.append((xj[:, 0] + K * y, Pj - S * np.outer(K, K)))
        lik.append(math.exp(-0.5 * y * y / S) / math.sqrt(2 * math.pi * S))
    mu_ref = mu * np.array(lik) / np.sum(mu * np.array(lik))
    # run only the flow part of instant k_stop on a copy of the state
    xx = x.copy()
    m._flow_balance(k_stop, k_stop - 1, xx, u[k_stop])
    # EKF: the same equations (f' by differences: 1e-7 relative); Gauss-Hermite: 9 nodes against adaptive quadrature
    tol = 1e-6 if flow_update == 0 else 2e-3
    for j, kf in enumerate(m.imm.filters):
        dx = xs[j][0] - filters[j][0][:, 0]
        np.testing.assert_allclose(kf.x[:, 0] - filters[j][0][:, 0], dx, rtol=tol, atol=1e-12,
                                   err_msg=f"update of x, model {j} (flow_update={flow_update})")
        np.testing.assert_allclose(kf.P, xs[j][1], rtol=tol, atol=tol * np.max(np.abs(filters[j][1])),
                                   err_msg=f"P of model {j} (flow_update={flow_update})")
    np.testing.assert_allclose(m.imm.mu, mu_ref, rtol=tol, err_msg="mode probabilities")
    assert np.max(np.abs(xs[0][0] - filters[0][0][:, 0])) > 1e-6  # the update did move the sinkage
    # and the fan model advanced over the period with the held command
    np.testing.assert_allclose(xx[_FAN], c + (omega - c) * math.exp(-T / PP.tau_fan), rtol=1e-14)


def test_noisy_pressure_beats_model_2_at_a_step(step):
    # the sensors' pressure noise (10 Pa) and the ultrasonic at 20 Hz as in the default system: the flow
    # balance cuts the error at the step
    from heactv.components.sensors import SensorParams, Sensors
    from heactv.components._subsystem import simulate
    t, z, cmd, p, w, s = step
    S = Sensors(SensorParams(seed=4))
    U = np.zeros((len(t), len(Sensors.inputs)))
    si = {sg.name: i for i, sg in enumerate(Sensors.inputs)}
    U[:, si["z"]] = z
    U[:, si["p_cushion"]] = p
    Y = simulate(S, t, U)
    o = Sensors.index("outputs")
    u = np.zeros((len(t), N_IN))
    for n in ("z", "p_cushion"):
        u[:, IN[f"{n}_meas"]] = Y[:, o[f"{n}_meas"]]
        u[:, IN[f"{n}_valid"]] = Y[:, o[f"{n}_valid"]]
    u[:, IN["fan_speed_cmd"]] = cmd
    edge = (t >= 4.9) & (t < 5.9)
    rms = {}
    for sm in (2, 3):
        y = _run(_step_params(sinkage_model=sm, rate_z=20.0), t, u)
        rms[sm] = float(np.sqrt(np.mean((y[edge, OUT["z_hat"]] - z[edge]) ** 2)))
    assert rms[3] < 0.5 * rms[2], rms


@pytest.mark.parametrize("filter_type", [0, 1])
def test_rollback_is_exact_with_the_flow_balance(step, filter_type):
    t, z, cmd, p, w, s = step
    u = _inputs(t, z, p, cmd, z_valid=(t % 1.0 < 0.5).astype(float))
    m = Estimator(_step_params(filter_type=filter_type))
    x = m.initial_state()
    for k in range(480):
        x = m.advance(t[k], T, x, u[k])
    saved = (x.copy(), copy.deepcopy(m.get_extra_state()))
    runs = []
    for _ in range(2):
        m.set_extra_state(copy.deepcopy(saved[1]))
        xx = saved[0].copy()
        out = []
        for k in range(480, 600):
            xx = m.advance(t[k], T, xx, u[k])
            out.append(m.outputs_of(t[k + 1], xx, u[k]))
        runs.append(np.array(out))
    assert np.array_equal(runs[0], runs[1])
    assert np.ptp(runs[0][:, OUT["mu_manoeuvre"]]) > 0.3  # the step is after the save point


def test_flow_parameters_validated():
    from heactv.components.errors import ParameterError
    for bad in ({"sigma_flow": 0.0}, {"sigma_flow_gap": -0.01}, {"tau_flow_bias": -1.0}, {"fan_cmd_lag": 3},
                {"flow_bias_mu_min": 1.5}, {"plenum_Q_max": 0.0}, {"plenum_n_poly": 0.9}, {"vehicle_k_s": 0.0}):
        with pytest.raises(ParameterError) as e:
            EstimatorParams(**bad)
        assert next(iter(bad)) in str(e.value)


def test_estimator_area_is_its_own():
    # the estimator's cushion area may differ from the plant's (a sensitivity study): its plenum copy is
    # built consistent with it instead of failing the plenum's own plate-dimension check
    m = Estimator(EstimatorParams(A_C=1.1 * PP.A_C, sinkage_model=3))
    assert m.plenum.A_C == pytest.approx(1.1 * PP.A_C)


def test_plant_copies_follow_the_plant():
    # every copy of a plant parameter (W, A_C, track_*, plenum_*, vehicle_*) has the plant's default, unit and
    # range (_plant_copy), and the default system fills them from the plant it builds (H0 = 0.05 m there)
    from heactv.components.estimator import plant_copies
    from heactv.components.terrain import TerrainParams
    from heactv.system.vehicle.scenario import load_balance_parameters
    ep = EstimatorParams()
    lb = load_balance_parameters()
    copies = plant_copies()
    assert {"W", "A_C", "track_B", "track_theta", "plenum_Q_max", "vehicle_H0"} <= set(copies)
    assert {n for n in EstimatorParams.__dataclass_fields__ if n.startswith(("plenum_", "vehicle_"))} <= set(copies)
    info = {cls: {i.name: i for i in cls.info()}
            for cls in (EstimatorParams, PlenumParams, VehicleParams, TerrainParams)}
    for name, (cls, orig) in copies.items():
        assert getattr(ep, name) == getattr(cls(), orig), name
        assert info[EstimatorParams][name].unit == info[cls][orig].unit, name
        assert info[EstimatorParams][name].valid == info[cls][orig].valid, name
        assert lb[name] == (H0 if name == "vehicle_H0" else getattr(cls(), orig)), name


def test_quadrature_is_less_overconfident_near_the_kink(step):
    # the first ultrasonic sample (seed 3) is 25 mm low, which puts the plate's estimated gap on the leak
    # gap's kink: the linearised update claims a sinkage to a fraction of a mm while it is ~10 mm off;
    # the Gauss-Hermite moments see the kink (docs/estimation.md, "Sinkage model 3" and "Known limits")
    t, z, cmd, p, w, s = step
    u = _inputs(t, z, p, cmd, z_valid=1.0)
    k = 10  # 0.1 s
    got = {}
    for fu in (0, 1):
        y = _run(_step_params(flow_update=fu, z_init=1), t, u)
        got[fu] = (abs(y[k, OUT["z_hat"]] - z[k]), y[k, OUT["z_std"]])
    (e0, sd0), (e1, sd1) = got[0], got[1]
    assert e0 > 0.008 and sd0 < 0.0005, got  # EKF: 9.9 mm off, std 0.32 mm
    assert sd1 > 2.5 * sd0 and e1 < e0, got  # quadrature: 7.7 mm off, std 0.95 mm (still overconfident)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_fan_model_in_the_default_system(algorithm):
    # the co-simulation itself: the estimator's fan model against the plenum FMU's fan speed, with the
    # fan_cmd_lag the default system gives the algorithm (the model describes the plant at the time of the
    # newest pressure sample: the same row under Gauss-Seidel, two rows earlier under Jacobi).  Under
    # Gauss-Seidel the command arrives before the master refreshes the controller with the new z_hat, so
    # the model is off by the controller's feedthrough (docs/estimation.md, "Sinkage model 3")
    from heactv.system.engine.run import run
    from heactv.system.vehicle.scenario import SCENARIO, default_system
    system = default_system(scenario={**SCENARIO, "distance_m": 4.0}, algorithm=algorithm)
    system.set("estimator.sinkage_model", 3)  # the flow balance (no longer the default system's model)
    res = run(system)
    assert res.status in ("completed", "stopped"), res.reason
    t = np.asarray(res.column("time"))
    model = np.asarray(res.column("estimator.fan_speed_model"))
    plant = np.asarray(res.column("plenum.fan_speed"))
    sh = 0 if algorithm == "gauss-seidel" else 2
    err = np.abs(model[sh:] - plant[:len(plant) - sh])[t[sh:] > 0.5]
    assert np.ptp(plant) > 100.0  # the fan spins up in these 4 m
    assert np.max(err) < (1.5 if algorithm == "gauss-seidel" else 1e-6), np.max(err)
