"""State estimator: filterpy 2.0.0 EKF or UKF for speed, slip and accelerometer bias, with an
interacting-multiple-model (IMM) Kalman filter for the sinkage.

State ``x = [v, i, z, z_dot, b]`` (ground speed, track slip, sinkage, sinkage rate,
accelerometer bias).  Discrete process model at the estimator period ``T`` with the
accelerometer reading ``a_m`` as input (IMU mechanisation)::

    v_{k+1}     = v_k + T (a_m - b_k)        (+ T w_a, w_a ~ N(0, sigma_a^2): accelerometer noise)
    i_{k+1}     = i_k                         (+ random walk, Var grows by q_slip T)
    z_{k+1}     = z_k + T z_dot_k             (white-noise "acceleration" of intensity q_z)
    z_dot_{k+1} = z_dot_k
    b_{k+1}     = b_k                         (+ random walk, Var grows by q_bias T)

Measurements (scalar, processed one after the other, each only when a new sample of that
sensor has arrived and its ``*_valid`` input is 1)::

    GNSS Doppler  v_m     = v                            R = sigma_v^2
    encoder       omega_m = v / (r (1 - i))              R = sigma_omega^2  (r omega (1 - i) = v)
    ultrasonic    z_m     = z                            R = sigma_z^2

(the cushion pressure is an input of the sinkage model 2, below, not a measurement update).

With GNSS lost, ``v`` and ``i`` enter only through the encoder's ratio ``v / (1 - i)``
while ``v`` drifts with the bias-corrupted accelerometer: the slip becomes unobservable
and ``slip_std`` grows.

Sinkage.  The block ``[z, z_dot]`` is linear and decoupled from ``[v, i, b]`` (F, Q and the
measurement Jacobians have no cross terms, P starts block-diagonal), so it can be estimated
by its own filter without approximation.  ``sinkage_model = 0``: the block stays in the
EKF/UKF with the single white-noise-acceleration model above.  ``sinkage_model = 1``
(default): a filterpy ``IMMEstimator`` of two linear ``KalmanFilter`` on ``[z, z_dot]``, switching
by a Markov chain per estimator period (``M[i, j]`` = P(model j at k+1 | model i at k))::

    quiet       z_{k+1} = z_k + w_k, Var w = q_z_quiet T;  z_dot_{k+1} = 0     (sinkage at rest)
    manoeuvre   z_{k+1} = z_k + T z_dot_k, z_dot_{k+1} = z_dot_k; Q = q_z_manoeuvre [T^3/3 T^2/2; T^2/2 T]
    M = [[p_stay_quiet, 1 - p_stay_quiet], [1 - p_stay_manoeuvre, p_stay_manoeuvre]]

``sinkage_model = 2`` (default): the same IMM, its quiet model driven by the measured cushion
pressure ``p_m`` through the quasi-static heave balance ``s G(z) = W - A_C p_m`` (soil stiffness
scale ``s`` unknown, :func:`track_load_shape`), whose differential at constant ``s`` is the input
(:func:`pressure_sinkage_increment`)::

    quiet       z_{k+1} = z_k + dz_p,k + w_k,   dz_p,k = -A_C (p_m,k - p_m,k-1) G(z_k) / ((W - A_C p_m,k) G'(z_k))

(``p_m,k-1``: the last valid pressure sample; ``dz_p = 0`` before the first one and while the
pressure is invalid).  The cushion controller raises the pressure when the sinkage grows, and
the plant's sinkage follows the load within the heave time constant (~0.2 s), so the changes
the cushion causes are explained instead of being absorbed by the random walk.

``sinkage_model = 3`` (the default system's): model 2 plus the plenum's mass balance as a
measurement of the sinkage rate every period (:meth:`Estimator._update_flow`)::

    m = (s_1 - s_0)/T - [Q_fan(p_bar, omega) - V/(n T) ln((p_1 + p_atm)/(p_0 + p_atm))] / A_C - b
      = z_dot - Q_leak(p_bar, h(H0 - z + s)) / A_C + v,   R = sigma_flow^2 + (sigma_flow_gap h'(g))^2

with the fan speed ``omega`` from the controller's ``fan_speed_cmd`` (an input) through the
plenum's fan lag, the plate compression ``s`` from the measured pressure through the plate
springs, and a low-pass bias ``b``; the estimator's copies of the plenum and plate parameters
are ``plenum_*`` and ``vehicle_*``.  Each IMM model is updated with the moments of the leakage
over its sinkage distribution (Gauss-Hermite, ``flow_update = 1``) or linearised (``0``), and
the likelihoods re-weight the mode probabilities.

Each estimator instant is one IMM epoch (mixing, prediction of both models, then the update
with the ultrasonic sample or, without one, the mode probabilities ``mu = cbar``, i.e. every
model's likelihood 1).  The IMM's combined ``[z, z_dot]`` and its covariance replace that
block of the EKF/UKF after every instant, with zero cross-covariance, so ``x`` and ``P`` of
the published filter stay the full 5-state estimate.  ``z_init = 1`` (default): the first
valid ultrasonic sample initialises the sinkage (one-point initialisation: ``z = z_m``,
``Var z = sigma_z^2``, ``z_dot = 0`` with ``Var z_dot = std_z_dot0^2``) instead of being an
update of the prior ``z0``.

The filter runs at its own rate: at every instant ``t_k = t0 + k T`` (``k = floor((t - t0)/T
+ eps)``) :meth:`Estimator.update_discrete` predicts (once per instant passed) and updates.
A sensor's sample is "new" when that sensor's sample index ``floor((t - t0 - input_delay)/T_m
+ eps)`` (its rate is a parameter here and must match the sensors' rate) has advanced since
its last use.  Outputs: the estimates, their standard deviations ``sqrt(diag P)``, the
normalised innovation squared ``NIS = y^2 / S`` of the last update of each measurement and
the IMM's manoeuvre-model probability.

The filter objects (all their arrays: x, P, F, Q, the priors/posteriors, K, y, S, and for the
UKF the sigma points and weights; for the IMM mu, M, cbar, omega, likelihood, its combined
estimates and every array of both sub-filters) are the extra state: :meth:`get_extra_state`
deep-copies them, :meth:`set_extra_state` restores them exactly.
"""
from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import (ExtendedKalmanFilter, IMMEstimator, KalmanFilter, MerweScaledSigmaPoints,
                             UnscentedKalmanFilter)

from ._params import Parameters, param
from ._subsystem import Signal, Subsystem
from .plenum import PlenumParams, fan_flow, leak_gap, leakage_flow
from .terrain import TerrainParams
from .vehicle import VehicleParams

__all__ = ["EstimatorParams", "Estimator", "IV", "II", "IZ", "IZD", "IB", "QUIET", "MANOEUVRE", "track_load_shape",
           "pressure_sinkage_increment", "plant_copies"]

#: indices of the filter state
IV, II, IZ, IZD, IB = 0, 1, 2, 3, 4
#: indices of the IMM's sinkage models
QUIET, MANOEUVRE = 0, 1
_EPS = 1e-9
_ONE_MINUS_I_MIN = 0.05  # keeps v/(r(1-i)) finite for any sigma point


def _plant_copy(cls: type, name: str, use: str) -> object:
    """A parameter field that copies ``cls.name`` (default, unit, range, doc) for the estimator's
    plant model: its source names the original, which the estimator's value must equal.  The
    field's metadata keeps ``copy_of = (cls, name)`` (:func:`plant_copies`)."""
    f = cls.__dataclass_fields__[name]
    m = f.metadata
    module = cls.__module__.rsplit(".", 1)[-1]
    decl = param(f.default, m["unit"], f"{module}.py {cls.__name__}.{name} ({m['source']}); must equal the plant's",
                 low=m["low"], high=m["high"], low_open=m["low_open"], high_open=m["high_open"],
                 doc=f"{m['doc']} (the plant's, {use})")
    return dataclasses.field(default=decl.default, metadata={**decl.metadata, "copy_of": (cls, name)})


@dataclass(frozen=True)
class EstimatorParams(Parameters):
    filter_type: int = param(0, "1", "docs/estimation.md", choices={0: "EKF", 1: "UKF"},
                             doc="filter: extended (0) or unscented (1) Kalman filter")
    rate: float = param(100.0, "Hz", "assumption: = IMU rate", low=0.0, low_open=True, high=1000.0,
                        doc="estimator rate (<= 1/max_step = 1 kHz)")
    t0: float = param(0.0, "s", "assumption: grid starts at the experiment start", doc="origin of the grids")
    r_sprocket: float = param(0.1, "m", "assumption: must equal the vehicle's sprocket radius",
                              low=0.0, low_open=True, doc="sprocket radius")
    # measurement noise and sensor rates (must match the sensors' parameters)
    sigma_v: float = param(0.05, "m/s", "sensors.py v_sigma (u-blox class)", low=0.0, low_open=True,
                           doc="GNSS speed noise")
    sigma_omega: float = param(0.02, "rad/s", "sensors.py omega_sprocket_sigma", low=0.0, low_open=True,
                               doc="encoder speed noise")
    sigma_z: float = param(0.01, "m", "sensors.py z_sigma (MaxBotix class)", low=0.0, low_open=True,
                           doc="ultrasonic sinkage noise")
    sigma_a: float = param(0.02, "m/s2", "sensors.py a_x_sigma", low=0.0, doc="accelerometer white noise")
    rate_v: float = param(10.0, "Hz", "sensors.py v_rate", low=0.0, low_open=True, doc="GNSS rate")
    rate_omega: float = param(100.0, "Hz", "sensors.py omega_sprocket_rate", low=0.0, low_open=True,
                              doc="encoder rate")
    rate_z: float = param(20.0, "Hz", "sensors.py z_rate", low=0.0, low_open=True, doc="ultrasonic rate")
    input_delay: float = param(0.0, "s", "assumption: 0 for a host that passes values within the step "
                               "(Gauss-Seidel with the sensors first: the default system); the communication "
                               "step under Jacobi (the sensors' output of sample k reaches the estimator one "
                               "step after t_k); heactv.system.vehicle.scenario.estimator_input_delay", low=0.0,
                               doc="transport delay of the measurements: sample k of a sensor is taken as "
                                   "arrived at t0 + k T_m + input_delay")
    v_min_encoder: float = param(0.0, "m/s", "assumption: slip is ill-defined near standstill (the "
                                 "controller's v_slip_min is 0.3 m/s); 0 = always use the encoder", low=0.0,
                                 doc="encoder updates are skipped while |v_hat| is below this speed")
    slip_min: float = param(-0.5, "1", "assumption: the range of slip0", high=0.0,
                            doc="lower bound the slip estimate is projected onto after each update")
    slip_max: float = param(0.9, "1", "assumption: the range of slip0 (keeps 1 - i above the 0.05 floor)",
                            low=0.0, high=0.95, doc="upper bound the slip estimate is projected onto")
    # process noise
    q_bias: float = param(2.5e-7, "m2/s5", "sensors.py a_x_bias_q", low=0.0,
                          doc="bias random-walk intensity")
    q_slip: float = param(1e-4, "1/s", "assumption: slip changes by ~0.01 per sqrt(s) (terrain changes)",
                          low=0.0, low_open=True, doc="slip random-walk intensity")
    q_z: float = param(1e-4, "m2/s3", "assumption: sinkage rate changes by ~1 cm/s per sqrt(s)",
                       low=0.0, low_open=True, doc="white-noise acceleration intensity of the sinkage "
                                                   "(sinkage_model 0)")
    # sinkage: interacting multiple models (docs/estimation.md, "Sinkage: IMM")
    sinkage_model: int = param(2, "1", "docs/estimation.md: the IMM follows the soft-patch steps without "
                               "the single model's noise in between; the cushion-pressure input explains the "
                               "sinkage changes the cushion causes (tune() on the tuning seeds: 3.94 -> 3.50 mm)",
                               choices={0: "KF", 1: "IMM", 2: "IMM + cushion pressure",
                                        3: "IMM + cushion pressure + flow balance"},
                               doc="sinkage block: one white-noise-acceleration model in the EKF/UKF (0), the IMM "
                                   "of a quiet and a manoeuvre model (1), that IMM whose quiet model is driven "
                                   "by the measured cushion pressure through the quasi-static load balance (2), "
                                   "or model 2 plus the plenum's flow balance as a sinkage-rate measurement, "
                                   "which needs the fan_speed_cmd input (3)")
    q_z_quiet: float = param(1e-7, "m2/s", "tuned: heactv.system.studies.estimation.tune() on the tuning seeds "
                             "(sinkage_model 2 grid; docs/estimation.md, Tuning)",
                             low=0.0, low_open=True,
                             doc="IMM quiet model: random-walk intensity of z (z_dot = 0)")
    q_z_manoeuvre: float = param(0.3, "m2/s3", "tuned: heactv.system.studies.estimation.tune() on the tuning seeds "
                                 "(sinkage_model 2 grid; docs/estimation.md, Tuning)",
                                 low=0.0, low_open=True,
                                 doc="IMM manoeuvre model: white-noise acceleration intensity of z")
    p_stay_quiet: float = param(0.9998, "1", "tuned: heactv.system.studies.estimation.tune() on the tuning seeds "
                                "(sinkage_model 2 grid; docs/estimation.md, Tuning)",
                           low=0.0, high=1.0, low_open=True, high_open=True,
                           doc="IMM: probability of staying in the quiet model over one estimator period")
    p_stay_manoeuvre: float = param(0.95, "1", "tuned: heactv.system.studies.estimation.tune() on the tuning seeds "
                                    "(sinkage_model 2 grid; docs/estimation.md, Tuning)",
                               low=0.0, high=1.0, low_open=True, high_open=True,
                               doc="IMM: probability of staying in the manoeuvre model over one estimator "
                                   "period")
    mu_manoeuvre0: float = param(0.5, "1", "assumption: uninformative (the vehicle starts by sinking in)",
                                 low=0.0, high=1.0, low_open=True, high_open=True,
                                 doc="IMM: initial probability of the manoeuvre model")
    z_init: int = param(1, "1", "Bar-Shalom, Li & Kirubarajan (2001): one-point initialisation from the "
                        "first measurement", choices={0: "prior", 1: "first sample"},
                        doc="sinkage initialisation: the prior z0, std_z0 (0) or the first valid ultrasonic "
                            "sample, z = z_m with Var z = sigma_z^2 (1)")
    # quasi-static load balance of the cushion-pressure input (sinkage_model 2); must match the plant
    W: float = _plant_copy(VehicleParams, "W", "sinkage_model 2")
    A_C: float = _plant_copy(PlenumParams, "A_C", "F_lift = A_C p_cushion; sinkage_models 2, 3")
    track_B: float = _plant_copy(TerrainParams, "B", "sinkage_model 2")
    track_L_YZ: float = _plant_copy(TerrainParams, "L_YZ", "sinkage_model 2")
    track_theta: float = _plant_copy(TerrainParams, "theta", "sinkage_model 2")
    track_R_rs: float = _plant_copy(TerrainParams, "R_rs", "sinkage_model 2")
    soil_k_p: float = param(59650.0, "N/m3", "P2 Table 1 (Sarawak), the terrain's base soil; only m_m/k_p "
                            "enters (the stiffness scale cancels)", low=0.0, low_open=True,
                            doc="underlying peat stiffness of the pressure-sinkage shape (sinkage_model 2)")
    soil_m_m: float = param(7420.0, "N/m3", "P2 Table 1 (Sarawak), the terrain's base soil", low=0.0,
                            doc="surface mat stiffness of the pressure-sinkage shape (sinkage_model 2)")
    # the plenum's flow balance as a sinkage-rate measurement (sinkage_model 3, docs/estimation.md)
    sigma_flow: float = param(0.04, "m/s", "tuned: heactv.system.studies.estimation.tune() on the tuning seeds "
                              "(sinkage_model 3 grid; mean flow NIS 0.11: the error is correlated model error)",
                              low=0.0, low_open=True,
                              doc="noise of the flow-balance sinkage-rate measurement (sinkage_model 3)")
    sigma_flow_gap: float = param(0.03, "m/s", "assumption: the skirt-leakage model (P1 Eq. 11, D_c) is the "
                                  "least certain term once the plate rides high", low=0.0,
                                  doc="extra flow-measurement noise per unit slope h'(g) of the leak gap "
                                      "(sinkage_model 3)")
    tau_flow_bias: float = param(0.3, "s", "tuned: heactv.system.studies.estimation.tune() on the tuning seeds "
                                 "(sinkage_model 3 grid)", low=0.0,
                                 doc="time constant of the flow-balance bias estimate, a low-pass of the quiet "
                                     "model's flow innovation; 0: no bias estimate (sinkage_model 3)")
    fan_cmd_lag: int = param(1, "1", "docs/estimation.md, Timing: 1 under Gauss-Seidel with the controller and "
                             "the sensors before the estimator (the default system), 2 under Jacobi; "
                             "heactv.system.vehicle.scenario.estimator_fan_cmd_lag", choices={1: "1 instant",
                                                                                            2: "2 instants"},
                             doc="the pressure change between the samples arriving at instants k-1 and k was "
                                 "driven by the fan_speed_cmd received at instant k - fan_cmd_lag (sinkage_model 3)")
    flow_update: int = param(1, "1", "docs/estimation.md, Sinkage model 3: the leak gap's kink where the plate "
                             "meets the ground makes the linearisation overconfident", choices={0: "EKF", 1: "Gauss-Hermite"},
                             doc="flow-balance update of each IMM model: linearised at its mean (0) or with the "
                                 "moments of the leakage over its sinkage distribution, 9-node Gauss-Hermite (1) "
                                 "(sinkage_model 3)")
    flow_bias_mu_min: float = param(0.9, "1", "assumption: learn the bias only while the sinkage is at rest "
                                    "(a moving sinkage would be absorbed as bias)", low=0.0, high=1.0,
                                    doc="the bias is updated only while the quiet model's probability exceeds "
                                        "this (sinkage_model 3)")
    plenum_L_c: float = _plant_copy(PlenumParams, "L_c", "sinkage_model 3")
    plenum_h_i: float = _plant_copy(PlenumParams, "h_i", "sinkage_model 3")
    plenum_h_c: float = _plant_copy(PlenumParams, "h_c", "sinkage_model 3")
    plenum_gap_smooth: float = _plant_copy(PlenumParams, "gap_smooth", "sinkage_model 3")
    plenum_D_c: float = _plant_copy(PlenumParams, "D_c", "sinkage_model 3")
    plenum_rho: float = _plant_copy(PlenumParams, "rho", "sinkage_model 3")
    plenum_p_atm: float = _plant_copy(PlenumParams, "p_atm", "sinkage_model 3")
    plenum_n_poly: float = _plant_copy(PlenumParams, "n_poly", "sinkage_model 3")
    plenum_dp_max: float = _plant_copy(PlenumParams, "dp_max", "sinkage_model 3")
    plenum_Q_max: float = _plant_copy(PlenumParams, "Q_max", "sinkage_model 3")
    plenum_omega_ref: float = _plant_copy(PlenumParams, "omega_ref", "sinkage_model 3")
    plenum_omega_max: float = _plant_copy(PlenumParams, "omega_max", "sinkage_model 3")
    plenum_tau_fan: float = _plant_copy(PlenumParams, "tau_fan", "sinkage_model 3")
    plenum_p_reg: float = _plant_copy(PlenumParams, "p_reg", "sinkage_model 3")
    plenum_omega_fan0: float = _plant_copy(PlenumParams, "omega_fan0", "sinkage_model 3")
    vehicle_H0: float = _plant_copy(VehicleParams, "H0", "sinkage_model 3; the default system's is 0.05 m")
    vehicle_k_s: float = _plant_copy(VehicleParams, "k_s", "sinkage_model 3")
    vehicle_c_s: float = _plant_copy(VehicleParams, "c_s", "sinkage_model 3")
    vehicle_s0: float = _plant_copy(VehicleParams, "s0", "sinkage_model 3")
    # initial estimate and its uncertainty
    v0: float = param(0.0, "m/s", "assumption: start at rest", doc="initial speed estimate")
    slip0: float = param(0.0, "1", "assumption", low=-0.5, high=0.9, doc="initial slip estimate")
    z0: float = param(0.0, "m", "assumption: unknown sinkage",
                      doc="initial sinkage estimate (until the first valid ultrasonic sample with z_init 1)")
    std_v0: float = param(0.1, "m/s", "assumption", low=0.0, low_open=True, doc="initial std of v")
    std_slip0: float = param(0.05, "1", "assumption", low=0.0, low_open=True, doc="initial std of slip")
    std_z0: float = param(0.1, "m", "assumption", low=0.0, low_open=True, doc="initial std of z")
    std_z_dot0: float = param(0.05, "m/s", "assumption", low=0.0, low_open=True, doc="initial std of z_dot")
    std_bias0: float = param(0.1, "m/s2", "assumption: 2x the sensors' a_x_bias_sigma", low=0.0,
                             low_open=True, doc="initial std of the bias")
    # UKF sigma points (Merwe scaled)
    ukf_alpha: float = param(0.1, "1", "assumption: Wan & van der Merwe (2000) small spread", low=0.0,
                             low_open=True, high=1.0, doc="UKF alpha")
    ukf_beta: float = param(2.0, "1", "Wan & van der Merwe (2000): optimal for Gaussians", low=0.0,
                            doc="UKF beta")
    ukf_kappa: float = param(0.0, "1", "assumption", low=-4.0, doc="UKF kappa")


def plant_copies() -> dict[str, tuple[type, str]]:
    """The estimator parameters that copy a plant parameter: ``{name: (plant params class, field)}``
    (``W``, ``A_C``, ``track_*``, ``plenum_*``, ``vehicle_*``; the soil shape is the base soil's,
    whose stiffness scale cancels, so it is not a copy of one plant field)."""
    return {f.name: f.metadata["copy_of"] for f in dataclasses.fields(EstimatorParams) if "copy_of" in f.metadata}


#: the track load W - A_C p_m is floored at this fraction of W in the pressure input (the cushion never
#: carries the whole weight in the scenarios; the floor only keeps the input finite for a bad sample)
_LOAD_MIN_FRACTION = 0.1


def track_load_shape(z: float, p: EstimatorParams) -> tuple[float, float]:
    r"""Track ground force per unit soil-stiffness scale and its derivative, ``(G(z), G'(z))``.

    The terrain's vertical track force at rest is ``F_s = A_t(z) p(z)`` (terrain.py: Wong's
    law on the contact area with the entry segment, P1 Eqs. 5-6).  With a soil whose
    stiffnesses are ``s k_p``, ``s m_m`` (s unknown) it is ``F_s = s G(z)`` with

    .. math::

        G(z) &= A_t(z)\,\Big(k_p z + \frac{4 m_m}{D_h} z^2\Big),\qquad
        A_t(z) = 2B\Big(\frac{z}{\tan\theta} + L_{YZ} + R_{rs}\sin\theta\Big),\qquad
        D_h = \frac{4 B L_{YZ}}{2 (L_{YZ} + B)} \\
        G'(z) &= A_t(z)\Big(k_p + \frac{8 m_m}{D_h} z\Big) + \frac{2B}{\tan\theta}
               \Big(k_p z + \frac{4 m_m}{D_h} z^2\Big)

    ``z`` below 0 counts as 0 (then ``G = 0``, ``G' = A_t(0) k_p > 0``).
    """
    zc = max(float(z), 0.0)
    th = math.radians(p.track_theta)
    cot = math.cos(th) / math.sin(th)
    # D_h = 4 B L / (2 (L + B))  (P1 Eq. 6, one track)
    D_h = 4.0 * p.track_B * p.track_L_YZ / (2.0 * (p.track_L_YZ + p.track_B))
    # A_t = 2 B (z cot(theta) + L_YZ + R_rs sin(theta))  (P1 Eq. 5)
    A_t = 2.0 * p.track_B * (zc * cot + p.track_L_YZ + p.track_R_rs * math.sin(th))
    # p(z) = k_p z + 4 m_m z^2 / D_h;  p'(z) = k_p + 8 m_m z / D_h  (P1 Eq. 6, Wong)
    pz = p.soil_k_p * zc + 4.0 * p.soil_m_m / D_h * zc * zc
    dpz = p.soil_k_p + 8.0 * p.soil_m_m / D_h * zc
    # G = A_t p;  G' = A_t p' + (dA_t/dz) p,  dA_t/dz = 2 B cot(theta)
    return A_t * pz, A_t * dpz + 2.0 * p.track_B * cot * pz


def pressure_sinkage_increment(z: float, p_m: float, dp_m: float, p: EstimatorParams) -> float:
    r"""Quasi-static sinkage change caused by a change ``dp_m`` of the cushion pressure ``p_m``.

    At rest the heave balance is ``s G(z) = W - A_C p_m`` (vehicle.py: ``M dw/dt = W -
    F_support - F_lift``, ``F_lift = A_C p``; :func:`track_load_shape`).  Differentiating at
    constant soil scale ``s`` and eliminating ``s = (W - A_C p_m) / G(z)``:

    .. math::

        \Delta z = -\frac{A_C\,\Delta p_m}{s\,G'(z)}
                  = -\frac{A_C\,\Delta p_m\,G(z)}{(W - A_C p_m)\,G'(z)}

    so the unknown stiffness scale cancels: only the shape of the pressure-sinkage law
    (``m_m / k_p`` and the track geometry) enters.  ``W - A_C p_m`` is floored at
    ``0.1 W``.
    """
    G, dG = track_load_shape(z, p)
    load = max(p.W - p.A_C * p_m, _LOAD_MIN_FRACTION * p.W)
    # dz = -A_C dp G(z) / ((W - A_C p) G'(z))
    return -p.A_C * dp_m * G / (load * dG)


def _fx(x: np.ndarray, dt: float, a: float = 0.0) -> np.ndarray:
    """Process model of the UKF (same equations as the EKF's F, B)."""
    out = np.array(x, dtype=float, copy=True)
    # v_{k+1} = v_k + dt (a_m - b_k)
    out[IV] = x[IV] + dt * (a - x[IB])
    # z_{k+1} = z_k + dt z_dot_k
    out[IZ] = x[IZ] + dt * x[IZD]
    return out


def _one_minus_i(x: np.ndarray) -> float:
    return max(1.0 - float(np.ravel(x)[II]), _ONE_MINUS_I_MIN)


def _h_v(x: np.ndarray) -> np.ndarray:
    # v_m = v
    return np.array([np.ravel(x)[IV]])


def _h_omega(x: np.ndarray, r: float) -> np.ndarray:
    # omega_m = v / (r (1 - i))
    return np.array([np.ravel(x)[IV] / (r * _one_minus_i(x))])


def _h_z(x: np.ndarray) -> np.ndarray:
    # z_m = z
    return np.array([np.ravel(x)[IZ]])


def _H_v(x: np.ndarray) -> np.ndarray:
    H = np.zeros((1, 5))
    # d v_m / d x = [1, 0, 0, 0, 0]
    H[0, IV] = 1.0
    return H


def _H_omega(x: np.ndarray, r: float) -> np.ndarray:
    xr = np.ravel(x)
    c = _one_minus_i(xr)
    H = np.zeros((1, 5))
    # d omega_m / d v = 1 / (r (1 - i))
    H[0, IV] = 1.0 / (r * c)
    # d omega_m / d i = v / (r (1 - i)^2)
    H[0, II] = xr[IV] / (r * c * c) if c > _ONE_MINUS_I_MIN else 0.0
    return H


def _H_z(x: np.ndarray) -> np.ndarray:
    H = np.zeros((1, 5))
    # d z_m / d x = [0, 0, 1, 0, 0]
    H[0, IZ] = 1.0
    return H


def _filter_arrays(f) -> dict:
    """Deep copy of every array and number a filterpy filter keeps (no callables).

    A list of filters (the IMM's ``filters``) is copied filter by filter.
    """
    out = {}
    for k, v in vars(f).items():
        if isinstance(v, np.ndarray):
            out[k] = v.copy()
        elif v is None or isinstance(v, (bool, int, float, np.floating, np.integer)):
            out[k] = v
        elif isinstance(v, list) and v and all(hasattr(e, "P") and hasattr(e, "x") for e in v):
            out[k] = [_filter_arrays(e) for e in v]
    return out


def _restore_arrays(f, state: dict) -> None:
    """Write back what :func:`_filter_arrays` returned (copies again: the state stays reusable)."""
    for k, v in state.items():
        if isinstance(v, list):
            for sub, sub_state in zip(getattr(f, k), v):
                _restore_arrays(sub, sub_state)
        else:
            setattr(f, k, v.copy() if isinstance(v, np.ndarray) else v)


class _ScalarKF(KalmanFilter):
    """filterpy's KalmanFilter with the closed-form likelihood of its scalar measurement.

    filterpy evaluates ``log N(y; 0, S)`` through ``scipy.stats.multivariate_normal`` on every
    access (~40 us); for ``dim_z = 1`` it is one line.
    """

    @property
    def log_likelihood(self):
        if self._log_likelihood is None:
            y = float(self.y[0, 0])
            S = float(self.S[0, 0])
            # log N(y; 0, S) = -(y^2 / S + log(2 pi S)) / 2
            self._log_likelihood = -0.5 * (y * y / S + math.log(2.0 * math.pi * S))
        return self._log_likelihood


class _SinkageIMM(IMMEstimator):
    """filterpy's IMMEstimator plus the epoch without a measurement.

    ``IMMEstimator.predict`` mixes with the mixing probabilities of the last epoch and
    ``update`` closes an epoch with a measurement; an estimator instant without an
    ultrasonic sample closes the epoch with every model's likelihood 1 (Bar-Shalom, Li &
    Kirubarajan 2001, the IMM cycle), so that the Markov chain advances once per estimator
    period whether or not a sample arrives.
    """

    def no_measurement(self) -> None:
        # mu_j = cbar_j Lambda_j / sum_i cbar_i Lambda_i  with Lambda = 1:  mu = cbar
        self.mu = self.cbar / np.sum(self.cbar)
        # cbar_j = sum_i M_ij mu_i;  omega_ij = M_ij mu_i / cbar_j
        self._compute_mixing_probabilities()
        # x = sum_j mu_j x_j;  P = sum_j mu_j (P_j + (x_j - x)(x_j - x)^T)
        self._compute_state_estimate()
        self.x_post = self.x.copy()
        self.P_post = self.P.copy()

    def reweight(self, likelihood: np.ndarray) -> None:
        """A further measurement of the closed epoch (its models already updated by the caller)."""
        # mu_j = mu_j Lambda_j / sum_i mu_i Lambda_i  (sequential measurements multiply the likelihoods)
        mu = self.mu * np.maximum(likelihood, 1e-300)
        self.mu = mu / np.sum(mu)
        # cbar_j = sum_i M_ij mu_i;  omega_ij = M_ij mu_i / cbar_j
        self._compute_mixing_probabilities()
        # x = sum_j mu_j x_j;  P = sum_j mu_j (P_j + (x_j - x)(x_j - x)^T)
        self._compute_state_estimate()
        self.x_post = self.x.copy()
        self.P_post = self.P.copy()


#: Gauss-Hermite nodes and weights (probabilists', normalised to sum 1) of the flow update
_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(9)
_GH_W = _GH_W / np.sum(_GH_W)

_MEAS = ("v", "omega", "z")
#: positions in the state vector: the outputs, then the sample indices
_MU, _NIS_FLOW, _BIAS, _FAN, _PLATE, _CMD_1 = 13, 14, 15, 16, 17, 18
_N_OUT = 19
_K_EST = 19
#: positions of the last cushion-pressure sample and its flag in the state vector
_P_PREV, _P_OK = 23, 24
#: the flow balance's bookkeeping (sinkage_model 3): instant of p_prev, the command of two instants
#: ago (the last one is _CMD_1) and how many have been received (at most 2)
_K_P, _CMD_2, _CMD_N = 25, 26, 27


class Estimator(Subsystem):
    """EKF/UKF fusing GNSS speed, encoder, ultrasonic sinkage and the accelerometer; IMM sinkage."""

    params_class = EstimatorParams
    continuous = False  # a discrete filter: no Runge-Kutta stages (its derivatives are zero)
    states = (
        Signal("v_hat", "m/s", "estimated ground speed"),
        Signal("slip_hat", "1", "estimated slip"),
        Signal("z_hat", "m", "estimated sinkage"),
        Signal("z_dot_hat", "m/s", "estimated sinkage rate"),
        Signal("bias_hat", "m/s2", "estimated accelerometer bias"),
        Signal("v_std", "m/s", "std of v_hat"),
        Signal("slip_std", "1", "std of slip_hat"),
        Signal("z_std", "m", "std of z_hat"),
        Signal("z_dot_std", "m/s", "std of z_dot_hat"),
        Signal("bias_std", "m/s2", "std of bias_hat"),
        Signal("nis_v", "1", "NIS of the last GNSS update"),
        Signal("nis_omega", "1", "NIS of the last encoder update"),
        Signal("nis_z", "1", "NIS of the last ultrasonic update"),
        Signal("mu_manoeuvre", "1", "probability of the IMM's sinkage manoeuvre model (0 without the IMM)"),
        Signal("nis_flow", "1", "NIS of the last flow-balance update (sinkage_model 3)"),
        Signal("flow_bias_hat", "m/s", "estimated bias of the flow-balance sinkage rate (sinkage_model 3)"),
        Signal("fan_speed_model", "rad/s", "fan speed of the flow balance: the previous fan_speed_cmd through the "
               "plenum's fan lag (sinkage_model 3)"),
        Signal("plate_s_model", "m", "plate-spring compression of the flow balance, from the measured pressure "
               "(sinkage_model 3)"),
        Signal("fan_speed_cmd_in", "rad/s", "fan_speed_cmd as received at the last instant (its record makes "
               "an off-line replay exact)"),
        Signal("k_est", "1", "index of the last estimator instant", -1.0),
        Signal("k_v", "1", "index of the last GNSS sample used", -1.0),
        Signal("k_omega", "1", "index of the last encoder sample used", -1.0),
        Signal("k_z", "1", "index of the last ultrasonic sample used", -1.0),
        Signal("p_prev", "Pa", "last valid cushion-pressure sample (sinkage_model 2)"),
        Signal("p_prev_ok", "1", "1 once a valid cushion-pressure sample has been seen (sinkage_model 2)"),
        Signal("k_p", "1", "estimator instant of p_prev (sinkage_model 3)", -1.0),
        Signal("fan_cmd_prev2", "rad/s", "fan_speed_cmd received two instants ago (sinkage_model 3)"),
        Signal("fan_cmd_count", "1", "fan commands received, at most 2 (sinkage_model 3)"),
    )
    inputs = (
        Signal("omega_sprocket_meas", "rad/s", "measured sprocket speed"),
        Signal("omega_sprocket_valid", "1", "encoder valid (0/1)"),
        Signal("v_meas", "m/s", "measured ground speed (GNSS)"),
        Signal("v_valid", "1", "GNSS valid (0/1)"),
        Signal("a_x_meas", "m/s2", "measured longitudinal acceleration"),
        Signal("a_x_valid", "1", "IMU valid (0/1)"),
        Signal("z_meas", "m", "measured sinkage"),
        Signal("z_valid", "1", "ultrasonic valid (0/1)"),
        Signal("p_cushion_meas", "Pa", "measured cushion gauge pressure (sinkage_model 2)"),
        Signal("p_cushion_valid", "1", "cushion pressure valid (0/1)"),
        Signal("fan_speed_cmd", "rad/s", "the controller's fan speed command, received with the pressure sample "
               "after which it acts (sinkage_model 3)"),
    )
    outputs = states[:_N_OUT]
    feedthrough = {}
    _N_OUT = _N_OUT

    def __init__(self, params: EstimatorParams | None = None):
        super().__init__(params)
        p = self.params
        #: the plant's plenum as the flow balance sees it (sinkage_model 3): the estimator's copies.  The
        #: plate's length and width enter none of the flow functions; the length is set so that they
        #: agree with the estimator's A_C (PlenumParams checks A_C against L_C_len * B_C)
        width = PlenumParams.__dataclass_fields__["B_C"].default
        self.plenum = PlenumParams(A_C=p.A_C, L_C_len=p.A_C / width, B_C=width,
                                   **{n[len("plenum_"):]: getattr(p, n) for n in p.__dataclass_fields__
                                      if n.startswith("plenum_")})
        self._reset_filter()

    # -- filter construction -----------------------------------------------------------------
    def _matrices(self):
        p = self.params
        T = 1.0 / p.rate
        F = np.eye(5)
        # v_{k+1} = v_k - T b_k (+ T a_m);  z_{k+1} = z_k + T z_dot_k
        F[IV, IB] = -T
        F[IZ, IZD] = T
        Q = np.zeros((5, 5))
        # Q_vv = sigma_a^2 T^2 + q_b T^3/3;  Q_vb = -q_b T^2/2;  Q_bb = q_b T (bias random walk through v)
        Q[IV, IV] = p.sigma_a ** 2 * T ** 2 + p.q_bias * T ** 3 / 3.0
        Q[IV, IB] = Q[IB, IV] = -p.q_bias * T ** 2 / 2.0
        Q[IB, IB] = p.q_bias * T
        # Q_ii = q_slip T
        Q[II, II] = p.q_slip * T
        # white-noise acceleration of z: q_z [[T^3/3, T^2/2], [T^2/2, T]]
        Q[IZ, IZ] = p.q_z * T ** 3 / 3.0
        Q[IZ, IZD] = Q[IZD, IZ] = p.q_z * T ** 2 / 2.0
        Q[IZD, IZD] = p.q_z * T
        x0 = np.array([p.v0, p.slip0, p.z0, 0.0, 0.0])
        P0 = np.diag([p.std_v0, p.std_slip0, p.std_z0, p.std_z_dot0, p.std_bias0]) ** 2
        return T, F, Q, x0, P0

    def _sinkage_models(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(F, Q)`` on ``[z, z_dot]`` of the IMM's models, in the order QUIET, MANOEUVRE."""
        p = self.params
        T = 1.0 / p.rate
        # quiet: z_{k+1} = z_k + w_k (Var w = q_z_quiet T);  z_dot_{k+1} = 0
        F_q = np.array([[1.0, 0.0], [0.0, 0.0]])
        Q_q = np.array([[p.q_z_quiet * T, 0.0], [0.0, 0.0]])
        # manoeuvre: z_{k+1} = z_k + T z_dot_k;  Q = q_z_manoeuvre [[T^3/3, T^2/2], [T^2/2, T]]
        F_m = np.array([[1.0, T], [0.0, 1.0]])
        Q_m = p.q_z_manoeuvre * np.array([[T ** 3 / 3.0, T ** 2 / 2.0], [T ** 2 / 2.0, T]])
        return [(F_q, Q_q), (F_m, Q_m)]

    def _transition_matrix(self) -> np.ndarray:
        """Markov chain per estimator period, ``M[i, j]`` = P(model j at k+1 | model i at k)."""
        p = self.params
        return np.array([[p.p_stay_quiet, 1.0 - p.p_stay_quiet], [1.0 - p.p_stay_manoeuvre, p.p_stay_manoeuvre]])

    def _make_imm(self, x0: np.ndarray, P0: np.ndarray) -> _SinkageIMM:
        p = self.params
        filters = []
        for F, Q in self._sinkage_models():
            kf = _ScalarKF(dim_x=2, dim_z=1)
            kf.F, kf.Q = F.copy(), Q.copy()
            # z_m = z:  H = [1, 0]
            kf.H = np.array([[1.0, 0.0]])
            kf.R = np.array([[p.sigma_z ** 2]])
            kf.x = x0[[IZ, IZD]].reshape(2, 1).copy()
            kf.P = P0[np.ix_([IZ, IZD], [IZ, IZD])].copy()
            if p.sinkage_model in (2, 3):
                # input u = the quasi-static sinkage increment of the cushion pressure: x^- = F x + B u,
                # B = [1, 0]^T in the quiet model (sinkage at rest follows the load), 0 in the manoeuvre model
                kf.B = np.array([[1.0], [0.0]]) if len(filters) == QUIET else np.zeros((2, 1))
            filters.append(kf)
        mu0 = np.array([1.0 - p.mu_manoeuvre0, p.mu_manoeuvre0])
        imm = _SinkageIMM(filters, mu0, self._transition_matrix())
        # the first instant has no transition before it: its predicted mode probabilities are mu0
        # (filterpy starts from cbar = M^T mu0; closing instant 0 then sets mu = mu0 and cbar = M^T mu0)
        imm.cbar = imm.mu.copy()
        return imm

    def _reset_filter(self) -> None:
        p = self.params
        T, F, Q, x0, P0 = self._matrices()
        self._R = {"v": np.array([[p.sigma_v ** 2]]), "omega": np.array([[p.sigma_omega ** 2]]),
                   "z": np.array([[p.sigma_z ** 2]])}
        self._rates = {"v": p.rate_v, "omega": p.rate_omega, "z": p.rate_z}
        if p.filter_type == 0:
            f = ExtendedKalmanFilter(dim_x=5, dim_z=1, dim_u=1)
            f.x = x0.reshape(5, 1).copy()
            f.P = P0.copy()
            f.F = F
            f.Q = Q
            # control input: x_{k+1} = F x_k + B a_m,  B = [T, 0, 0, 0, 0]^T
            f.B = np.array([[T], [0.0], [0.0], [0.0], [0.0]])
        else:
            points = MerweScaledSigmaPoints(5, alpha=p.ukf_alpha, beta=p.ukf_beta, kappa=p.ukf_kappa)
            f = UnscentedKalmanFilter(dim_x=5, dim_z=1, dt=T, hx=_h_v, fx=_fx, points=points)
            f.x = x0.copy()
            f.P = P0.copy()
            f.Q = Q
            f.R = self._R["v"].copy()
        self.filter = f
        self.imm = self._make_imm(x0, P0) if p.sinkage_model in (1, 2, 3) else None
        self.z_initialised = p.z_init == 0
        self.last_K = {m: np.zeros(5) for m in _MEAS}

    def initial_state(self) -> np.ndarray:
        self._reset_filter()
        x = np.zeros(len(self.states))
        x[_K_EST:_P_PREV] = -1.0
        x[_K_P] = -1.0
        x[_FAN] = self.params.plenum_omega_fan0
        x[_PLATE] = self.params.vehicle_s0
        self._publish(x)
        return x

    # -- extra state ---------------------------------------------------------------------------
    def get_extra_state(self):
        return {"filter": _filter_arrays(self.filter), "last_K": copy.deepcopy(self.last_K),
                "imm": None if self.imm is None else _filter_arrays(self.imm),
                "z_initialised": self.z_initialised}

    def set_extra_state(self, state) -> None:
        if state is None:
            return
        _restore_arrays(self.filter, state["filter"])
        if self.imm is not None and state.get("imm") is not None:
            _restore_arrays(self.imm, state["imm"])
        self.z_initialised = bool(state.get("z_initialised", True))
        self.last_K = copy.deepcopy(state["last_K"])

    # -- the filter steps -------------------------------------------------------------------------
    def _predict(self, a_m: float, dz_p: float = 0.0) -> None:
        f = self.filter
        if self.params.filter_type == 0:
            # x^- = F x + B a_m ;  P^- = F P F^T + Q
            f.predict(u=np.array([[a_m]]))
        else:
            # sigma points through _fx, x^- = sum Wm chi, P^- = sum Wc (chi - x^-)(chi - x^-)^T + Q
            f.predict(a=a_m)
        # keep P symmetric against round-off
        f.P = 0.5 * (f.P + f.P.T)
        # the slip is confined to [slip_min, slip_max] (the projection after each update), so its
        # variance cannot exceed ((slip_max - slip_min) / 2)^2 (Popoviciu's inequality); while the
        # slip is unobservable (encoder gated, GNSS lost) the random walk would grow it past that.
        # Cap it by scaling row and column i: P <- D P D, D = diag(1, .., c / sigma_i, .., 1) (PSD kept)
        cap = 0.5 * (self.params.slip_max - self.params.slip_min)
        var_i = float(f.P[II, II])
        if var_i > cap * cap:
            d = cap / math.sqrt(var_i)
            f.P[II, :] *= d
            f.P[:, II] *= d
        if self.imm is not None:
            # mixing: x_0j = sum_i omega_ij x_i,  P_0j = sum_i omega_ij (P_i + (x_i - x_0j)(x_i - x_0j)^T);
            # then each model: x_j^- = F_j x_0j + B_j dz_p,  P_j^- = F_j P_0j F_j^T + Q_j
            # (B_j = 0 without the pressure input, sinkage_model 1)
            self.imm.predict(u=np.array([[dz_p]]) if self.params.sinkage_model in (2, 3) else None)

    def _update(self, m: str, z_m: float) -> float:
        if m == "z" and self.imm is not None:
            return self._update_imm(z_m)
        f = self.filter
        r = self.params.r_sprocket
        R = self._R[m]
        if self.params.filter_type == 0:
            H, h, args = {"v": (_H_v, _h_v, ()), "omega": (_H_omega, _h_omega, (r,)),
                          "z": (_H_z, _h_z, ())}[m]

            def hx(x, *a):
                return h(x, *a).reshape(1, 1)
            # y = z - h(x^-);  S = H P^- H^T + R;  K = P^- H^T S^-1;  x = x^- + K y;
            # P = (I - K H) P^- (I - K H)^T + K R K^T  (Joseph form, filterpy)
            f.update(np.array([[z_m]]), H, hx, R=R, args=args, hx_args=args)
        else:
            h = {"v": _h_v, "omega": lambda x: _h_omega(x, r), "z": _h_z}[m]
            # sequential updates: sigma points of the current (x, P)
            f.sigmas_f = f.points_fn.sigma_points(f.x, f.P)
            # Z = h(chi);  z^ = sum Wm Z;  S = sum Wc (Z - z^)^2 + R;  Pxz = sum Wc (chi - x)(Z - z^)
            # K = Pxz S^-1;  x = x + K (z - z^);  P = P - K S K^T
            f.update(np.array([z_m]), R=R, hx=h)
        f.P = 0.5 * (f.P + f.P.T)
        self.last_K[m] = np.ravel(f.K).copy()
        y = float(np.ravel(f.y)[0])
        S = float(np.ravel(f.S)[0])
        # NIS = y^T S^-1 y
        return y * y / S

    def _update_imm(self, z_m: float) -> float:
        """Ultrasonic update of the IMM; NIS of the moment-matched predicted mixture."""
        imm = self.imm
        R = float(self._R["z"][0, 0])
        cbar = imm.cbar / np.sum(imm.cbar)
        # predicted mixture (weights cbar): z^ = sum_j cbar_j z_j^-;  S = sum_j cbar_j (P_zz,j^- +
        # (z_j^- - z^)^2) + R;  y = z_m - z^
        zj = np.array([float(kf.x[0, 0]) for kf in imm.filters])
        Pj = np.array([float(kf.P[0, 0]) for kf in imm.filters])
        z_hat = float(np.dot(cbar, zj))
        S = float(np.dot(cbar, Pj + (zj - z_hat) ** 2)) + R
        y = z_m - z_hat
        # each model: y_j = z_m - H x_j^-;  S_j = H P_j^- H^T + R;  K_j = P_j^- H^T S_j^-1;
        # x_j = x_j^- + K_j y_j;  P_j = (I - K_j H) P_j^- (I - K_j H)^T + K_j R K_j^T;
        # Lambda_j = N(y_j; 0, S_j);  mu_j = cbar_j Lambda_j / sum_i cbar_i Lambda_i;
        # x = sum_j mu_j x_j;  P = sum_j mu_j (P_j + (x_j - x)(x_j - x)^T)
        imm.update(np.array([[z_m]]))
        K = np.zeros(5)
        for mu_j, kf in zip(imm.mu, imm.filters):
            K[[IZ, IZD]] += mu_j * np.ravel(kf.K)
        self.last_K["z"] = K
        # NIS = y^2 / S
        return y * y / S

    def _flow_balance(self, k: int, k_last: int, x: np.ndarray, u: np.ndarray) -> None:
        """Instant ``k`` of the flow balance (sinkage_model 3), in place on ``x``.

        The pressure change between the samples that arrived at instants ``k-1`` and ``k`` was
        driven by the command received at instant ``k - fan_cmd_lag`` (1 under Gauss-Seidel with
        the controller and the sensors before the estimator, 2 under Jacobi, where the pressure
        sample is a step older).  Update with the pair when both samples are valid and
        consecutive, then advance the fan and plate models over the period and keep this
        instant's command.
        """
        p = self.params
        pp = self.plenum
        T = 1.0 / p.rate
        p_now = float(u[8]) if u[9] > 0.5 and math.isfinite(u[8]) else None
        if k_last >= 0:
            dt = (k - k_last) * T
            pair = (p_now is not None and k - k_last == 1 and int(x[_K_P]) == k - 1 and x[_P_OK] > 0.5)
            s0 = float(x[_PLATE])
            s1 = s0
            if x[_P_OK] > 0.5:
                # plate springs, s' = a (q - s) with q = A_C p / (4 k_s), a = k_s / c_s, over the period,
                # exact for p linear between the two samples (held at the last one without a new sample):
                # s(t + dt) = q1 + (s - q0) e^{-a dt} - (q1 - q0) (1 - e^{-a dt}) / (a dt)
                a = p.vehicle_k_s / p.vehicle_c_s
                e = math.exp(-a * dt)
                q0 = p.A_C * float(x[_P_PREV]) / (4.0 * p.vehicle_k_s)
                q1 = p.A_C * p_now / (4.0 * p.vehicle_k_s) if pair else q0
                s1 = q1 + (s0 - q0) * e - (q1 - q0) * (1.0 - e) / (a * dt)
            lag = p.fan_cmd_lag
            if x[_CMD_N] >= lag:
                c = min(max(float(x[_CMD_1] if lag == 1 else x[_CMD_2]), 0.0), pp.omega_max)
                if pair and self.z_initialised:
                    x[_NIS_FLOW] = self._update_flow(x, c, float(x[_P_PREV]), p_now, s1, T)
                # fan lag, exact for the held command: omega(t + dt) = c + (omega - c) exp(-dt / tau_fan)
                x[_FAN] = c + (float(x[_FAN]) - c) * math.exp(-dt / pp.tau_fan)
            x[_PLATE] = s1
        if math.isfinite(u[10]):
            x[_CMD_2], x[_CMD_1] = x[_CMD_1], float(u[10])
            x[_CMD_N] = min(float(x[_CMD_N]) + 1.0, 2.0)

    def _update_flow(self, x: np.ndarray, c: float, p0: float, p1: float, s1: float, T: float) -> float:
        r"""The flow balance over one period as a sinkage-rate measurement of every IMM model.

        With the plate gap ``g = H0 - z + s`` the plenum's mass balance (plenum.py) is
        ``A_C (s' - z') = Q_fan(p, omega) - Q_leak(p, h(g)) - (V / n) d ln(p + p_atm)/dt``, so

        .. math::

            m = \frac{s_1 - s_0}{T} - \frac{Q_{fan}(\bar p, \omega_{1/2}) - \frac{V}{n T}
                \ln\frac{p_1 + p_{atm}}{p_0 + p_{atm}}}{A_C} - b
              = \dot z - \frac{Q_{leak}(\bar p, h(H_0 - z + s))}{A_C} + v,
            \qquad R = \sigma_{flow}^2 + (\sigma_{flow,gap}\, h'(g))^2

        (``p_bar`` the mean of the two samples, ``omega_1/2`` the fan model at mid-period, ``s_0``,
        ``s_1`` the plate model at the period's ends, ``b`` the bias estimate).  Each model gets an EKF update
        with ``H = [Q_leak h'(g) / (h A_C), 1]`` on ``[z, z_dot]``; the likelihoods re-weight the
        mode probabilities.  Returns the NIS of the moment-matched mixture.
        """
        p = self.params
        pp = self.plenum
        imm = self.imm
        s = float(x[_PLATE])
        # fan speed at mid-period (exact lag, command held)
        w_mid = c + (float(x[_FAN]) - c) * math.exp(-0.5 * T / pp.tau_fan)
        g_hat = p.vehicle_H0 - float(imm.x[0, 0]) + s
        # the plate's mean rate over the period
        s_dot = (s1 - s) / T
        pb = 0.5 * (p0 + p1)
        vol = p.A_C * (pp.h_i + max(g_hat, 0.0))
        # m = (s1 - s0)/T - [Q_fan - (V/n) d ln(p + p_atm)/dt] / A_C - b
        q_in = fan_flow(pb, w_mid, pp) - vol / pp.n_poly * math.log((p1 + pp.p_atm) / (p0 + pp.p_atm)) / T
        m = s_dot - q_in / p.A_C - float(x[_BIAS])
        n_models = len(imm.filters)
        lik, m_hat, S_all = np.ones(n_models), np.zeros(n_models), np.zeros(n_models)
        mu = imm.mu.copy()
        y_quiet = None
        for j, kf in enumerate(imm.filters):
            # the 2x2 algebra in floats (numpy's per-call cost dominates at this size)
            z_j, zd_j = float(kf.x[0, 0]), float(kf.x[1, 0])
            Pzz, Pzd, Pdd = float(kf.P[0, 0]), float(kf.P[0, 1]), float(kf.P[1, 1])
            g = p.vehicle_H0 - z_j + s
            # h'(g) = (1 + g / sqrt(g^2 + eps^2)) / 2
            dh = 0.5 * (1.0 + g / math.hypot(g, pp.gap_smooth))
            R = p.sigma_flow ** 2 + (p.sigma_flow_gap * dh) ** 2
            if p.flow_update == 0:
                # EKF: h(x) = z_dot - f(z), f(z) = Q_leak(p, h(H0 - z + s)) / A_C, linearised at x_j:
                # H = [-f'(z), 1] with -f'(z) = Q_leak h'(g) / (h A_C)  (Q_leak ~ h)
                hg = leak_gap(g, pp)
                f_mean = leakage_flow(pb, hg, pp) / p.A_C
                Hz = f_mean / hg * dh
                # P_xy = P H';  S = H P H' + R
                Pxy0, Pxy1 = Pzz * Hz + Pzd, Pzd * Hz + Pdd
                S = Hz * Pxy0 + Pxy1 + R
            else:
                # Gauss-Hermite: the moments of f(z) over z ~ N(z_j, P_zz) by quadrature, the rate linear
                # (Ito & Xiong 2000).  The leak gap has a kink where the plate meets the ground, so the
                # linearisation at the mean is overconfident while the sinkage is uncertain:
                # E f = sum w_i f(z_i);  C_zf = sum w_i (z_i - z)(f_i - E f);  V_f = sum w_i (f_i - E f)^2;
                # C_{z_dot f} = (P_{z z_dot} / P_zz) C_zf  (z_dot regressed on z, exact for a Gaussian)
                dz = math.sqrt(max(Pzz, 0.0)) * _GH_X
                fi = leakage_flow(pb, leak_gap(p.vehicle_H0 - z_j - dz + s, pp), pp) / p.A_C
                f_mean = float(_GH_W @ fi)
                df = fi - f_mean
                C_zf = float(_GH_W @ (dz * df))
                V_f = float(_GH_W @ (df * df))
                C_df = Pzd / Pzz * C_zf if Pzz > 0.0 else 0.0
                # S = Var(z_dot - f) + R;  P_xy = [Cov(z, z_dot - f), Cov(z_dot, z_dot - f)]
                S = Pdd + V_f - 2.0 * C_df + R
                Pxy0, Pxy1 = Pzd - C_zf, Pdd - C_df
            m_hat[j] = zd_j - f_mean
            y = m - m_hat[j]
            if j == QUIET:
                y_quiet = y
            # K = P_xy / S;  x = x + K y;  P = P - K S K'
            K0, K1 = Pxy0 / S, Pxy1 / S
            kf.x = np.array([[z_j + K0 * y], [zd_j + K1 * y]])
            P01 = Pzd - K0 * K1 * S
            kf.P = np.array([[Pzz - K0 * K0 * S, P01], [P01, Pdd - K1 * K1 * S]])
            S_all[j] = S
            # Lambda_j = N(y; 0, S)
            lik[j] = math.exp(-0.5 * y * y / S) / math.sqrt(2.0 * math.pi * S)
        if p.tau_flow_bias > 0.0 and mu[QUIET] > p.flow_bias_mu_min and y_quiet is not None:
            # b <- b + (T / tau_b) y_quiet: a low-pass of the flow innovation while the sinkage is at rest
            x[_BIAS] = float(x[_BIAS]) + T / p.tau_flow_bias * y_quiet
        imm.reweight(lik)
        # moment-matched predicted measurement: m^ = sum mu_j m^_j;  S = sum mu_j (S_j + (m^_j - m^)^2)
        mix = float(np.dot(mu, m_hat))
        S_mix = float(np.dot(mu, S_all + (m_hat - mix) ** 2))
        # NIS = (m - m^)^2 / S
        return (m - mix) ** 2 / S_mix

    def _initialise_z(self, z_m: float) -> None:
        """One-point initialisation from the first valid ultrasonic sample."""
        p = self.params
        # z = z_m, Var z = sigma_z^2;  z_dot = 0, Var z_dot = std_z_dot0^2;  no cross-covariance
        xz = np.array([[z_m], [0.0]])
        Pz = np.diag([p.sigma_z ** 2, p.std_z_dot0 ** 2])
        if self.imm is not None:
            for kf in self.imm.filters:
                kf.x = xz.copy()
                kf.P = Pz.copy()
            # the sample carries no information on the model (mu unchanged; the epoch is closed as one
            # without a sample):  x = sum_j mu_j x_j,  P = sum_j mu_j (P_j + (x_j - x)(x_j - x)^T)
            self.imm._compute_state_estimate()
        else:
            self._set_z_block(xz, Pz)
        self.z_initialised = True

    def _set_z_block(self, xz: np.ndarray, Pz: np.ndarray) -> None:
        """Write ``[z, z_dot]`` and its covariance into the 5-state filter, zero cross-covariance."""
        f = self.filter
        zs = slice(IZ, IZD + 1)  # [z, z_dot] are adjacent
        if f.x.ndim == 2:
            f.x[zs, 0] = xz[:, 0] if np.ndim(xz) == 2 else xz
        else:
            f.x[zs] = np.ravel(xz)
        P = f.P.copy()
        P[zs, :] = 0.0
        P[:, zs] = 0.0
        P[zs, zs] = 0.5 * (Pz + Pz.T)
        f.P = P

    def _publish(self, x: np.ndarray) -> None:
        f = self.filter
        xf = np.ravel(f.x)
        x[0:5] = xf
        x[5:10] = np.sqrt(np.maximum(np.diag(f.P), 0.0))
        x[_MU] = float(self.imm.mu[MANOEUVRE]) if self.imm is not None else 0.0

    @property
    def P(self) -> np.ndarray:
        """Covariance of the full state ``[v, i, z, z_dot, b]`` (a copy)."""
        return np.array(self.filter.P, dtype=float, copy=True)

    def update_discrete(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        T = 1.0 / p.rate
        # estimator instant k = floor((t - t0)/T + eps)
        k = math.floor((t - p.t0) / T + _EPS)
        k_last = int(x[_K_EST])
        if k <= k_last or k < 0:
            return x
        x = x.copy()
        n_pred = k - k_last if k_last >= 0 else k
        a_m = float(u[4]) if u[5] > 0.5 else float(np.ravel(self.filter.x)[IB])  # no IMU: a = b (v held)
        if p.sinkage_model == 3:
            self._flow_balance(k, k_last, x, u)
        dz_p = 0.0
        if p.sinkage_model in (2, 3) and u[9] > 0.5 and math.isfinite(u[8]):
            p_m = float(u[8])
            if x[_P_OK] > 0.5 and self.z_initialised:
                # quasi-static sinkage increment of the pressure change since the last valid sample:
                # dz = -A_C dp G(z) / ((W - A_C p) G'(z)), at the last combined sinkage estimate
                dz_p = pressure_sinkage_increment(float(self.imm.x[0, 0]), p_m, p_m - float(x[_P_PREV]), p)
            x[_P_PREV], x[_P_OK], x[_K_P] = p_m, 1.0, float(k)
        for j in range(n_pred):
            if j > 0 and self.imm is not None:
                self.imm.no_measurement()  # an instant passed without a sample: close its epoch
            self._predict(a_m, dz_p if j == 0 else 0.0)
        values = {"omega": (u[0], u[1]), "v": (u[2], u[3]), "z": (u[6], u[7])}
        z_epoch_closed = False  # every instant is one IMM epoch, closed by the update or without a sample
        for j, m in enumerate(_MEAS):
            # sample index of the newest sample that has arrived (transport delay input_delay)
            km = math.floor((t - p.t0 - p.input_delay) / (1.0 / self._rates[m]) + _EPS)
            if km > int(x[_K_EST + 1 + j]):
                x[_K_EST + 1 + j] = float(km)
                z_m, valid = values[m]
                if m == "omega" and abs(float(np.ravel(self.filter.x)[IV])) < p.v_min_encoder:
                    continue  # near standstill: slip ill-defined, the encoder would pin a wrong v
                if valid > 0.5 and math.isfinite(z_m):
                    if m == "z" and not self.z_initialised:
                        self._initialise_z(float(z_m))
                        continue
                    x[10 + j] = self._update(m, float(z_m))
                    z_epoch_closed = z_epoch_closed or m == "z"
                    # project the slip onto [slip_min, slip_max] (state constraint)
                    xf = self.filter.x
                    xi = float(np.ravel(xf)[II])
                    if not p.slip_min <= xi <= p.slip_max:
                        if xf.ndim == 2:
                            xf[II, 0] = min(max(xi, p.slip_min), p.slip_max)
                        else:
                            xf[II] = min(max(xi, p.slip_min), p.slip_max)
        if self.imm is not None:
            if not z_epoch_closed:
                self.imm.no_measurement()
            # the IMM's combined [z, z_dot] replaces the (decoupled) sinkage block of the EKF/UKF
            self._set_z_block(self.imm.x, self.imm.P)
        x[_K_EST] = float(k)
        self._publish(x)
        return x

    def outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.array(x[:_N_OUT], dtype=float)
