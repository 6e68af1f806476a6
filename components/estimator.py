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

(the cushion pressure is an input of the sinkage models 2 and 3, below, not a measurement update).

With GNSS lost, ``v`` and ``i`` enter only through the encoder's ratio ``v / (1 - i)``
while ``v`` drifts with the bias-corrupted accelerometer: the slip becomes unobservable
and ``slip_std`` grows.

Sinkage.  The block ``[z, z_dot]`` is linear and decoupled from ``[v, i, b]`` (F, Q and the
measurement Jacobians have no cross terms, P starts block-diagonal), so it can be estimated
by its own filter without approximation.  ``sinkage_model`` (default 2; the default system,
heactv.system.vehicle.scenario, uses 3):

``0``: the block stays in the EKF/UKF with the single white-noise-acceleration model above.

``1``: a filterpy ``IMMEstimator`` of two linear ``KalmanFilter`` on ``[z, z_dot]``, switching
by a Markov chain per estimator period (``M[i, j]`` = P(model j at k+1 | model i at k))::

    quiet       z_{k+1} = z_k + w_k, Var w = q_z_quiet T;  z_dot_{k+1} = 0     (sinkage at rest)
    manoeuvre   z_{k+1} = z_k + T z_dot_k, z_dot_{k+1} = z_dot_k; Q = q_z_manoeuvre [T^3/3 T^2/2; T^2/2 T]
    M = [[p_stay_quiet, 1 - p_stay_quiet], [1 - p_stay_manoeuvre, p_stay_manoeuvre]]

``2`` (the parameter's default): the same IMM, its quiet model driven by the measured cushion
pressure ``p_m`` through the quasi-static heave balance ``s G(z) = W - A_C p_m`` (soil stiffness
scale ``s`` unknown, :func:`track_load_shape`), whose differential at constant ``s`` is the input
(:func:`pressure_sinkage_increment`)::

    quiet       z_{k+1} = z_k + dz_p,k + w_k,   dz_p,k = -A_C (p_m,k - p_m,k-1) G(z_k) / ((W - A_C p_m,k) G'(z_k))

(``p_m,k-1``: the last valid pressure sample; ``dz_p = 0`` before the first one and while the
pressure is invalid).  The cushion controller raises the pressure when the sinkage grows, and
the plant's sinkage follows the load within the heave time constant (~0.2 s), so the changes
the cushion causes are explained instead of being absorbed by the random walk.

``3`` (the default system's): model 2 plus the plenum's mass balance as a measurement of the
sinkage rate every period (:meth:`Estimator._update_flow`)::

    m = (s_1 - s_0)/T - [Q_fan(p_bar, omega) - V/(n T) ln((p_1 + p_atm)/(p_0 + p_atm))] / A_C - b
      = z_dot - Q_leak(p_bar, h(H0 - z + s)) / A_C + v,   R = sigma_flow^2 + (sigma_flow_gap h'(g))^2

with the fan speed ``omega`` from the controller's ``fan_speed_cmd`` (an input) through the
plenum's fan lag, the plate compression ``s`` from the measured pressure through the plate
springs, and a low-pass bias ``b``; the estimator's copies of the plenum and plate parameters
are ``plenum_*`` and ``vehicle_*``.  Each IMM model is updated with the moments of the leakage
over its sinkage distribution (Gauss-Hermite, ``flow_update = 1``) or linearised (``0``), and
the likelihoods re-weight the mode probabilities.  The ground under the cushion sinks by
``z_g(p)`` (issue 16): on the base soil (``cushion_soil = 1``) or on the base soil times the
scale that balances the vehicle at rest at the sinkage in question (``2``,
:meth:`Estimator.soil_scale`), which holds at rest only, so ``flow_models``, ``flow_mu_min`` and
``flow_gate`` restrict the update to the quiet model, while it is the likelier one, inside a
validation gate (the default system's setting; docs/estimation.md).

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

What is saved (rollback).  Everything the next instant depends on is in one of two places, both
deep-copied by the FMU's get/set FMU state:

* the subsystem state ``x`` (:attr:`Estimator.states`, read and written by name): the outputs
  (the estimates, their standard deviations, each NIS, the mode probability, and the flow
  balance's bias, fan and plate models and the last command received), then the memory of the
  filter between instants: the last instant, each sensor's last sample index, the last valid
  pressure sample with its flag and instant, the command of two instants ago and the number of
  commands received;
* the extra state (:meth:`Estimator.get_extra_state`): the filter objects, i.e. every array of
  the EKF/UKF (x, P, the priors and posteriors, K, y, S, and for the UKF the sigma points and
  weights) and of the IMM (mu, M, cbar, omega, likelihood, its combined estimates and every array
  of both sub-filters), the last gains and the initialisation flag; :meth:`set_extra_state`
  restores them exactly.

An instant's intermediate values (the mixing, the quadrature nodes, the flow measurement, the
pressure increment) are local variables; the filter objects keep filterpy's own records of their
last step (priors, posteriors, K, y, S), which are saved with them.  The instance keeps nothing
else between calls but constants of the parameters, so a restored state gives bit-identical
results, also in a new instance.

Speed.  The filters are filterpy's objects, their generic predict/update replaced for this model
(EKF with sinkage_model 3: ~0.15 ms per sample instead of ~0.7 ms on the same machine;
benchmarks/estimator_cost.py): the EKF's P is block diagonal (``[v, i, b]`` and ``[z, z_dot]``,
its cross terms exact zeros), so :class:`_BlockEKF` predicts and updates the two blocks in
closed form, and the IMM (:class:`_SinkageIMM`) mixes, predicts and updates its 2-state models
in closed form; all on Python floats, written in place into the filter objects' arrays (numpy's
per-call cost on 2x2 and 5x5 arrays is many times the arithmetic).  The UKF keeps filterpy's
own predict and update.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import sys
from dataclasses import dataclass
from operator import mul

import numpy as np
from filterpy.kalman import (ExtendedKalmanFilter, IMMEstimator, KalmanFilter, MerweScaledSigmaPoints,
                             UnscentedKalmanFilter)

from ._params import Parameters, param
from ._subsystem import Signal, Subsystem
from .errors import HeactvError
from .plenum import PlenumParams, fan_flow, ground_sinkage, leak_gap, leakage_flow
from .terrain import TerrainParams, hydraulic_diameter, plate_contact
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
    flow_gate: float = param(0.0, "1", "Bar-Shalom, Li & Kirubarajan (2001), validation gate: NIS 9 is the 3-sigma "
                             "gate of one degree of freedom", low=0.0,
                             doc="a model's flow-balance update is skipped when its NIS y^2/S exceeds this (0: "
                                 "never); its likelihood still re-weights the modes (sinkage_model 3)")
    flow_models: int = param(0, "1", "docs/estimation.md, Sinkage model 3: the balance's soil scale holds at rest",
                             choices={0: "both models", 1: "the quiet model"},
                             doc="which IMM models the flow balance updates; both re-weight the modes by its "
                                 "likelihood (sinkage_model 3)")
    flow_mu_min: float = param(0.0, "1", "docs/estimation.md, Sinkage model 3: the balance's soil scale holds at "
                               "rest", low=0.0, high=1.0,
                               doc="the flow balance updates the models only while the quiet model's probability "
                                   "before the update is at least this (sinkage_model 3)")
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
    cushion_soil: int = param(1, "1", "issue 16: the terrain's ground under the cushion (terrain.plate_contact, "
                              "plenum.ground_sinkage)", choices={0: "not modelled (the model before issue 16)",
                                                                 1: "the base soil: z_g(p) and the plate's contact",
                                                                 2: "the base soil times the heave balance's scale"},
                              doc="sinkage_model 3: the ground under the cushion in the flow balance and the plate "
                                  "model: its sinkage under the cushion pressure (in the leakage gap) and the plate's "
                                  "soil contact load, on the base soil (1), on the base soil times the soil scale "
                                  "of the quasi-static heave balance at the estimate (2, :meth:`Estimator.soil_scale`; "
                                  "then also no pressure input while the plate bears on the soil), or neither (0)")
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
#: the range of the heave balance's soil scale (Estimator.soil_scale)
_SCALE_MIN, _SCALE_MAX = 0.2, 5.0
#: step of the forward difference of z_g(z), its slope across the flow update's nodes [m]
_DZ_G = 1e-4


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


def _omega_model(v: float, i: float, r: float) -> tuple[float, float, float]:
    """The encoder's measurement function and its Jacobian at ``(v, i)``: ``(h, dh/dv, dh/di)``."""
    c = max(1.0 - i, _ONE_MINUS_I_MIN)
    # omega_m = v / (r (1 - i));  d omega_m / d v = 1 / (r (1 - i));  d omega_m / d i = v / (r (1 - i)^2)
    # (0 where 1 - i is floored)
    return v / (r * c), 1.0 / (r * c), v / (r * c * c) if c > _ONE_MINUS_I_MIN else 0.0


def _gaussian_likelihood(y: float, S: float) -> float:
    """``N(y; 0, S)`` of a scalar innovation, at least the smallest normal float (filterpy's floor)."""
    # log N(y; 0, S) = -(y^2 / S + log(2 pi S)) / 2
    lik = math.exp(-0.5 * (y * y / S + math.log(2.0 * math.pi * S)))
    return lik if lik > 0.0 else sys.float_info.min


def _filter_arrays(f) -> dict:
    """Deep copy of every array and number a filterpy filter keeps (no callables).

    A list of filters (the IMM's ``filters``) is copied filter by filter.  Tuples are not state (the
    closed-form filters below keep their constant model in tuples).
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


class _ScalarLikelihood:
    """The likelihood of a filter's last scalar innovation ``y``, ``S``, evaluated when asked.

    filterpy caches it in private attributes reset by its own ``update`` (and evaluates ``log N``
    through ``scipy.stats.multivariate_normal``, ~40 us); the closed-form updates below write ``y``
    and ``S`` in place, so these properties read them every time.
    """

    @property
    def log_likelihood(self) -> float:
        y = float(self.y[0, 0])
        S = float(self.S[0, 0])
        # log N(y; 0, S) = -(y^2 / S + log(2 pi S)) / 2
        return -0.5 * (y * y / S + math.log(2.0 * math.pi * S))

    @property
    def likelihood(self) -> float:
        return _gaussian_likelihood(float(self.y[0, 0]), float(self.S[0, 0]))

    @property
    def mahalanobis(self) -> float:
        # sqrt(y^T S^-1 y)
        return abs(float(self.y[0, 0])) / math.sqrt(float(self.S[0, 0]))


def _joseph3(p00, p01, p02, p11, p12, p22, h0, h1, h2, R):
    """Scalar Kalman update of a symmetric 3x3 covariance block (Joseph form, symmetrised).

    Returns ``(K, S, SI, P)`` with ``K`` and the upper triangle of ``P`` as tuples."""
    # P H^T
    t0 = p00 * h0 + p01 * h1 + p02 * h2
    t1 = p01 * h0 + p11 * h1 + p12 * h2
    t2 = p02 * h0 + p12 * h1 + p22 * h2
    # S = H P H^T + R;  K = P H^T S^-1
    S = h0 * t0 + h1 * t1 + h2 * t2 + R
    SI = 1.0 / S
    k0, k1, k2 = t0 * SI, t1 * SI, t2 * SI
    # A = I - K H
    a00, a01, a02 = 1.0 - k0 * h0, -k0 * h1, -k0 * h2
    a10, a11, a12 = -k1 * h0, 1.0 - k1 * h1, -k1 * h2
    a20, a21, a22 = -k2 * h0, -k2 * h1, 1.0 - k2 * h2
    # B = A P
    b00 = a00 * p00 + a01 * p01 + a02 * p02
    b01 = a00 * p01 + a01 * p11 + a02 * p12
    b02 = a00 * p02 + a01 * p12 + a02 * p22
    b10 = a10 * p00 + a11 * p01 + a12 * p02
    b11 = a10 * p01 + a11 * p11 + a12 * p12
    b12 = a10 * p02 + a11 * p12 + a12 * p22
    b20 = a20 * p00 + a21 * p01 + a22 * p02
    b21 = a20 * p01 + a21 * p11 + a22 * p12
    b22 = a20 * p02 + a21 * p12 + a22 * p22
    # P = A P A^T + K R K^T, then (P + P^T) / 2
    r0, r1, r2 = k0 * R, k1 * R, k2 * R
    n00 = b00 * a00 + b01 * a01 + b02 * a02 + r0 * k0
    n11 = b10 * a10 + b11 * a11 + b12 * a12 + r1 * k1
    n22 = b20 * a20 + b21 * a21 + b22 * a22 + r2 * k2
    n01 = 0.5 * ((b00 * a10 + b01 * a11 + b02 * a12 + r0 * k1) + (b10 * a00 + b11 * a01 + b12 * a02 + r1 * k0))
    n02 = 0.5 * ((b00 * a20 + b01 * a21 + b02 * a22 + r0 * k2) + (b20 * a00 + b21 * a01 + b22 * a02 + r2 * k0))
    n12 = 0.5 * ((b10 * a20 + b11 * a21 + b12 * a22 + r1 * k2) + (b20 * a10 + b21 * a11 + b22 * a12 + r2 * k1))
    return (k0, k1, k2), S, SI, (n00, n01, n02, n11, n12, n22)


def _joseph2(p00, p01, p10, p11, h0, h1, R):
    """Scalar Kalman update of a 2x2 covariance (Joseph form, not symmetrised).

    Returns ``(K, S, SI, P)`` with ``K`` and ``P`` (row by row) as tuples."""
    # P H^T
    t0 = p00 * h0 + p01 * h1
    t1 = p10 * h0 + p11 * h1
    # S = H P H^T + R;  K = P H^T S^-1
    S = h0 * t0 + h1 * t1 + R
    SI = 1.0 / S
    k0, k1 = t0 * SI, t1 * SI
    # A = I - K H
    a00, a01, a10, a11 = 1.0 - k0 * h0, -k0 * h1, -k1 * h0, 1.0 - k1 * h1
    # B = A P
    b00, b01 = a00 * p00 + a01 * p10, a00 * p01 + a01 * p11
    b10, b11 = a10 * p00 + a11 * p10, a10 * p01 + a11 * p11
    # P = A P A^T + K R K^T
    r0, r1 = k0 * R, k1 * R
    return (k0, k1), S, SI, (b00 * a00 + b01 * a01 + r0 * k0, b00 * a10 + b01 * a11 + r0 * k1,
                             b10 * a00 + b11 * a01 + r1 * k0, b10 * a10 + b11 * a11 + r1 * k1)


class _BlockEKF(_ScalarLikelihood, ExtendedKalmanFilter):
    """filterpy's ExtendedKalmanFilter for this process model, predict and scalar update in closed form.

    ``F`` is the identity but ``F[v, b]`` and ``F[z, z_dot]``, ``B`` acts on ``v`` only, and ``Q`` and
    every measurement Jacobian have no terms between ``[v, i, b]`` and ``[z, z_dot]``: P starts
    block diagonal and stays so (its cross terms are exact zeros), so each block is predicted and
    updated on its own, on Python floats.  The state is filterpy's arrays (x, P, x_prior, P_prior,
    K, y, S, SI, z, x_post, P_post), written in place; P stays exactly symmetric.
    """

    #: the two blocks of P
    BLOCK_VIB, BLOCK_Z = (IV, II, IB), (IZ, IZD)

    def __init__(self, x0: np.ndarray, P0: np.ndarray, F: np.ndarray, Q: np.ndarray, B: np.ndarray):
        super().__init__(dim_x=5, dim_z=1, dim_u=1)
        F_expected = np.eye(5)
        F_expected[IV, IB], F_expected[IZ, IZD] = F[IV, IB], F[IZ, IZD]
        B_expected = np.zeros((5, 1))
        B_expected[IV, 0] = B[IV, 0]
        blocks = np.zeros((5, 5), dtype=bool)
        for blk in (self.BLOCK_VIB, self.BLOCK_Z):
            blocks[np.ix_(blk, blk)] = True
        if (not np.array_equal(F, F_expected) or not np.array_equal(B, B_expected) or np.any(Q[~blocks] != 0.0)
                or not np.array_equal(Q, Q.T) or np.any(P0[~blocks] != 0.0)):
            raise HeactvError("_BlockEKF: F, Q, B or P0 does not have the block structure of the estimator's model")
        self.x = np.array(x0, dtype=float).reshape(5, 1)
        self.P = 0.5 * (P0 + P0.T)
        self.F, self.Q, self.B = F.copy(), Q.copy(), B.copy()
        self.z = np.zeros((1, 1))
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        q = Q.tolist()
        # the constant model (a tuple: constants, not state)
        self._model = (float(F[IV, IB]), float(F[IZ, IZD]), float(B[IV, 0]),
                       tuple(tuple(q[r][c] for r, c in ((IV, IV), (IV, II), (IV, IB), (II, II), (II, IB), (IB, IB)))),
                       (q[IZ][IZ], q[IZ][IZD], q[IZD][IZD]))

    def predict(self, u: float = 0.0) -> None:
        """Prior from the accelerometer reading ``u`` (a float)."""
        F_vb, F_zd, B_v, (q_vv, q_vi, q_vb, q_ii, q_ib, q_bb), (q_zz, q_zd, q_dd) = self._model
        x, P = self.x, self.P
        xl, Pl = x.tolist(), P.tolist()
        v, z, zd, b = xl[IV][0], xl[IZ][0], xl[IZD][0], xl[IB][0]
        p_vv, p_vi, p_vb = Pl[IV][IV], Pl[IV][II], Pl[IV][IB]
        p_ii, p_ib, p_bb = Pl[II][II], Pl[II][IB], Pl[IB][IB]
        p_zz, p_zd, p_dd = Pl[IZ][IZ], Pl[IZ][IZD], Pl[IZD][IZD]
        # x^- = F x + B u:  v^- = v + F_vb b + B_v a_m;  z^- = z + F_zd z_dot
        x[IV, 0] = (v + F_vb * b) + B_v * u
        x[IZ, 0] = z + F_zd * zd
        # P^- = F P F^T + Q.  Block [v, i, b]: (F P)_v. = P_v. + F_vb P_b. (other rows unchanged), then
        # (F P F^T)_.v = (F P)_.v + F_vb (F P)_.b (other columns unchanged)
        f_vv, f_vi, f_vb = p_vv + F_vb * p_vb, p_vi + F_vb * p_ib, p_vb + F_vb * p_bb
        P[IV, IV] = f_vv + F_vb * f_vb + q_vv
        P[IV, II] = P[II, IV] = f_vi + q_vi
        P[IV, IB] = P[IB, IV] = f_vb + q_vb
        P[II, II] = p_ii + q_ii
        P[II, IB] = P[IB, II] = p_ib + q_ib
        P[IB, IB] = p_bb + q_bb
        # block [z, z_dot]: (F P)_z. = P_z. + F_zd P_zd.;  (F P F^T)_.z = (F P)_.z + F_zd (F P)_.zd
        f_zz, f_zd = p_zz + F_zd * p_zd, p_zd + F_zd * p_dd
        P[IZ, IZ] = f_zz + F_zd * f_zd + q_zz
        P[IZ, IZD] = P[IZD, IZ] = f_zd + q_zd
        P[IZD, IZD] = p_dd + q_dd
        self.x_prior[...] = x
        self.P_prior[...] = P

    def update_scalar(self, z_m: float, hx: float, H: tuple[float, ...], R: float) -> tuple[float, float]:
        """Update with the scalar measurement ``z_m``, predicted ``hx``, Jacobian row ``H`` (5 floats,
        non-zero in one block only), noise variance ``R``; returns the innovation and its variance."""
        x, P, K = self.x, self.P, self.K
        xl, Pl = x.tolist(), P.tolist()
        # y = z - h(x^-)
        y = z_m - hx
        # S = H P^- H^T + R;  K = P^- H^T S^-1;  P = (I - K H) P^- (I - K H)^T + K R K^T  (Joseph form, as
        # filterpy), then (P + P^T) / 2;  x = x^- + K y  (in the block of H)
        if H[IZ] == 0.0 and H[IZD] == 0.0:
            (k0, k1, k2), S, SI, (n00, n01, n02, n11, n12, n22) = _joseph3(
                Pl[IV][IV], Pl[IV][II], Pl[IV][IB], Pl[II][II], Pl[II][IB], Pl[IB][IB], H[IV], H[II], H[IB], R)
            x[IV, 0], x[II, 0], x[IB, 0] = xl[IV][0] + k0 * y, xl[II][0] + k1 * y, xl[IB][0] + k2 * y
            K[IV, 0], K[II, 0], K[IB, 0], K[IZ, 0], K[IZD, 0] = k0, k1, k2, 0.0, 0.0
            P[IV, IV], P[II, II], P[IB, IB] = n00, n11, n22
            P[IV, II] = P[II, IV] = n01
            P[IV, IB] = P[IB, IV] = n02
            P[II, IB] = P[IB, II] = n12
        elif H[IV] == 0.0 and H[II] == 0.0 and H[IB] == 0.0:
            (k0, k1), S, SI, (n00, n01, n10, n11) = _joseph2(Pl[IZ][IZ], Pl[IZ][IZD], Pl[IZD][IZ], Pl[IZD][IZD],
                                                             H[IZ], H[IZD], R)
            x[IZ, 0], x[IZD, 0] = xl[IZ][0] + k0 * y, xl[IZD][0] + k1 * y
            K[IV, 0], K[II, 0], K[IB, 0], K[IZ, 0], K[IZD, 0] = 0.0, 0.0, 0.0, k0, k1
            P[IZ, IZ], P[IZD, IZD] = n00, n11
            P[IZ, IZD] = P[IZD, IZ] = 0.5 * (n01 + n10)
        else:
            raise HeactvError("_BlockEKF.update_scalar: the Jacobian couples [v, i, b] and [z, z_dot]")
        self.y[0, 0], self.S[0, 0], self.SI[0, 0], self.z[0, 0] = y, S, SI, z_m
        self.x_post[...] = x
        self.P_post[...] = P
        return y, S

    def set_block_z(self, z: float, z_dot: float, P_zz: float, P_zd: float, P_dz: float, P_dd: float) -> None:
        """Replace ``[z, z_dot]`` and its covariance (symmetrised); the cross terms stay zero."""
        x, P = self.x, self.P
        x[IZ, 0], x[IZD, 0] = z, z_dot
        P[IZ, IZ], P[IZD, IZD] = P_zz, P_dd
        P[IZ, IZD] = P[IZD, IZ] = 0.5 * (P_zd + P_dz)


class _ScalarKF(_ScalarLikelihood, KalmanFilter):
    """filterpy's KalmanFilter (2 states, the scalar ultrasonic ``z_m = H x``), a model of the IMM,
    which predicts and updates it in closed form (:class:`_SinkageIMM`)."""

    def state(self) -> tuple[float, float, float, float, float, float]:
        """``(x_0, x_1, P_00, P_01, P_10, P_11)`` as floats."""
        (x0,), (x1,) = self.x.tolist()
        (p00, p01), (p10, p11) = self.P.tolist()
        return x0, x1, p00, p01, p10, p11

    def set_state(self, x0: float, x1: float, p00: float, p01: float, p10: float, p11: float) -> None:
        """Write ``x`` and ``P`` in place."""
        x, P = self.x, self.P
        x[0, 0], x[1, 0] = x0, x1
        P[0, 0], P[0, 1], P[1, 0], P[1, 1] = p00, p01, p10, p11


class _SinkageIMM(IMMEstimator):
    """filterpy's IMMEstimator of the two 2-state sinkage models, its epoch in closed form, plus the
    epoch without a measurement and further measurements of a closed epoch.

    ``predict`` mixes with the mixing probabilities of the last epoch and predicts both models,
    ``update`` closes an epoch with an ultrasonic sample, :meth:`no_measurement` closes it without
    one (every model's likelihood 1: Bar-Shalom, Li & Kirubarajan 2001, the IMM cycle, so the Markov
    chain advances once per estimator period whether or not a sample arrives) and :meth:`reweight`
    applies a further measurement whose model updates the caller made.  The same equations as
    filterpy's, on floats; every array (mu, cbar, omega, likelihood, x, P, x_prior, P_prior, x_post,
    P_post and the models' x, P, x_prior, P_prior, K, y, S, SI, z, x_post, P_post) is written in
    place.  The models' F, Q, B, H, R and M are read once here (constants).
    """

    def __init__(self, filters: list[_ScalarKF], mu: np.ndarray, M: np.ndarray):
        if len(filters) != 2 or any(f.dim_x != 2 or f.dim_z != 1 for f in filters):
            raise HeactvError("_SinkageIMM: two models of 2 states with a scalar measurement")
        super().__init__(filters, mu, M)
        for f in filters:
            f.z = np.zeros((1, 1))
        # constants (tuples: not state): per model (F, Q, B or None, H, R), row by row; the transition matrix
        self._models = tuple((tuple(f.F.ravel().tolist()), tuple(f.Q.ravel().tolist()),
                              None if f.B is None else tuple(f.B.ravel().tolist()),
                              tuple(f.H.ravel().tolist()), float(f.R[0, 0])) for f in filters)
        self._M = tuple(np.asarray(M, dtype=float).ravel().tolist())

    def estimate(self) -> tuple[float, float, float, float, float, float]:
        """The combined ``(x_0, x_1, P_00, P_01, P_10, P_11)`` as floats."""
        (x0,), (x1,) = self.x.tolist()
        (p00, p01), (p10, p11) = self.P.tolist()
        return x0, x1, p00, p01, p10, p11

    def _combine(self, w0: float, w1: float, a: tuple, b: tuple, post: bool = True) -> None:
        """The combined estimate of the model states ``a``, ``b`` (as :meth:`_ScalarKF.state`) with the
        weights ``w0``, ``w1`` into x, P (and x_post, P_post)."""
        a0, a1, a2, a3, a4, a5 = a
        b0, b1, b2, b3, b4, b5 = b
        # x = sum_j w_j x_j
        x0, x1 = a0 * w0 + b0 * w1, a1 * w0 + b1 * w1
        # P = sum_j w_j (P_j + (x_j - x)(x_j - x)^T)
        ya0, ya1, yb0, yb1 = a0 - x0, a1 - x1, b0 - x0, b1 - x1
        x, P = self.x, self.P
        x[0, 0], x[1, 0] = x0, x1
        P[0, 0] = w0 * (ya0 * ya0 + a2) + w1 * (yb0 * yb0 + b2)
        P[0, 1] = w0 * (ya0 * ya1 + a3) + w1 * (yb0 * yb1 + b3)
        P[1, 0] = w0 * (ya1 * ya0 + a4) + w1 * (yb1 * yb0 + b4)
        P[1, 1] = w0 * (ya1 * ya1 + a5) + w1 * (yb1 * yb1 + b5)
        if post:
            self.x_post[...] = x
            self.P_post[...] = P

    def _close(self, mu0: float, mu1: float, a: tuple | None = None, b: tuple | None = None) -> None:
        """Store the mode probabilities, their mixing probabilities and the combined estimate (``a``,
        ``b``: the models' states if the caller has them)."""
        M00, M01, M10, M11 = self._M
        # cbar_j = sum_i M_ij mu_i
        c0, c1 = mu0 * M00 + mu1 * M10, mu0 * M01 + mu1 * M11
        # omega_ij = M_ij mu_i / cbar_j
        om = self.omega
        om[0, 0], om[0, 1], om[1, 0], om[1, 1] = M00 * mu0 / c0, M01 * mu0 / c1, M10 * mu1 / c0, M11 * mu1 / c1
        self.mu[0], self.mu[1] = mu0, mu1
        self.cbar[0], self.cbar[1] = c0, c1
        f0, f1 = self.filters
        self._combine(mu0, mu1, a or f0.state(), b or f1.state())

    def predict(self, u: float | None = None) -> tuple[tuple, tuple]:
        """Mixing, then both models' priors (``u``: the input of the models with a ``B``); returns the
        priors (as :meth:`_ScalarKF.state`)."""
        f0, f1 = self.filters
        a0, a1, a2, a3, a4, a5 = f0.state()
        b0, b1, b2, b3, b4, b5 = f1.state()
        (w00, w01), (w10, w11) = self.omega.tolist()
        priors = []
        for f, ((f00, f01, f10, f11), Q, B, _, _), wa, wb in ((f0, self._models[0], w00, w10),
                                                              (f1, self._models[1], w01, w11)):
            # mixing: x_0j = sum_i omega_ij x_i;  P_0j = sum_i omega_ij (P_i + (x_i - x_0j)(x_i - x_0j)^T)
            m0, m1 = a0 * wa + b0 * wb, a1 * wa + b1 * wb
            ya0, ya1, yb0, yb1 = a0 - m0, a1 - m1, b0 - m0, b1 - m1
            c00 = wa * (ya0 * ya0 + a2) + wb * (yb0 * yb0 + b2)
            c01 = wa * (ya0 * ya1 + a3) + wb * (yb0 * yb1 + b3)
            c10 = wa * (ya1 * ya0 + a4) + wb * (yb1 * yb0 + b4)
            c11 = wa * (ya1 * ya1 + a5) + wb * (yb1 * yb1 + b5)
            # x_j^- = F_j x_0j + B_j u
            x0, x1 = f00 * m0 + f01 * m1, f10 * m0 + f11 * m1
            if B is not None and u is not None:
                x0, x1 = x0 + B[0] * u, x1 + B[1] * u
            # P_j^- = F_j P_0j F_j^T + Q_j
            g00, g01 = f00 * c00 + f01 * c10, f00 * c01 + f01 * c11
            g10, g11 = f10 * c00 + f11 * c10, f10 * c01 + f11 * c11
            prior = (x0, x1, g00 * f00 + g01 * f01 + Q[0], g00 * f10 + g01 * f11 + Q[1],
                     g10 * f00 + g11 * f01 + Q[2], g10 * f10 + g11 * f11 + Q[3])
            f.set_state(*prior)
            f.x_prior[...] = f.x
            f.P_prior[...] = f.P
            priors.append(prior)
        # the combined prior with the last mode probabilities (filterpy's x_prior, P_prior)
        mu0, mu1 = self.mu.tolist()
        self._combine(mu0, mu1, priors[0], priors[1], post=False)
        self.x_prior[...] = self.x
        self.P_prior[...] = self.P
        return priors[0], priors[1]

    def update(self, z: float) -> None:
        """Close the epoch with the scalar measurement ``z`` of both models."""
        posts, lik = [], []
        for f, (_, _, _, (h0, h1), R) in zip(self.filters, self._models):
            x0, x1, p00, p01, p10, p11 = f.state()
            # y_j = z - H x_j^-
            y = z - (h0 * x0 + h1 * x1)
            # S_j = H P_j^- H^T + R;  K_j = P_j^- H^T S_j^-1;  P_j = (I - K_j H) P_j^- (I - K_j H)^T + K_j R K_j^T
            (k0, k1), S, SI, Pn = _joseph2(p00, p01, p10, p11, h0, h1, R)
            # x_j = x_j^- + K_j y_j
            post = (x0 + k0 * y, x1 + k1 * y) + Pn
            f.set_state(*post)
            f.K[0, 0], f.K[1, 0] = k0, k1
            f.y[0, 0], f.S[0, 0], f.SI[0, 0], f.z[0, 0] = y, S, SI, z
            f.x_post[...] = f.x
            f.P_post[...] = f.P
            posts.append(post)
            # Lambda_j = N(y_j; 0, S_j)
            lik.append(_gaussian_likelihood(y, S))
        self.likelihood[0], self.likelihood[1] = lik
        # mu_j = cbar_j Lambda_j / sum_i cbar_i Lambda_i
        c0, c1 = self.cbar.tolist()
        mu0, mu1 = c0 * lik[0], c1 * lik[1]
        total = mu0 + mu1
        self._close(mu0 / total, mu1 / total, posts[0], posts[1])

    def no_measurement(self, a: tuple | None = None, b: tuple | None = None) -> None:
        """Close the epoch without a measurement: mu_j = cbar_j / sum_i cbar_i (every Lambda = 1) (``a``,
        ``b``: the models' states, if the caller has them)."""
        c0, c1 = self.cbar.tolist()
        total = c0 + c1
        self._close(c0 / total, c1 / total, a, b)

    def reweight(self, likelihood: tuple[float, float], a: tuple | None = None, b: tuple | None = None) -> None:
        """A further measurement of the closed epoch (its models already updated by the caller; ``a``,
        ``b``: their posteriors, as :meth:`_ScalarKF.state`)."""
        # mu_j = mu_j Lambda_j / sum_i mu_i Lambda_i  (sequential measurements multiply the likelihoods)
        mu0, mu1 = self.mu.tolist()
        mu0, mu1 = mu0 * max(likelihood[0], 1e-300), mu1 * max(likelihood[1], 1e-300)
        total = mu0 + mu1
        self._close(mu0 / total, mu1 / total, a, b)

    def reset_models(self, x0: float, x1: float, p00: float, p01: float, p10: float, p11: float) -> None:
        """Set both models to the same estimate; the combined estimate follows (mu unchanged)."""
        s = (x0, x1, p00, p01, p10, p11)
        for f in self.filters:
            f.set_state(*s)
        mu0, mu1 = self.mu.tolist()
        self._combine(mu0, mu1, s, s, post=False)


#: Gauss-Hermite nodes and weights (probabilists', normalised to sum 1) of the flow update
_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(9)
_GH_W = _GH_W / np.sum(_GH_W)
_GH_XL, _GH_WL, _GH_WXL = tuple(_GH_X.tolist()), tuple(_GH_W.tolist()), tuple((_GH_W * _GH_X).tolist())

#: the scalar measurements, in the order they are processed
_MEAS = ("v", "omega", "z")


class Estimator(Subsystem):
    """EKF/UKF fusing GNSS speed, encoder, ultrasonic sinkage and the accelerometer; IMM sinkage."""

    params_class = EstimatorParams
    continuous = False  # a discrete filter: no Runge-Kutta stages (its derivatives are zero)
    outputs = (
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
    )
    #: the outputs, then the filter's memory between instants (not outputs)
    states = outputs + (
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
    feedthrough = {}
    _N_OUT = len(outputs)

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
        # the cushion plate's footprint on the ground under the cushion (terrain.plate_contact)
        self._A_ac = self.plenum.L_C_len * self.plenum.B_C
        self._D_hc = hydraulic_diameter(self.plenum.B_C, self.plenum.L_C_len)
        # constants of the parameters
        self._T = 1.0 / p.rate
        # the heave balance's soil scale (soil_scale), scalar: G(z) = (g1 z + g0)(k_p z + a_t z^2)
        # (track_load_shape) and the base soil's Wong law on the cushion footprint k_p d + a_c d^2
        th = math.radians(p.track_theta)
        D_h = 4.0 * p.track_B * p.track_L_YZ / (2.0 * (p.track_L_YZ + p.track_B))
        self._a_c = 4.0 * p.soil_m_m / self._D_hc
        #: (g1, g0, a_t, k_p, a_c, W, A_C, H0, the floor of the track load)
        self._balance = (2.0 * p.track_B * math.cos(th) / math.sin(th),
                         2.0 * p.track_B * (p.track_L_YZ + p.track_R_rs * math.sin(th)), 4.0 * p.soil_m_m / D_h,
                         p.soil_k_p, self._a_c, p.W, p.A_C, p.vehicle_H0, _LOAD_MIN_FRACTION * p.W)
        #: per scalar measurement: (name, period, input of the value, input of its flag, state of the last
        #: sample index, state of the NIS), in the order of _MEAS
        self._meas = tuple((m, 1.0 / rate, _U[f"{src}_meas"], _U[f"{src}_valid"], _X[f"k_{m}"], _X[f"nis_{m}"])
                           for m, src, rate in (("v", "v", p.rate_v), ("omega", "omega_sprocket", p.rate_omega),
                                                ("z", "z", p.rate_z)))
        self._R = {"v": p.sigma_v ** 2, "omega": p.sigma_omega ** 2, "z": p.sigma_z ** 2}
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
        if p.filter_type == 0:
            # control input: x_{k+1} = F x_k + B a_m,  B = [T, 0, 0, 0, 0]^T
            f = _BlockEKF(x0, P0, F, Q, np.array([[T], [0.0], [0.0], [0.0], [0.0]]))
        else:
            points = MerweScaledSigmaPoints(5, alpha=p.ukf_alpha, beta=p.ukf_beta, kappa=p.ukf_kappa)
            f = UnscentedKalmanFilter(dim_x=5, dim_z=1, dt=T, hx=_h_v, fx=_fx, points=points)
            f.x = x0.copy()
            f.P = P0.copy()
            f.Q = Q
            f.R = np.array([[self._R["v"]]])
        self.filter = f
        self.imm = self._make_imm(x0, P0) if p.sinkage_model in (1, 2, 3) else None
        self.z_initialised = p.z_init == 0
        self.last_K = {m: np.zeros(5) for m in _MEAS}

    def initial_state(self) -> np.ndarray:
        self._reset_filter()
        x = super().initial_state()  # each state's start: -1 for the indices, 0 for the rest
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
    def _filter_value(self, i: int) -> float:
        """Component ``i`` of the EKF/UKF estimate."""
        x = self.filter.x
        return float(x[i, 0] if x.ndim == 2 else x[i])

    def _predict(self, a_m: float, dz_p: float = 0.0) -> tuple:
        """Prior of the filter and of the IMM's models; returns the models' priors (``()`` without the IMM)."""
        f = self.filter
        p = self.params
        if p.filter_type == 0:
            # x^- = F x + B a_m ;  P^- = F P F^T + Q  (stays exactly symmetric)
            f.predict(a_m)
        else:
            # sigma points through _fx, x^- = sum Wm chi, P^- = sum Wc (chi - x^-)(chi - x^-)^T + Q
            f.predict(a=a_m)
            # keep P symmetric against round-off
            f.P = 0.5 * (f.P + f.P.T)
        # the slip is confined to [slip_min, slip_max] (the projection after each update), so its
        # variance cannot exceed ((slip_max - slip_min) / 2)^2 (Popoviciu's inequality); while the
        # slip is unobservable (encoder gated, GNSS lost) the random walk would grow it past that.
        # Cap it by scaling row and column i: P <- D P D, D = diag(1, .., c / sigma_i, .., 1) (PSD kept)
        cap = 0.5 * (p.slip_max - p.slip_min)
        var_i = float(f.P[II, II])
        if var_i > cap * cap:
            d = cap / math.sqrt(var_i)
            f.P[II, :] *= d
            f.P[:, II] *= d
        if self.imm is not None:
            # mixing: x_0j = sum_i omega_ij x_i,  P_0j = sum_i omega_ij (P_i + (x_i - x_0j)(x_i - x_0j)^T);
            # then each model: x_j^- = F_j x_0j + B_j dz_p,  P_j^- = F_j P_0j F_j^T + Q_j
            # (B_j = 0 without the pressure input, sinkage_model 1)
            return self.imm.predict(dz_p if p.sinkage_model in (2, 3) else None)
        return ()

    def _update(self, m: str, z_m: float) -> float:
        """Update with the scalar measurement ``m`` (``"v"``, ``"omega"``, ``"z"``); returns its NIS."""
        if m == "z" and self.imm is not None:
            return self._update_imm(z_m)
        f = self.filter
        R = self._R[m]
        if self.params.filter_type == 0:
            xl = f.x.tolist()
            H = [0.0] * 5
            if m == "v":
                # v_m = v:  H = [1, 0, 0, 0, 0]
                h, H[IV] = xl[IV][0], 1.0
            elif m == "omega":
                # omega_m = v / (r (1 - i)):  H = [d/dv, d/di, 0, 0, 0]
                h, H[IV], H[II] = _omega_model(xl[IV][0], xl[II][0], self.params.r_sprocket)
            else:
                # z_m = z:  H = [0, 0, 1, 0, 0]
                h, H[IZ] = xl[IZ][0], 1.0
            # y = z - h(x^-);  S = H P^- H^T + R;  K = P^- H^T S^-1;  x = x^- + K y;
            # P = (I - K H) P^- (I - K H)^T + K R K^T  (Joseph form, filterpy), symmetrised
            y, S = f.update_scalar(z_m, h, H, R)
            self.last_K[m] = f.K[:, 0].copy()
        else:
            r = self.params.r_sprocket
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
        R = self._R["z"]
        c0, c1 = imm.cbar.tolist()
        total = c0 + c1
        c0, c1 = c0 / total, c1 / total
        f0, f1 = imm.filters
        z0, _, P0, _, _, _ = f0.state()
        z1, _, P1, _, _, _ = f1.state()
        # predicted mixture (weights cbar / sum cbar): z^ = sum_j cbar_j z_j^-;  S = sum_j cbar_j (P_zz,j^- +
        # (z_j^- - z^)^2) + R;  y = z_m - z^
        z_hat = c0 * z0 + c1 * z1
        S = c0 * (P0 + (z0 - z_hat) ** 2) + c1 * (P1 + (z1 - z_hat) ** 2) + R
        y = z_m - z_hat
        # each model: y_j = z_m - H x_j^-;  S_j = H P_j^- H^T + R;  K_j = P_j^- H^T S_j^-1;
        # x_j = x_j^- + K_j y_j;  P_j = (I - K_j H) P_j^- (I - K_j H)^T + K_j R K_j^T;
        # Lambda_j = N(y_j; 0, S_j);  mu_j = cbar_j Lambda_j / sum_i cbar_i Lambda_i;
        # x = sum_j mu_j x_j;  P = sum_j mu_j (P_j + (x_j - x)(x_j - x)^T)
        imm.update(z_m)
        # the combined gain: K = sum_j mu_j K_j on [z, z_dot]
        mu0, mu1 = imm.mu.tolist()
        (k00,), (k01,) = f0.K.tolist()
        (k10,), (k11,) = f1.K.tolist()
        K = np.zeros(5)
        K[IZ], K[IZD] = mu0 * k00 + mu1 * k10, mu0 * k01 + mu1 * k11
        self.last_K["z"] = K
        # NIS = y^2 / S
        return y * y / S

    def _flow_balance(self, k: int, k_last: int, x, u) -> None:
        """Instant ``k`` of the flow balance (sinkage_model 3), in place on the state ``x``.

        The pressure change between the samples that arrived at instants ``k-1`` and ``k`` was
        driven by the command received at instant ``k - fan_cmd_lag`` (1 under Gauss-Seidel with
        the controller and the sensors before the estimator, 2 under Jacobi, where the pressure
        sample is a step older).  Update with the pair when both samples are valid and
        consecutive, then advance the fan and plate models over the period and keep this
        instant's command.
        """
        p = self.params
        pp = self.plenum
        T = self._T
        p_m = float(u[_U_P])
        p_now = p_m if u[_U_P_VALID] > 0.5 and math.isfinite(p_m) else None
        if k_last >= 0:
            dt = (k - k_last) * T
            p_ok = x[_P_OK] > 0.5
            pair = p_now is not None and k - k_last == 1 and int(x[_K_P]) == k - 1 and p_ok
            s0 = float(x[_PLATE])
            s1 = s0
            if p_ok:
                # plate springs, s' = a (q - s) with q = (A_C p + F_plate_soil) / (4 k_s), a = k_s / c_s, over
                # the period, exact for q linear between the two samples (held at the last one without a new
                # sample): s(t + dt) = q1 + (s - q0) e^{-a dt} - (q1 - q0) (1 - e^{-a dt}) / (a dt);
                # F_plate_soil = A_ac (p(d) - p(z_g)) where the plate reaches below the ground the cushion
                # pressure leaves (terrain.plate_contact at the combined sinkage estimate and s0)
                a = p.vehicle_k_s / p.vehicle_c_s
                e = math.exp(-a * dt)
                z_c = self._sinkage_estimate()
                q0 = self.plate_load(z_c, float(x[_P_PREV]), s0) / (4.0 * p.vehicle_k_s)
                q1 = self.plate_load(z_c, p_now, s0) / (4.0 * p.vehicle_k_s) if pair else q0
                s1 = q1 + (s0 - q0) * e - (q1 - q0) * (1.0 - e) / (a * dt)
            lag = p.fan_cmd_lag
            if x[_CMD_N] >= lag:
                c = min(max(float(x[_CMD_1] if lag == 1 else x[_CMD_2]), 0.0), pp.omega_max)
                if pair and self.z_initialised:
                    x[_NIS_FLOW] = self._update_flow(x, c, float(x[_P_PREV]), p_now, s1, T)
                # fan lag, exact for the held command: omega(t + dt) = c + (omega - c) exp(-dt / tau_fan)
                x[_FAN] = c + (float(x[_FAN]) - c) * math.exp(-dt / pp.tau_fan)
            x[_PLATE] = s1
        cmd = float(u[_U_CMD])
        if math.isfinite(cmd):
            x[_CMD_2], x[_CMD_1] = x[_CMD_1], cmd
            x[_CMD_N] = min(float(x[_CMD_N]) + 1.0, 2.0)

    def _sinkage_estimate(self) -> float:
        """The combined sinkage estimate (the IMM's, else the filter's)."""
        return float(self.imm.x[0, 0]) if self.imm is not None else self._filter_value(IZ)

    def plate_load(self, z: float, p_c: float, s: float) -> float:
        """Load on the cushion plate ``A_C p_c + F_plate_soil`` [N] at sinkage ``z`` (the plant's
        vehicle: F_plate = F_lift + F_plate_soil; terrain.plate_contact on the base soil, times the
        soil scale with ``cushion_soil = 2``)."""
        p = self.params
        if not p.cushion_soil:
            return p.A_C * p_c
        if p.cushion_soil == 2:
            # terrain.plate_contact on the scaled soil, A_ac = A_C: F_plate_soil = A_C (lambda p_1(d) - p(z_g)),
            # p(z_g) = p_c, where positive
            return p.A_C * (p_c + max(self._scale_and_depth_pressure(z, p_c, s)[1] - max(p_c, 0.0), 0.0))
        F_soil = plate_contact(p.vehicle_H0 - z + s, p_c, p.soil_k_p, p.soil_m_m, self._D_hc, self._A_ac)[0]
        return p.A_C * p_c + F_soil

    def soil_scale(self, z: float, p_c: float, s: float) -> float:
        r"""The soil-stiffness scale that balances the vehicle at rest at sinkage ``z``, cushion
        pressure ``p_c`` and plate compression ``s`` (``cushion_soil = 2``; else 1).

        The tracks and the ground under the cushion are one peat whose stiffnesses are
        ``lambda k_p``, ``lambda m_m`` (the base soil ``soil_k_p``, ``soil_m_m`` times an unknown
        scale, as in :func:`track_load_shape`).  At rest the tracks and the plate carry the
        weight; the plate bears on the soil where it reaches below the ground the air leaves
        (terrain.plate_contact: ``lambda p_1(d) > p_c``, depth ``d = z - H0 - s``), and then it
        carries ``A_C lambda p_1(d)`` whatever the pressure:

        .. math::

            \lambda = \frac{W - A_C p_c}{G(z)} \;\text{(hovering)},\qquad
            \lambda = \frac{W}{G(z) + A_C p_1(d)} \;\text{(plate on the soil)}

        (``p_1`` Wong's law of the base soil on the cushion footprint, P1 Eq. 6; ``G`` as
        :func:`track_load_shape`, with its constants computed once).  The load is
        floored at ``0.1 W`` as in :func:`pressure_sinkage_increment` and the scale clipped to
        [0.2, 5].  Exact at rest, not during a heave transient (inertia and soil damping are
        left out), which is why the flow balance updates only the quiet model
        (``flow_models``, ``flow_mu_min``).
        """
        if self.params.cushion_soil != 2:
            return 1.0
        return self._scale_and_depth_pressure(z, p_c, s)[0]

    def _scale_and_depth_pressure(self, z: float, p_c: float, s: float) -> tuple[float, float]:
        """``(soil_scale, lambda p_1(d))`` (:meth:`soil_scale`; the second 0 where d <= 0)."""
        g1, g0, a_t, k_p, a_c, W, A_C, H0, load_min = self._balance
        zc = z if z > 0.0 else 0.0
        # G(z) = A_t(z) (k_p z + 4 m_m z^2 / D_h), A_t = 2 B (z cot(theta) + L_YZ + R_rs sin(theta))  (P1 Eqs. 5-6)
        G = (g1 * zc + g0) * (k_p * zc + a_t * zc * zc)
        if G <= 0.0:
            return 1.0, 0.0
        # hovering: lambda G(z) = W - A_C p_c
        load = W - A_C * p_c
        scale = (load if load > load_min else load_min) / G
        d = z - H0 - s
        p1 = 0.0
        if d > 0.0:
            # p_1(d) = k_p d + 4 m_m d^2 / D_hc  (P1 Eq. 6 on the cushion footprint, base soil)
            p1 = k_p * d + a_c * d * d
            if scale * p1 > p_c:
                # the plate on the soil: lambda (G(z) + A_C p_1(d)) = W
                scale = W / (G + A_C * p1)
        scale = min(max(scale, _SCALE_MIN), _SCALE_MAX)
        return scale, scale * p1

    def plate_bears(self, z: float, p_c: float, s: float) -> bool:
        """Whether the plate bears on the soil at sinkage ``z`` (``cushion_soil = 2``): the soil's
        pressure at its depth ``d = z - H0 - s`` exceeds the cushion pressure (terrain.plate_contact)."""
        return self._scale_and_depth_pressure(z, p_c, s)[1] > p_c

    def ground_under_cushion(self, z: float, p_c: float, s: float) -> float:
        """Sinkage z_g of the ground under the cushion pressure at sinkage ``z`` (0 with
        ``cushion_soil = 0``): plenum.ground_sinkage's root on the base soil times the soil scale."""
        p = self.params
        if not p.cushion_soil:
            return 0.0
        if p.cushion_soil == 1:
            return ground_sinkage(p_c, p.soil_k_p, p.soil_m_m, self.plenum)
        if p_c <= 0.0:
            return 0.0
        scale = self._scale_and_depth_pressure(z, p_c, s)[0]
        # P1 Eq. 21, peat variant: the + root of lambda (a_c z_g^2 + k_p z_g) = p_c (plenum.ground_sinkage)
        k, a = scale * p.soil_k_p, scale * self._a_c
        return 2.0 * p_c / (k + math.sqrt(k * k + 4.0 * a * p_c))

    def _update_flow(self, x, c: float, p0: float, p1: float, s1: float, T: float) -> float:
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
        H0 = p.vehicle_H0
        # fan speed at mid-period (exact lag, command held)
        w_mid = c + (float(x[_FAN]) - c) * math.exp(-0.5 * T / pp.tau_fan)
        pb = 0.5 * (p0 + p1)
        # the ground under the cushion sinks under the cushion pressure (plenum.ground_sinkage): the leakage
        # sees the gap to that surface, g = H0 - z + s + z_g(p_bar).  On the base soil (cushion_soil 1) a
        # softer patch makes z_g larger than this and biases the sinkage estimate low; with the heave
        # balance's soil scale (2) z_g follows the soil at every sinkage z (soil_scale)
        z_c = float(imm.x[0, 0])
        zg_c = self.ground_under_cushion(z_c, pb, s)
        g_hat = H0 + zg_c - z_c + s
        # the plate's mean rate over the period
        s_dot = (s1 - s) / T
        vol = p.A_C * (pp.h_i + max(g_hat, 0.0))
        # m = (s1 - s0)/T - [Q_fan - (V/n) d ln(p + p_atm)/dt] / A_C - b
        q_in = fan_flow(pb, w_mid, pp) - vol / pp.n_poly * math.log((p1 + pp.p_atm) / (p0 + pp.p_atm)) / T
        m = s_dot - q_in / p.A_C - float(x[_BIAS])
        states = [kf.state() for kf in imm.filters]
        mu0, mu1 = imm.mu.tolist()
        # each model's gap to the ground at its mean sinkage
        g_means = [H0 + self.ground_under_cushion(st[0], pb, s) - st[0] + s for st in states]
        if p.flow_update == 1:
            # the quadrature nodes of both models, z_ji = z_j + sqrt(P_zz,j) x_i, and the leak gap at their
            # plate gaps h(H0 - z_ji + s); the leakage's share of the sinkage rate is f(z) = Q_leak(p_bar, h) / A_C
            # = c_leak h  (Q_leak ~ h, plenum.leakage_flow)
            sds = [math.sqrt(max(st[2], 0.0)) for st in states]
            # node z_i = z_j + sd x_i: h(g_i), g_i = H0 + z_g(z_i) - z_i + s.  z_g is smooth in z (through the
            # soil scale, cushion_soil 2) and taken linear across a model's nodes: its value at the model's
            # mean, its slope at the combined estimate (forward difference over _DZ_G); the leak gap's kink
            # stays in h
            dg = -1.0
            if p.cushion_soil == 2:
                dg += (self.ground_under_cushion(z_c + _DZ_G, pb, s) - zg_c) / _DZ_G
            eps2 = pp.gap_smooth * pp.gap_smooth
            # h = h_c + (g + sqrt(g^2 + eps^2)) / 2  (plenum.leak_gap)
            h_nodes = [[pp.h_c + 0.5 * (g + math.sqrt(g * g + eps2)) for g in [g_j + dg * sd * xi for xi in _GH_XL]]
                       for sd, g_j in zip(sds, g_means)]
            c_leak = leakage_flow(pb, 1.0, pp) / p.A_C
        lik, m_hat, S_all, posts = [], [], [], []
        for j, (z_j, zd_j, Pzz, Pzd, _, Pdd) in enumerate(states):
            g = g_means[j]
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
                # (those of h, scaled: E f = c E h, C_zf = c C_zh, V_f = c^2 V_h; and z_i - z = sd x_i, so
                # C_zh = sd sum (w_i x_i)(h_i - E h))
                hi = h_nodes[j]
                h_mean = sum(map(mul, _GH_WL, hi))
                dh_i = [h - h_mean for h in hi]
                f_mean = c_leak * h_mean
                C_zf = c_leak * (sds[j] * sum(map(mul, _GH_WXL, dh_i)))
                V_f = c_leak * c_leak * sum(map(mul, _GH_WL, map(mul, dh_i, dh_i)))
                C_df = Pzd / Pzz * C_zf if Pzz > 0.0 else 0.0
                # S = Var(z_dot - f) + R;  P_xy = [Cov(z, z_dot - f), Cov(z_dot, z_dot - f)]
                S = Pdd + V_f - 2.0 * C_df + R
                Pxy0, Pxy1 = Pzd - C_zf, Pdd - C_df
            mh = zd_j - f_mean
            y = m - mh
            # the gates (flow_mu_min, flow_models, flow_gate): whether this model takes the update
            applies = not (mu0 < p.flow_mu_min or (p.flow_models == 1 and j != QUIET)
                           or (p.flow_gate > 0.0 and y * y / S > p.flow_gate))
            if j == QUIET and applies and p.tau_flow_bias > 0.0 and mu0 > p.flow_bias_mu_min:
                # b <- b + (T / tau_b) y_quiet: a low-pass of the flow innovation while the sinkage is at rest
                x[_BIAS] = float(x[_BIAS]) + T / p.tau_flow_bias * y
            if applies:
                # K = P_xy / S;  x = x + K y;  P = P - K S K'
                K0, K1 = Pxy0 / S, Pxy1 / S
                P01 = Pzd - K0 * K1 * S
                post = (z_j + K0 * y, zd_j + K1 * y, Pzz - K0 * K0 * S, P01, P01, Pdd - K1 * K1 * S)
            else:
                # no update of this model (its likelihood still counts): x, P stay the prior
                post = (z_j, zd_j, Pzz, Pzd, Pzd, Pdd)
            imm.filters[j].set_state(*post)
            posts.append(post)
            m_hat.append(mh)
            S_all.append(S)
            # Lambda_j = N(y; 0, S)
            lik.append(math.exp(-0.5 * y * y / S) / math.sqrt(2.0 * math.pi * S))
        imm.reweight(lik, posts[0], posts[1])
        # moment-matched predicted measurement: m^ = sum mu_j m^_j;  S = sum mu_j (S_j + (m^_j - m^)^2)
        mix = mu0 * m_hat[0] + mu1 * m_hat[1]
        S_mix = mu0 * (S_all[0] + (m_hat[0] - mix) ** 2) + mu1 * (S_all[1] + (m_hat[1] - mix) ** 2)
        # NIS = (m - m^)^2 / S
        return (m - mix) ** 2 / S_mix

    def _initialise_z(self, z_m: float) -> None:
        """One-point initialisation from the first valid ultrasonic sample."""
        p = self.params
        # z = z_m, Var z = sigma_z^2;  z_dot = 0, Var z_dot = std_z_dot0^2;  no cross-covariance
        Pzz, Pdd = p.sigma_z ** 2, p.std_z_dot0 ** 2
        if self.imm is not None:
            # the sample carries no information on the model (mu unchanged; the epoch is closed as one
            # without a sample):  x = sum_j mu_j x_j,  P = sum_j mu_j (P_j + (x_j - x)(x_j - x)^T)
            self.imm.reset_models(z_m, 0.0, Pzz, 0.0, 0.0, Pdd)
        else:
            self._set_z_block(z_m, 0.0, Pzz, 0.0, 0.0, Pdd)
        self.z_initialised = True

    def _set_z_block(self, z: float, z_dot: float, P_zz: float, P_zd: float, P_dz: float, P_dd: float) -> None:
        """Write ``[z, z_dot]`` and its covariance into the 5-state filter, zero cross-covariance."""
        f = self.filter
        if self.params.filter_type == 0:
            f.set_block_z(z, z_dot, P_zz, P_zd, P_dz, P_dd)  # its cross terms are zero by construction
            return
        zs = slice(IZ, IZD + 1)  # [z, z_dot] are adjacent
        f.x[zs] = (z, z_dot)
        Pz = np.array([[P_zz, P_zd], [P_dz, P_dd]])
        P = f.P.copy()
        P[zs, :] = 0.0
        P[:, zs] = 0.0
        P[zs, zs] = 0.5 * (Pz + Pz.T)
        f.P = P

    def _publish(self, x) -> None:
        """The estimates, their standard deviations and the mode probability into the state ``x``."""
        f = self.filter
        x[_EST] = f.x.ravel().tolist()
        x[_STD] = [math.sqrt(max(v, 0.0)) for v in f.P.diagonal().tolist()]
        x[_MU] = float(self.imm.mu[MANOEUVRE]) if self.imm is not None else 0.0

    @property
    def P(self) -> np.ndarray:
        """Covariance of the full state ``[v, i, z, z_dot, b]`` (a copy)."""
        return np.array(self.filter.P, dtype=float, copy=True)

    def update_discrete(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        # estimator instant k = floor((t - t0)/T + eps)
        k = math.floor((t - p.t0) / self._T + _EPS)
        k_last = int(x[_K_EST])
        if k <= k_last or k < 0:
            return x
        # work on Python floats: the state as a list (returned as a new array), the inputs read by name
        x = x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]
        u = u.tolist() if isinstance(u, np.ndarray) else [float(v) for v in u]
        n_pred = k - k_last if k_last >= 0 else k
        # no IMU: a = b (v held)
        a_m = u[_U_A] if u[_U_A_VALID] > 0.5 else self._filter_value(IB)
        if p.sinkage_model == 3:
            self._flow_balance(k, k_last, x, u)
        dz_p = 0.0
        p_m = u[_U_P]
        if p.sinkage_model in (2, 3) and u[_U_P_VALID] > 0.5 and math.isfinite(p_m):
            if x[_P_OK] > 0.5 and self.z_initialised:
                # quasi-static sinkage increment of the pressure change since the last valid sample:
                # dz = -A_C dp G(z) / ((W - A_C p) G'(z)), at the last combined sinkage estimate
                z_c = float(self.imm.x[0, 0])
                dz_p = pressure_sinkage_increment(z_c, p_m, p_m - x[_P_PREV], p)
                if p.sinkage_model == 3 and p.cushion_soil == 2 and self.plate_bears(z_c, p_m, float(x[_PLATE])):
                    # the plate bears on the soil: it carries A_C lambda p_1(d) whatever the pressure, so a
                    # pressure change moves no load onto or off the tracks (soil_scale)
                    dz_p = 0.0
            x[_P_PREV], x[_P_OK], x[_K_P] = p_m, 1.0, float(k)
        priors = ()  # the IMM models' priors while they are their current states
        for j in range(n_pred):
            if j > 0 and self.imm is not None:
                self.imm.no_measurement(*priors)  # an instant passed without a sample: close its epoch
            priors = self._predict(a_m, dz_p if j == 0 else 0.0)
        z_epoch_closed = False  # every instant is one IMM epoch, closed by the update or without a sample
        for m, T_m, i_meas, i_valid, i_k, i_nis in self._meas:
            # sample index of the newest sample that has arrived (transport delay input_delay)
            km = math.floor((t - p.t0 - p.input_delay) / T_m + _EPS)
            if km > x[i_k]:
                x[i_k] = float(km)
                z_m, valid = u[i_meas], u[i_valid]
                if m == "omega" and abs(self._filter_value(IV)) < p.v_min_encoder:
                    continue  # near standstill: slip ill-defined, the encoder would pin a wrong v
                if valid > 0.5 and math.isfinite(z_m):
                    if m == "z" and not self.z_initialised:
                        self._initialise_z(z_m)
                        priors = ()
                        continue
                    x[i_nis] = self._update(m, z_m)
                    z_epoch_closed = z_epoch_closed or m == "z"
                    # project the slip onto [slip_min, slip_max] (state constraint)
                    xi = self._filter_value(II)
                    if not p.slip_min <= xi <= p.slip_max:
                        xf = self.filter.x
                        if xf.ndim == 2:
                            xf[II, 0] = min(max(xi, p.slip_min), p.slip_max)
                        else:
                            xf[II] = min(max(xi, p.slip_min), p.slip_max)
        if self.imm is not None:
            if not z_epoch_closed:
                self.imm.no_measurement(*priors)
            # the IMM's combined [z, z_dot] replaces the (decoupled) sinkage block of the EKF/UKF
            self._set_z_block(*self.imm.estimate())
        x[_K_EST] = float(k)
        self._publish(x)
        return np.array(x)

    def outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.array(x[:_N_OUT], dtype=float)


#: positions of the states and inputs, by name
_X = Estimator.index("states")
_U = Estimator.index("inputs")
_N_OUT = len(Estimator.outputs)


def _block(names: tuple[str, ...]) -> slice:
    """The slice of the states ``names`` (adjacent, in this order)."""
    i = _X[names[0]]
    if [_X[n] for n in names] != list(range(i, i + len(names))):
        raise HeactvError(f"Estimator.states: {', '.join(names)} are not adjacent in this order")
    return slice(i, i + len(names))


#: the estimates and their standard deviations, in the order of the filter state [v, i, z, z_dot, b]
_EST = _block(("v_hat", "slip_hat", "z_hat", "z_dot_hat", "bias_hat"))
_STD = _block(("v_std", "slip_std", "z_std", "z_dot_std", "bias_std"))
_MU, _NIS_FLOW, _BIAS, _FAN, _PLATE, _CMD_1 = (_X[n] for n in ("mu_manoeuvre", "nis_flow", "flow_bias_hat",
                                                               "fan_speed_model", "plate_s_model", "fan_speed_cmd_in"))
_K_EST, _P_PREV, _P_OK, _K_P, _CMD_2, _CMD_N = (_X[n] for n in ("k_est", "p_prev", "p_prev_ok", "k_p", "fan_cmd_prev2",
                                                                "fan_cmd_count"))
_U_A, _U_A_VALID, _U_P, _U_P_VALID, _U_CMD = (_U[n] for n in ("a_x_meas", "a_x_valid", "p_cushion_meas",
                                                              "p_cushion_valid", "fan_speed_cmd"))
