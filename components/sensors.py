"""Sensor models: sample-and-hold with white noise, an IMU bias, dropouts, seeded randomness.

Each sensor ``<name>`` (one per input) samples its truth input at the instants
``t_k = t0 + k T_s`` (``T_s = 1 / <name>_rate``), with the sample index computed as
``k = floor((t - t0) / T_s + eps)`` (never accumulated time), and holds

    <name>_meas = truth + sigma * n_k,   n_k ~ N(0, 1)   (a_x_meas also + bias b_k)

until the next sample.  ``<name>_valid`` is 1 while the sensor delivers and 0 during its
dropout interval ``[<name>_dropout_start, <name>_dropout_end)`` (and before the first
sample): the output then holds the last value (never NaN, which breaks masters).

The accelerometer bias is ``b_0 ~ N(0, a_x_bias_sigma^2)`` drawn from the seed, then a
random walk ``b_{k+1} = b_k + sqrt(a_x_bias_q T_s) w_k``.

Randomness: one ``numpy.random.Generator(PCG64)`` per sensor, spawned from
``SeedSequence(seed)``, so the sequence of each sensor does not depend on the master's
step size or on the other sensors; noise is drawn for every sample (also during a dropout
and for samples skipped inside one long internal step), so a sensor's k-th sample is the
same whatever the step.  The generators' states are the subsystem's extra state
(:meth:`Sensors.get_extra_state`), deep-copied by the FMU on get/set FMU state, so a
rollback reproduces the same noise.

Samples are taken in :meth:`update_discrete`, once at the end of each communication step
(``max_step = inf``), with the inputs held over the step (zero-order hold): every sample
index passed in the step is drawn and the last one is held, and a sample at ``t`` sees the
truth of the last communication point (one macro-step of transport delay).  This equals
sampling at 1 ms sub-steps (the former scheme) exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._params import Parameters, param
from ._subsystem import Signal, Subsystem

__all__ = ["SensorParams", "Sensors", "SENSOR_NAMES", "SOURCES"]

#: the sensed quantities, in input order
SENSOR_NAMES = ("omega_sprocket", "v", "a_x", "z", "p_cushion", "v_bus", "i_batt")
_UNITS = {"omega_sprocket": "rad/s", "v": "m/s", "a_x": "m/s2", "z": "m", "p_cushion": "Pa",
          "v_bus": "V", "i_batt": "A"}
_MEANING = {"omega_sprocket": "sprocket angular speed (incremental encoder)",
            "v": "ground speed (GNSS Doppler)",
            "a_x": "longitudinal acceleration (MEMS IMU)",
            "z": "track sinkage (ultrasonic ride height)",
            "p_cushion": "cushion gauge pressure (differential pressure sensor)",
            "v_bus": "battery bus voltage (ADC with divider)",
            "i_batt": "battery current (Hall-effect sensor)"}

#: documented default noise, rate and source of every sensor (also in docs/estimation.md)
SOURCES = {
    "omega_sprocket": (0.02, 100.0, "datasheet class: 2048-line quadrature encoder on the motor shaft "
                       "(gear 6), speed by 10 ms counting: quantisation 2 pi/(8192*6*0.01) = 0.013 rad/s "
                       "at the sprocket, modelled as 0.02 rad/s white noise"),
    "v": (0.05, 10.0, "datasheet class: u-blox M8/F9 GNSS receiver, Doppler speed accuracy 0.05 m/s, 10 Hz"),
    "a_x": (0.02, 100.0, "datasheet class: consumer MEMS accelerometer, noise density ~200 ug/sqrt(Hz) "
            "over a ~50 Hz band: ~0.014-0.02 m/s2 rms"),
    "z": (0.01, 20.0, "datasheet class: MaxBotix MB7xxx-class ultrasonic ranger, 1 mm resolution, ~1 cm "
          "accuracy, up to ~20 Hz on a short range"),
    "p_cushion": (10.0, 100.0, "datasheet class: board-mount differential pressure sensor, 0-6 kPa, "
                  "total error band ~0.25 % FSS = 15 Pa; 10 Pa rms noise"),
    "v_bus": (0.05, 100.0, "datasheet class: 12-bit ADC over a 0-20 V divider (5 mV LSB) with 0.25 % "
              "divider tolerance: ~0.05 V"),
    "i_batt": (0.5, 100.0, "datasheet class: LEM HASS 600-S-class open-loop Hall current transducer, "
               "+-600 A nominal (the 12 V bus carries 300-370 A driving, more with the fan at full speed), "
               "~0.5 A rms noise"),
}

_EPS = 1e-9


def _sensor_fields():
    ann = {}
    ns = {}
    for name in SENSOR_NAMES:
        sigma, rate, src = SOURCES[name]
        unit = _UNITS[name]
        ann[f"{name}_sigma"] = float
        ns[f"{name}_sigma"] = param(sigma, unit, src, low=0.0, doc=f"white-noise standard deviation of {name}_meas")
        ann[f"{name}_rate"] = float
        ns[f"{name}_rate"] = param(rate, "Hz", src, low=0.0, low_open=True, high=1000.0,
                                   doc=f"sample rate of {name}_meas (<= 1 kHz)")
        ann[f"{name}_dropout_start"] = float
        ns[f"{name}_dropout_start"] = param(-1.0, "s", "assumption: no dropout unless a scenario sets one",
                                            doc=f"start of the {name} dropout (none if end <= start)")
        ann[f"{name}_dropout_end"] = float
        ns[f"{name}_dropout_end"] = param(-1.0, "s", "assumption: no dropout unless a scenario sets one",
                                          doc=f"end (excluded) of the {name} dropout")
    return ann, ns


@dataclass(frozen=True)
class _SensorParamsBase(Parameters):
    seed: int = param(0, "1", "assumption: reproducible default", low=0, high=2 ** 31 - 1,
                      doc="seed of the noise generators (same seed, same numbers)")
    t0: float = param(0.0, "s", "assumption: sample grid starts at the experiment start",
                      doc="origin of the sample grids")
    a_x_bias_sigma: float = param(0.05, "m/s2", "datasheet class: MEMS accelerometer turn-on bias "
                                  "after calibration ~5 mg = 0.05 m/s2", low=0.0,
                                  doc="standard deviation of the seed-drawn initial accelerometer bias")
    a_x_bias_q: float = param(2.5e-7, "m2/s5", "datasheet class: MEMS bias instability, a random walk of "
                              "~0.5 mm/s2 per sqrt(s), q = (5e-4)^2", low=0.0,
                              doc="accelerometer bias random-walk intensity (Var b grows by q per second)")
    i_batt_range: float = param(600.0, "A", "datasheet class: LEM HASS 600-S-class Hall transducer, +-600 A "
                                "nominal range (the former 200 A ACS758 class saturated on the 300-370 A bus)",
                                low=0.0, low_open=True,
                                doc="full-scale range of the battery-current sensor; i_batt_meas is clipped "
                                    "to +-i_batt_range")


def _make_params_class():
    ann, ns = _sensor_fields()
    ns["__annotations__"] = ann
    ns["__module__"] = __name__
    ns["__qualname__"] = "SensorParams"
    ns["__doc__"] = ("Sensor parameters: seed, sample-grid origin, accelerometer bias, and for every sensor "
                     "<name>_sigma, <name>_rate, <name>_dropout_start, <name>_dropout_end.")
    cls = type("SensorParams", (_SensorParamsBase,), ns)
    return dataclass(frozen=True)(cls)


SensorParams = _make_params_class()

_N = len(SENSOR_NAMES)
_I_BATT = SENSOR_NAMES.index("i_batt")
# state layout: [meas (N), valid (N), k_last (N), bias]
_MEAS, _VALID, _KLAST, _BIAS = 0, _N, 2 * _N, 3 * _N


class Sensors(Subsystem):
    """Seeded, sampled, noisy measurements of the truth with dropouts."""

    params_class = SensorParams
    continuous = False  # sample-and-hold only: no Runge-Kutta stages
    #: one update per communication step: the inputs are held over it, and every sample
    #: index passed in it is drawn (the last one held), so sub-steps would change nothing
    max_step = math.inf
    states = (tuple(Signal(f"{n}_hold", _UNITS[n], f"held sample of {n}") for n in SENSOR_NAMES)
              + tuple(Signal(f"{n}_ok", "1", f"validity of the held {n} sample") for n in SENSOR_NAMES)
              + tuple(Signal(f"{n}_k", "1", f"index of the last {n} sample", -1.0) for n in SENSOR_NAMES)
              + (Signal("a_x_bias", "m/s2", "accelerometer bias"),))
    inputs = tuple(Signal(n, _UNITS[n], f"true {_MEANING[n]}", 12.0 if n == "v_bus" else 0.0)
                   for n in SENSOR_NAMES)
    outputs = (tuple(Signal(f"{n}_meas", _UNITS[n], f"measured {_MEANING[n]}") for n in SENSOR_NAMES)
               + tuple(Signal(f"{n}_valid", "1", f"1 if {n}_meas is a fresh, delivered sample stream")
                       for n in SENSOR_NAMES)
               + (Signal("a_x_bias", "m/s2", "true accelerometer bias (diagnostic)"),))
    feedthrough = {}

    def __init__(self, params=None):
        super().__init__(params)
        self._reset_rng()
        p = self.params
        self._Ts = [1.0 / getattr(p, f"{n}_rate") for n in SENSOR_NAMES]
        self._sigma = [getattr(p, f"{n}_sigma") for n in SENSOR_NAMES]
        self._drop = [(getattr(p, f"{n}_dropout_start"), getattr(p, f"{n}_dropout_end")) for n in SENSOR_NAMES]

    def _reset_rng(self) -> None:
        # one PCG64 stream per sensor (+ one for the bias), spawned from SeedSequence(seed)
        self._rng = [np.random.Generator(np.random.PCG64(s))
                     for s in np.random.SeedSequence(self.params.seed).spawn(_N + 1)]
        # b_0 ~ N(0, a_x_bias_sigma^2)
        self._bias0 = float(self._rng[_N].standard_normal()) * self.params.a_x_bias_sigma

    def initial_state(self) -> np.ndarray:
        """Start state; also restarts the generators (a new run repeats the same numbers)."""
        self._reset_rng()
        x = np.zeros(len(self.states))
        x[_KLAST:_KLAST + _N] = -1.0
        x[_BIAS] = self._bias0
        return x

    def get_extra_state(self):
        return [g.bit_generator.state for g in self._rng]

    def set_extra_state(self, state) -> None:
        for g, s in zip(self._rng, state):
            g.bit_generator.state = s

    def _in_dropout(self, j: int, t: float) -> bool:
        a, b = self._drop[j]
        return b > a and a <= t < b

    def update_discrete(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        x = x.copy()
        ia = SENSOR_NAMES.index("a_x")
        for j in range(_N):
            Ts = self._Ts[j]
            # sample index from the grid origin, never accumulated: k = floor((t - t0)/T_s + eps)
            k = math.floor((t - p.t0) / Ts + _EPS)
            k_last = int(x[_KLAST + j])
            if k <= k_last:
                continue
            for kk in range(k_last + 1, k + 1):
                # one standard normal per sample (drawn also during a dropout)
                n = self._rng[j].standard_normal()
                if j == ia and kk > 0:
                    # bias random walk: b_k = b_{k-1} + sqrt(q T_s) w_k
                    x[_BIAS] += math.sqrt(p.a_x_bias_q * Ts) * self._rng[_N].standard_normal()
                t_k = p.t0 + kk * Ts
                if self._in_dropout(j, t_k):
                    x[_VALID + j] = 0.0  # hold the last value
                    continue
                # y_k = truth + sigma n_k (+ b_k for the accelerometer)
                y = u[j] + self._sigma[j] * n
                if j == ia:
                    y += x[_BIAS]
                elif j == _I_BATT:
                    # the transducer saturates at its full-scale range
                    y = min(max(y, -p.i_batt_range), p.i_batt_range)
                x[_MEAS + j] = y
                x[_VALID + j] = 1.0
            x[_KLAST + j] = float(k)
        return x

    def outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.concatenate([x[_MEAS:_MEAS + _N], x[_VALID:_VALID + _N], [x[_BIAS]]])
