"""Estimator: steady-state gain = control.dlqe, outage behaviour, consistency, the sinkage IMM
against an independent implementation of its equations, exact rollback, FMU."""
from __future__ import annotations

import copy
import math

import control
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from heactv.components._subsystem import simulate
from heactv.components.errors import ParameterError
from heactv.components.estimator import IB, IV, IZ, IZD, MANOEUVRE, QUIET, Estimator, EstimatorParams
from heactv.components.sensors import SensorParams, Sensors

from _fmi import build_module_fmu, free, open_slave, replay_from_saved_state

FMU_NAME = "estimator"
R_SPROCKET = 0.1


def _col(name):
    return Estimator.index("outputs")[name]


def _scenario(t, seed=1, z=0.065, p_cushion=1500.0, **sensor_params):
    """Truth (ramp to 2.78 m/s at 0.5 m/s2, 2 % slip, 65 mm sinkage or the series ``z``, cushion
    pressure ``p_cushion``) -> sensors -> estimator inputs."""
    v = np.minimum(0.5 * t, 2.78)
    a = np.where(0.5 * t < 2.78, 0.5, 0.0)
    slip = 0.02
    S = Sensors(SensorParams(seed=seed, **sensor_params))
    U = np.zeros((len(t), 7))
    U[:, 0] = v / (R_SPROCKET * (1 - slip))
    U[:, 1] = v
    U[:, 2] = a
    U[:, 3] = z
    U[:, 4] = p_cushion
    U[:, 5] = 12.0
    Y = simulate(S, t, U)
    o = Sensors.index("outputs")
    ui = np.column_stack([Y[:, o[n]] for n in (
        "omega_sprocket_meas", "omega_sprocket_valid", "v_meas", "v_valid",
        "a_x_meas", "a_x_valid", "z_meas", "z_valid", "p_cushion_meas", "p_cushion_valid")])
    return ui, Y[:, o["a_x_bias"]], v


class _EqualModels(Estimator):
    """The IMM with both models equal to the single sinkage model (white-noise acceleration, q_z)."""

    def _sinkage_models(self):
        _, F, Q, _, _ = self._matrices()
        idx = np.ix_([IZ, IZD], [IZ, IZD])
        return [(F[idx].copy(), Q[idx].copy()), (F[idx].copy(), Q[idx].copy())]


@pytest.mark.parametrize("imm", [False, True], ids=["kf", "imm_equal_models"])
@pytest.mark.parametrize("filter_type", [0, 1])
def test_linear_case_gain_equals_dlqe(filter_type, imm):
    # encoder invalid: the filter is linear (v, b with GNSS; z, z_dot with the ultrasonic).  The
    # single sinkage model in the EKF/UKF, or the IMM with both models equal to it (same gain)
    p = EstimatorParams(filter_type=filter_type, rate_v=100.0, rate_z=100.0, sinkage_model=int(imm))
    m = _EqualModels(p) if imm else Estimator(p)
    t = np.arange(0.0, 30.0, 0.01)
    u = np.zeros((len(t), 10))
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
    np.testing.assert_allclose(A @ K, L, rtol=1e-6, atol=1e-9 * np.abs(L).max(),
                               err_msg="predictor gain A K vs control.dlqe")
    np.testing.assert_allclose(K, P @ C.T @ np.linalg.inv(C @ P @ C.T + RN), rtol=1e-6,
                               atol=1e-9 * np.abs(K).max(), err_msg="filter gain vs the dlqe covariance")


# -- the sinkage IMM ---------------------------------------------------------------------------
def _imm_params(**kw):
    # the ultrasonic at 20 Hz (instants with and without a sample), delivered within the step
    return EstimatorParams(**{"input_delay": 0.0, "v_min_encoder": 0.3, **kw})


def _z_step(t, t_step=10.0, z_low=0.065, z_high=0.105, rise=0.3):
    """Sinkage at rest, then a ramp of ``rise`` seconds to the higher level (a soft patch)."""
    return z_low + (z_high - z_low) * np.clip((t - t_step) / rise, 0.0, 1.0)


def _ref_increment(p, z, p_m, dp):
    """dz = -A_C dp G/((W - A_C p) G') with G from the terrain's own functions, G' by central differences."""
    from heactv.components.terrain import hydraulic_diameter, pressure, track_area
    D_h = hydraulic_diameter(p.track_B, p.track_L_YZ)

    def G(zz):
        return float(track_area(zz, p.track_B, p.track_L_YZ, p.track_theta, p.track_R_rs)
                     * pressure(max(zz, 0.0), p.soil_k_p, p.soil_m_m, D_h))
    h = 1e-7
    dG = (G(z + h) - G(z - h)) / (2 * h)
    return -p.A_C * dp * G(z) / ((p.W - p.A_C * p_m) * dG)


def _reference_imm(p, t, z_m, z_valid, p_m=None):
    """The IMM of docs/estimation.md written out in numpy, independent of filterpy.

    Instants ``k = 0, 1, ...`` at ``t_k = k T`` (the component's grid); the ultrasonic sample
    index at ``t_k`` is ``floor(t_k / T_z)``; the input row of instant k is the row of time t_k.
    Returns per instant (z, std z, mu_manoeuvre, nis_z of the last update).
    """
    T, Tz, R = 1.0 / p.rate, 1.0 / p.rate_z, p.sigma_z ** 2
    F = [np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([[1.0, T], [0.0, 1.0]])]
    Q = [np.array([[p.q_z_quiet * T, 0.0], [0.0, 0.0]]),
         p.q_z_manoeuvre * np.array([[T ** 3 / 3, T ** 2 / 2], [T ** 2 / 2, T]])]
    M = np.array([[p.p_stay_quiet, 1 - p.p_stay_quiet], [1 - p.p_stay_manoeuvre, p.p_stay_manoeuvre]])
    H = np.array([1.0, 0.0])
    mu = np.array([1 - p.mu_manoeuvre0, p.mu_manoeuvre0])
    x = [np.array([p.z0, 0.0]) for _ in range(2)]
    P = [np.diag([p.std_z0 ** 2, p.std_z_dot0 ** 2]) for _ in range(2)]
    initialised, k_z, nis, out = p.z_init == 0, -1, 0.0, []
    xc_last, p_last = np.array([p.z0, 0.0]), None
    for k in range(len(t)):
        c = mu.copy()
        # sinkage_model 2: the quiet model's input, from the pressure change and the last combined z
        dz = 0.0
        if p.sinkage_model == 2:
            if p_last is not None and initialised:
                dz = _ref_increment(p, xc_last[0], p_m[k], p_m[k] - p_last)
            p_last = p_m[k]
        if k > 0:
            # c_j = sum_i M_ij mu_i;  mixing w_ij = M_ij mu_i / c_j;  then each model's prediction
            c = M.T @ mu
            w = M * mu[:, None] / c[None, :]
            x0 = [sum(w[i, j] * x[i] for i in range(2)) for j in range(2)]
            P0 = [sum(w[i, j] * (P[i] + np.outer(x[i] - x0[j], x[i] - x0[j])) for i in range(2)) for j in range(2)]
            x = [F[j] @ x0[j] + (np.array([dz, 0.0]) if j == 0 else 0.0) for j in range(2)]
            P = [F[j] @ P0[j] @ F[j].T + Q[j] for j in range(2)]
        mu = c  # without a sample: every likelihood 1
        kz = int(np.floor(k * T / Tz + 1e-9))
        if kz > k_z:
            k_z = kz
            if z_valid[k] > 0.5 and not initialised:
                x = [np.array([z_m[k], 0.0]) for _ in range(2)]
                P = [np.diag([R, p.std_z_dot0 ** 2]) for _ in range(2)]
                initialised = True
            elif z_valid[k] > 0.5:
                zbar = c @ [xj[0] for xj in x]
                S_mix = c @ [Pj[0, 0] + (xj[0] - zbar) ** 2 for xj, Pj in zip(x, P)] + R
                nis = (z_m[k] - zbar) ** 2 / S_mix
                lik = np.zeros(2)
                for j in range(2):
                    y = z_m[k] - H @ x[j]
                    S = H @ P[j] @ H + R
                    K = P[j] @ H / S
                    x[j] = x[j] + K * y
                    IKH = np.eye(2) - np.outer(K, H)
                    P[j] = IKH @ P[j] @ IKH.T + R * np.outer(K, K)
                    lik[j] = np.exp(-0.5 * y * y / S) / np.sqrt(2 * np.pi * S)
                mu = c * lik / np.sum(c * lik)
        xc = sum(mu[j] * x[j] for j in range(2))
        Pc = sum(mu[j] * (P[j] + np.outer(x[j] - xc, x[j] - xc)) for j in range(2))
        xc_last = xc
        out.append((xc[0], np.sqrt(Pc[0, 0]), mu[1], nis))
    return np.array(out)


@pytest.mark.parametrize("sinkage_model", [1, 2])
@pytest.mark.parametrize("z_init", [0, 1])
def test_imm_equals_its_equations(z_init, sinkage_model):
    # the component's IMM (filterpy IMMEstimator inside the EKF) against the numpy reference; with
    # sinkage_model 2 the cushion pressure rises with the sinkage step (the controller's response)
    T = 0.01
    t = np.arange(0.0, 14.0, T)
    ui, _, _ = _scenario(t, seed=11, z=_z_step(t), z_dropout_start=3.0, z_dropout_end=3.5,
                         p_cushion=1500.0 + 20000.0 * (_z_step(t) - 0.065))
    p = _imm_params(z_init=z_init, sinkage_model=sinkage_model)
    m = Estimator(p)
    x = m.initial_state()
    got = []
    for k in range(len(t)):
        # one update per instant at t_k (the component's grid), the inputs of row k
        x = m.update_discrete(t[k], x, ui[k])
        y = m.outputs_of(t[k], x, ui[k])
        got.append((y[_col("z_hat")], y[_col("z_std")], y[_col("mu_manoeuvre")], y[_col("nis_z")]))
    got = np.array(got)
    ref = _reference_imm(p, t, ui[:, 6], ui[:, 7], ui[:, 8])
    for j, name in enumerate(("z_hat", "z_std", "mu_manoeuvre", "nis_z")):
        np.testing.assert_allclose(got[:, j], ref[:, j], rtol=1e-9, atol=1e-12,
                                   err_msg=f"{name}: component vs the IMM equations (z_init={z_init}, "
                                           f"sinkage_model={sinkage_model})")


@pytest.mark.parametrize("z_init", [0, 1])
def test_imm_with_equal_models_equals_the_single_kf(z_init):
    # both models equal: mixing and combination change nothing, the IMM is the plain KF
    t = np.arange(0.0, 12.0, 0.01)
    ui, _, _ = _scenario(t, seed=12, z=_z_step(t))
    kf = simulate(Estimator(_imm_params(sinkage_model=0, z_init=z_init)), t, ui)
    imm = simulate(_EqualModels(_imm_params(sinkage_model=1, z_init=z_init)), t, ui)
    n = _col("nis_z") + 1  # every output but the mode probability
    np.testing.assert_allclose(imm[:, :n], kf[:, :n], rtol=0, atol=1e-12,
                               err_msg="IMM of two equal models vs the single-model filter")
    assert np.all(kf[:, _col("mu_manoeuvre")] == 0.0)


def test_z_initialised_from_the_first_sample():
    t = np.arange(0.0, 0.3, 0.01)
    ui, _, _ = _scenario(t, seed=13)
    for sinkage_model in (0, 1):
        # simulate() holds row k over [t_k, t_k+1]: a sample is taken as arrived one step late
        p = _imm_params(sinkage_model=sinkage_model, input_delay=0.01)
        y = simulate(Estimator(p), t, ui)
        z_hat = y[:, _col("z_hat")]
        r = int(np.argmax(z_hat != p.z0))  # the first row after the step that used a sample
        assert 0 < r < len(t) - 1 and np.all(ui[r - 1:, 7] > 0.5)
        np.testing.assert_allclose(z_hat[r], ui[r - 1, 6], rtol=1e-12, atol=0,
                                   err_msg=f"z = z_m (sinkage_model={sinkage_model})")
        np.testing.assert_allclose(y[r, _col("z_std")], p.sigma_z, rtol=1e-9, atol=0,
                                   err_msg=f"std z = sigma_z (sinkage_model={sinkage_model})")
        np.testing.assert_allclose(y[r, _col("z_dot_hat")], 0.0, rtol=0, atol=1e-15,
                                   err_msg=f"z_dot = 0 (sinkage_model={sinkage_model})")


def test_mode_probability_rises_at_a_step_in_z():
    t = np.arange(0.0, 20.0, 0.01)
    z = _z_step(t, t_step=10.0)
    ui, _, _ = _scenario(t, seed=14, z=z)
    # the IMM mechanism with sinkage_model 1's own tuned values (docs/estimation.md, Tuning); the default
    # sinkage_model 2 waits longer for a step the cushion pressure does not explain (p_stay_quiet 0.9995)
    imm1 = {"sinkage_model": 1, "q_z_quiet": 3e-6, "p_stay_quiet": 0.998, "p_stay_manoeuvre": 0.95}
    y = simulate(Estimator(_imm_params(**imm1)), t, ui)
    mu = y[:, _col("mu_manoeuvre")]
    before, step, after = (t >= 5) & (t < 10), (t >= 10) & (t < 10.6), (t >= 13) & (t < 20)
    assert mu[before].mean() < 0.1, f"quiet before the step: mean P(manoeuvre) {mu[before].mean():.3f}"
    assert mu[step].max() > 0.5, f"step detected: max P(manoeuvre) {mu[step].max():.3f}"
    assert mu[after].mean() < 0.1, f"quiet again: mean P(manoeuvre) {mu[after].mean():.3f}"
    # the IMM follows the step better than the quiet model alone and is quieter at rest than the
    # manoeuvre model alone (each as a single model with the same intensity)
    p = _imm_params(**imm1)
    quiet = simulate(Estimator(_imm_params(**{**imm1, "p_stay_quiet": 1 - 1e-12, "p_stay_manoeuvre": 1e-12,
                                              "mu_manoeuvre0": 1e-12})), t, ui)
    e_imm = y[:, _col("z_hat")] - z
    e_quiet = quiet[:, _col("z_hat")] - z
    win = (t >= 10) & (t < 12)

    def rms(e, s):
        return float(np.sqrt(np.mean(e[s] ** 2)))
    assert rms(e_imm, win) < 0.5 * rms(e_quiet, win), (rms(e_imm, win), rms(e_quiet, win))
    man = simulate(Estimator(_imm_params(sinkage_model=0, q_z=p.q_z_manoeuvre)), t, ui)
    e_man = man[:, _col("z_hat")] - z
    assert rms(e_imm, before) < 0.5 * rms(e_man, before), (rms(e_imm, before), rms(e_man, before))


def test_imm_parameters_validated():
    for bad in ({"p_stay_quiet": 1.0}, {"p_stay_manoeuvre": 0.0}, {"mu_manoeuvre0": 0.0},
                {"q_z_quiet": 0.0}, {"q_z_manoeuvre": -1.0}, {"sinkage_model": 4}, {"z_init": 3},
                {"W": 0.0}, {"A_C": -1.0}, {"track_B": 0.0}, {"track_theta": 90.0}, {"soil_k_p": 0.0},
                {"soil_m_m": -1.0}):
        with pytest.raises(ParameterError):
            EstimatorParams(**bad)


# -- the cushion-pressure input (sinkage_model 2) ---------------------------------------------------
def test_track_load_shape_against_the_terrain():
    from heactv.components.estimator import track_load_shape
    from heactv.components.terrain import TerrainParams, hydraulic_diameter, pressure, track_area
    p, tp = EstimatorParams(), TerrainParams()
    D_h = hydraulic_diameter(tp.B, tp.L_YZ)
    for z in (0.0, 0.03, 0.0633, 0.088, 0.12):
        G, dG = track_load_shape(z, p)
        # G = A_t(z) p(z): the terrain's own functions (its F_support at rest)
        G_ref = float(track_area(z, tp.B, tp.L_YZ, tp.theta, tp.R_rs) * pressure(z, tp.soil.k_p, tp.soil.m_m, D_h))
        np.testing.assert_allclose(G, G_ref, rtol=1e-13, atol=1e-12, err_msg=f"G at z={z}")
        # G' by central differences of the terrain's functions (one-sided at 0)
        h = 1e-6
        zz = max(z, h)
        num = (track_area(zz + h, tp.B, tp.L_YZ, tp.theta, tp.R_rs) * pressure(zz + h, tp.soil.k_p, tp.soil.m_m, D_h)
               - track_area(zz - h, tp.B, tp.L_YZ, tp.theta, tp.R_rs)
               * pressure(zz - h, tp.soil.k_p, tp.soil.m_m, D_h)) / (2 * h)
        if z > 0:
            np.testing.assert_allclose(dG, num, rtol=1e-7, err_msg=f"G' vs finite differences at z={z}")
        else:
            A0 = float(track_area(0.0, tp.B, tp.L_YZ, tp.theta, tp.R_rs))
            np.testing.assert_allclose(dG, A0 * tp.soil.k_p, rtol=1e-13, err_msg="G'(0) = A_t(0) k_p")


@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_pressure_increment_is_the_static_sinkage_change(scale):
    # the increment against the exact static sinkage under W - A_C p (terrain.static_track_sinkage, brentq)
    # on the base soil and on the soft patch (k_p, m_m halved): the unknown stiffness scale cancels
    from heactv.components.estimator import pressure_sinkage_increment
    from heactv.components.terrain import static_track_sinkage
    p = EstimatorParams()
    for p1 in (1000.0, 1900.0, 3000.0):
        dp = 2.0
        z_of = [static_track_sinkage(p.W - p.A_C * pc, k_p=scale * p.soil_k_p, m_m=scale * p.soil_m_m)
                for pc in (p1 - dp / 2, p1, p1 + dp / 2)]
        got = pressure_sinkage_increment(z_of[1], p1, dp, p)
        np.testing.assert_allclose(got, z_of[2] - z_of[0], rtol=1e-6,
                                   err_msg=f"dz for dp={dp} Pa at p={p1} Pa, soil scale {scale}")
        assert got < 0.0  # more lift, less sinkage


def test_pressure_input_follows_a_load_change():
    # sinkage at rest that follows the cushion pressure quasi-statically (the soft soil, scale 0.5, which the
    # filter does not know): the pressure input tracks it better than the IMM without it
    from heactv.components.terrain import static_track_sinkage
    p = EstimatorParams()
    t = np.arange(0.0, 20.0, 0.01)
    pc = 1500.0 + 800.0 * np.clip((t - 8.0) / 4.0, 0.0, 1.0)
    z_table = {v: static_track_sinkage(p.W - p.A_C * v, k_p=0.5 * p.soil_k_p, m_m=0.5 * p.soil_m_m)
               for v in np.unique(pc)}
    z = np.array([z_table[v] for v in pc])
    ui, _, _ = _scenario(t, seed=21, z=z, p_cushion=pc)
    late = t >= 5.0
    rms = {}
    for sm in (1, 2):
        y = simulate(Estimator(_imm_params(sinkage_model=sm)), t, ui)
        rms[sm] = float(np.sqrt(np.mean((y[late, _col("z_hat")] - z[late]) ** 2)))
    assert np.ptp(z[late]) > 0.015, np.ptp(z[late])  # a 15+ mm change caused by the cushion
    assert rms[2] < 0.7 * rms[1], rms  # measured 1.07 mm against 1.91 mm (ratio 0.56)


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
def test_slip_variance_capped_by_its_range(filter_type):
    """With the slip unobservable (encoder gated for the whole run) its random walk would grow
    without bound; the variance stays at or below ((slip_max - slip_min) / 2)^2 (Popoviciu), the
    correlations with the other states unchanged by the cap (D P D), and P stays PSD."""
    t = np.arange(0.0, 20.0, 0.01)
    ui, _, _ = _scenario(t, seed=6)
    p = EstimatorParams(filter_type=filter_type, q_slip=1.0, v_min_encoder=100.0)
    m = Estimator(p)
    x = m.initial_state()
    cap = 0.5 * (p.slip_max - p.slip_min)
    std, corr = [], []
    for k in range(len(t) - 1):
        x = m.advance(t[k], t[k + 1] - t[k], x, ui[k])
        P = m.P
        std.append(np.sqrt(P[1, 1]))
        corr.append(P[0, 1] / np.sqrt(P[0, 0] * P[1, 1]))
        assert np.linalg.eigvalsh(0.5 * (P + P.T)).min() > -1e-12, f"P not PSD at t={t[k + 1]}"
    std = np.array(std)
    # uncapped: Var = std_slip0^2 + q_slip t reaches cap^2 = 0.49 at 0.4875 s
    np.testing.assert_array_less(std, cap * (1 + 1e-12), err_msg="slip std above the range bound")
    np.testing.assert_allclose(std[60:], cap, rtol=1e-9, err_msg="slip std held at the bound")
    early = np.sqrt(p.std_slip0 ** 2 + p.q_slip * t[1:46])
    np.testing.assert_allclose(std[:45], early, rtol=1e-6, err_msg="random walk below the bound")
    assert np.all(np.abs(np.array(corr)) <= 1.0 + 1e-12)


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


def _same_arrays(a, b, path=""):
    """Exact equality of two nested filter states (arrays bit for bit)."""
    assert type(a) is type(b), path
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            _same_arrays(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (u, v) in enumerate(zip(a, b)):
            _same_arrays(u, v, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), path
    else:
        assert a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b)), path


@pytest.mark.parametrize("sinkage_model", [0, 1, 2])
@pytest.mark.parametrize("filter_type", [0, 1])
def test_extra_state_round_trip_is_exact(filter_type, sinkage_model):
    t = np.arange(0.0, 4.01, 0.01)
    # a step in z at 2.5 s: the IMM's mode probabilities move after the save point
    ui, _, _ = _scenario(t, seed=5, z=_z_step(t, t_step=2.5))
    m = Estimator(EstimatorParams(filter_type=filter_type, sinkage_model=sinkage_model))
    x = m.initial_state()
    for k in range(200):
        x = m.advance(t[k], 0.01, x, ui[k])
    saved = (x.copy(), m.get_extra_state())
    if sinkage_model >= 1:
        imm = saved[1]["imm"]
        # every array of the IMM and of both sub-filters is in the state, as a copy
        for key in ("mu", "M", "cbar", "omega", "likelihood", "x", "P", "x_prior", "P_prior", "x_post", "P_post"):
            assert key in imm and imm[key] is not getattr(m.imm, key), key
        for j in (QUIET, MANOEUVRE):
            for key in ("x", "P", "F", "Q", "H", "R", "K", "y", "S", "SI", "x_prior", "P_prior"):
                assert imm["filters"][j][key] is not getattr(m.imm.filters[j], key), (j, key)
    saved = copy.deepcopy(saved)
    runs = []
    for _ in range(2):
        m.set_extra_state(copy.deepcopy(saved[1]))
        _same_arrays(m.get_extra_state(), saved[1])  # restored exactly
        xx = saved[0].copy()
        out = []
        for k in range(200, 400):
            xx = m.advance(t[k], 0.01, xx, ui[k])
            out.append(m.outputs_of(t[k + 1], xx, ui[k]))
        runs.append(np.array(out))
    assert np.array_equal(runs[0], runs[1])
    # and equal to the uninterrupted run (the save itself changes nothing)
    ref = Estimator(EstimatorParams(filter_type=filter_type, sinkage_model=sinkage_model))
    xr = ref.initial_state()
    out = []
    for k in range(400):
        xr = ref.advance(t[k], 0.01, xr, ui[k])
        if k >= 200:
            out.append(ref.outputs_of(t[k + 1], xr, ui[k]))
    assert np.array_equal(np.array(out), runs[0])
    if sinkage_model >= 1:
        assert np.ptp(runs[0][:, _col("mu_manoeuvre")]) > 0.3  # the modes did switch after the save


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
