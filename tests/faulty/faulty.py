"""Test-only fault-injection component: one state x' = u, output y = x, failing after
``fail_time`` as ``fail_mode`` says: 1 discard (ModelError), 2 error (the shim logs at
status Error), 3 bug (RuntimeError inside the model), 4 NaN output, 5 +inf output."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._params import Parameters, param
from ._subsystem import Signal, Subsystem
from .errors import ModelError


@dataclass(frozen=True)
class FaultyParams(Parameters):
    fail_time: float = param(1e30, "s", "test", doc="time after which a step fails")
    fail_mode: int = param(0, "1", "test", choices={0: "never", 1: "discard", 2: "error", 3: "bug",
                                                    4: "nan", 5: "inf"}, doc="how it fails")


class Faulty(Subsystem):
    params_class = FaultyParams
    states = (Signal("x", "1", "state"),)
    inputs = (Signal("u", "1", "rate"),)
    outputs = (Signal("y", "1", "output y = x"),)
    feedthrough = {"y": ()}
    max_step = 1e-2

    def initial_state(self):
        return np.array([0.0])

    def derivatives(self, t, x, u):
        p = self.params
        if t > p.fail_time and p.fail_mode == 1:
            raise ModelError(f"Faulty: planned discard at t={t!r} s")
        if t > p.fail_time and p.fail_mode == 3:
            raise RuntimeError(f"Faulty: planned bug at t={t!r} s")
        return np.array([1.0 + u[0]])

    def outputs_of(self, t, x, u):
        p = self.params
        if t > p.fail_time and p.fail_mode == 4:
            return np.array([np.nan])
        if t > p.fail_time and p.fail_mode == 5:
            return np.array([np.inf])
        return np.array([x[0]])
