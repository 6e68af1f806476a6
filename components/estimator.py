"""State estimator: filterpy 2.0.0 EKF or UKF for speed, slip, sinkage and accelerometer bias.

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

With GNSS lost, ``v`` and ``i`` enter only through the encoder's ratio ``v / (1 - i)``
while ``v`` drifts with the bias-corrupted accelerometer: the slip becomes unobservable
and ``slip_std`` grows.

The filter runs at its own rate: at every instant ``t_k = t0 + k T`` (``k = floor((t - t0)/T
+ eps)``) :meth:`Estimator.update_discrete` predicts (once per instant passed) and updates.
A sensor's sample is "new" when that sensor's sample index ``floor((t - t0)/T_m + eps)``
(its rate is a parameter here and must match the sensors' rate) has advanced since its last
use.  Outputs: the estimates, their standard deviations ``sqrt(diag P)`` and the normalised
innovation squared ``NIS = y^2 / S`` of the last update of each measurement.

The filter objects (all their arrays: x, P, F, Q, the priors/posteriors, K, y, S, and for the
UKF the sigma points and weights) are the extra state: :meth:`get_extra_state` deep-copies
them, :meth:`set_extra_state` restores them exactly.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from ._params import Parameters, param
from ._subsystem import Signal, Subsystem

__all__ = ["EstimatorParams", "Estimator", "IV", "II", "IZ", "IZD", "IB"]

#: indices of the filter state
IV, II, IZ, IZD, IB = 0, 1, 2, 3, 4
_EPS = 1e-9
_ONE_MINUS_I_MIN = 0.05  # keeps v/(r(1-i)) finite for any sigma point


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
    input_delay: float = param(0.0, "s", "assumption: 0 for a host that passes values within the step; "
                               "the communication step in the default system (the sensors' output of sample "
                               "k reaches the estimator one step after t_k)", low=0.0,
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
                       low=0.0, low_open=True, doc="white-noise acceleration intensity of the sinkage")
    # initial estimate and its uncertainty
    v0: float = param(0.0, "m/s", "assumption: start at rest", doc="initial speed estimate")
    slip0: float = param(0.0, "1", "assumption", low=-0.5, high=0.9, doc="initial slip estimate")
    z0: float = param(0.0, "m", "assumption: unknown sinkage", doc="initial sinkage estimate")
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
    """Deep copy of every array and number a filterpy filter keeps (no callables)."""
    out = {}
    for k, v in vars(f).items():
        if isinstance(v, np.ndarray):
            out[k] = v.copy()
        elif v is None or isinstance(v, (bool, int, float, np.floating, np.integer)):
            out[k] = v
    return out


_MEAS = ("v", "omega", "z")


class Estimator(Subsystem):
    """EKF/UKF fusing GNSS speed, encoder, ultrasonic sinkage and the accelerometer."""

    params_class = EstimatorParams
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
        Signal("k_est", "1", "index of the last estimator instant", -1.0),
        Signal("k_v", "1", "index of the last GNSS sample used", -1.0),
        Signal("k_omega", "1", "index of the last encoder sample used", -1.0),
        Signal("k_z", "1", "index of the last ultrasonic sample used", -1.0),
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
    )
    outputs = states[:13]
    feedthrough = {}
    _N_OUT = 13

    def __init__(self, params: EstimatorParams | None = None):
        super().__init__(params)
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
        self.last_K = {m: np.zeros(5) for m in _MEAS}

    def initial_state(self) -> np.ndarray:
        self._reset_filter()
        x = np.zeros(len(self.states))
        x[13:] = -1.0
        self._publish(x)
        return x

    # -- extra state ---------------------------------------------------------------------------
    def get_extra_state(self):
        return {"filter": _filter_arrays(self.filter), "last_K": copy.deepcopy(self.last_K)}

    def set_extra_state(self, state) -> None:
        if state is None:
            return
        for k, v in state["filter"].items():
            setattr(self.filter, k, v.copy() if isinstance(v, np.ndarray) else v)
        self.last_K = copy.deepcopy(state["last_K"])

    # -- the filter steps -------------------------------------------------------------------------
    def _predict(self, a_m: float) -> None:
        f = self.filter
        if self.params.filter_type == 0:
            # x^- = F x + B a_m ;  P^- = F P F^T + Q
            f.predict(u=np.array([[a_m]]))
        else:
            # sigma points through _fx, x^- = sum Wm chi, P^- = sum Wc (chi - x^-)(chi - x^-)^T + Q
            f.predict(a=a_m)
        # keep P symmetric against round-off
        f.P = 0.5 * (f.P + f.P.T)

    def _update(self, m: str, z_m: float) -> float:
        f = self.filter
        r = self.params.r_sprocket
        R = self._R[m]
        if self.params.filter_type == 0:
            H, h, args = {"v": (_H_v, _h_v, ()), "omega": (_H_omega, _h_omega, (r,)),
                          "z": (_H_z, _h_z, ())}[m]

            def hx(x, *a):
                return h(x, *a).reshape(1, 1)
            # y = z - h(x^-);  S = H P^- H^T + R;  K = P^- H^T S^-1;  x = x^- + K y;  P = (I - K H) P^-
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

    def _publish(self, x: np.ndarray) -> None:
        f = self.filter
        xf = np.ravel(f.x)
        x[0:5] = xf
        x[5:10] = np.sqrt(np.maximum(np.diag(f.P), 0.0))

    def update_discrete(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        T = 1.0 / p.rate
        # estimator instant k = floor((t - t0)/T + eps)
        k = math.floor((t - p.t0) / T + _EPS)
        k_last = int(x[13])
        if k <= k_last or k < 0:
            return x
        x = x.copy()
        n_pred = k - k_last if k_last >= 0 else k
        a_m = float(u[4]) if u[5] > 0.5 else float(np.ravel(self.filter.x)[IB])  # no IMU: a = b (v held)
        for _ in range(n_pred):
            self._predict(a_m)
        values = {"omega": (u[0], u[1]), "v": (u[2], u[3]), "z": (u[6], u[7])}
        for j, m in enumerate(_MEAS):
            # sample index of the newest sample that has arrived (transport delay input_delay)
            km = math.floor((t - p.t0 - p.input_delay) / (1.0 / self._rates[m]) + _EPS)
            if km > int(x[14 + j]):
                x[14 + j] = float(km)
                z_m, valid = values[m]
                if m == "omega" and abs(float(np.ravel(self.filter.x)[IV])) < p.v_min_encoder:
                    continue  # near standstill: slip ill-defined, the encoder would pin a wrong v
                if valid > 0.5 and math.isfinite(z_m):
                    x[10 + j] = self._update(m, float(z_m))
                    # project the slip onto [slip_min, slip_max] (state constraint)
                    xf = self.filter.x
                    xi = float(np.ravel(xf)[II])
                    if not p.slip_min <= xi <= p.slip_max:
                        if xf.ndim == 2:
                            xf[II, 0] = min(max(xi, p.slip_min), p.slip_max)
                        else:
                            xf[II] = min(max(xi, p.slip_min), p.slip_max)
        x[13] = float(k)
        self._publish(x)
        return x

    def outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.array(x[:13], dtype=float)
