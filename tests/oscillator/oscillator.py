"""Test-only components: a mass on a wall spring coupled to another mass, and a gain.

Two :class:`Mass` instances with ``x_other`` connected crosswise form two coupled
oscillators with a known exact solution (tests/oscillator/exact.py)::

    m1 x1'' = -k1 x1 - kc (x1 - x2)
    m2 x2'' = -k2 x2 - kc (x2 - x1)

:class:`Gain` (``y = k u + b``, direct feedthrough) makes algebraic loops.
``fail_time``/``fail_mode`` make a Mass fail in mid-run: mode 1 raises a
ModelError (the FMU returns fmi2Discard), mode 2 a RuntimeError (fmi2Fatal).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._params import Parameters, param
from ._subsystem import Signal, Subsystem
from .errors import ModelError


@dataclass(frozen=True)
class MassParams(Parameters):
    m: float = param(1.0, "kg", "test", low=0.0, low_open=True, doc="mass")
    k: float = param(1.0, "N/m", "test", low=0.0, doc="wall spring stiffness")
    kc: float = param(0.5, "N/m", "test", low=0.0, doc="coupling spring stiffness")
    x0: float = param(0.0, "m", "test", doc="initial position")
    v0: float = param(0.0, "m/s", "test", doc="initial velocity")
    fail_time: float = param(1e30, "s", "test", doc="time after which a step fails")
    fail_mode: int = param(0, "1", "test", choices={0: "never", 1: "discard", 2: "fatal"},
                           doc="how a step after fail_time fails")


class Mass(Subsystem):
    params_class = MassParams
    states = (Signal("x", "m", "position"), Signal("v", "m/s", "velocity"))
    inputs = (Signal("x_other", "m", "position of the coupled mass"),)
    outputs = (Signal("x", "m", "position"), Signal("v", "m/s", "velocity"),
               Signal("F_c", "N", "coupling spring force on this mass"))
    feedthrough = {"F_c": ("x_other",)}
    max_step = 1e-3

    def initial_state(self):
        return np.array([self.params.x0, self.params.v0])

    def derivatives(self, t, x, u):
        p = self.params
        if t > p.fail_time and p.fail_mode == 1:
            raise ModelError(f"Mass: planned failure at t={t!r} s")
        if t > p.fail_time and p.fail_mode == 2:
            raise RuntimeError(f"Mass: planned crash at t={t!r} s")
        return np.array([x[1], (-p.k * x[0] - p.kc * (x[0] - u[0])) / p.m])

    def outputs_of(self, t, x, u):
        return np.array([x[0], x[1], -self.params.kc * (x[0] - u[0])])


@dataclass(frozen=True)
class GainParams(Parameters):
    k: float = param(1.0, "1", "test", doc="gain")
    b: float = param(0.0, "1", "test", doc="offset")


class Gain(Subsystem):
    params_class = GainParams
    inputs = (Signal("u", "1", "input"),)
    outputs = (Signal("y", "1", "output y = k u + b"),)
    feedthrough = {"y": ("u",)}

    def outputs_of(self, t, x, u):
        return np.array([self.params.k * u[0] + self.params.b])
