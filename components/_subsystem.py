"""The common shape of every subsystem: named states, inputs and outputs, nlsys-style.

A subsystem is written like python-control's ``nlsys``:

.. math::

    \\dot x = f(t, x, u), \\qquad y = g(t, x, u)

with ``derivatives(t, x, u)`` for :math:`f` and ``outputs(t, x, u)`` for :math:`g`.
It is advanced over one communication interval by :meth:`Subsystem.advance` with the
inputs held constant (zero-order hold) and a fixed internal step: the interval
``[t0, t0 + h]`` is split into ``n = ceil(h / max_step)`` equal sub-steps with
times ``t0 + k h / n`` (never accumulated) and integrated with classical RK4.
Discrete state (a hysteresis switch, a random generator) is updated after each
sub-step by :meth:`Subsystem.update_discrete`.

Both the FMU shims and the tests call exactly these functions, so an FMU and its
component give the same numbers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from .errors import HeactvError, ModelError
from ._params import Parameters

__all__ = ["Signal", "Subsystem", "simulate", "all_finite"]


@dataclass(frozen=True)
class Signal:
    """A named state, input or output with its unit and meaning."""
    name: str
    unit: str
    description: str
    start: float = 0.0


def all_finite(values: Sequence[float]) -> bool:
    """True when every value of the (Python float) sequence is finite.

    One sum instead of a per-element test: a sum is finite only if every term is; a
    non-finite sum (an inf/nan term, or finite terms whose sum overflows) is then checked
    element by element."""
    return math.isfinite(sum(values)) or all(math.isfinite(v) for v in values)


class Subsystem:
    """Base class of every subsystem model.

    Subclasses set the class attributes and implement :meth:`derivatives` and
    :meth:`outputs` (and optionally :meth:`initial_state`, :meth:`update_discrete`).

    Attributes
    ----------
    params_class : type
        The frozen :class:`~heactv.components._params.Parameters` dataclass.
    states, inputs, outputs : tuple of Signal
        Names, units and meanings; the order is the order of the vectors.
    feedthrough : dict
        For each output, the inputs it depends on *directly* (within the same
        instant).  Outputs not listed depend on the state only.  This becomes the
        FMU's ModelStructure, from which a master detects algebraic loops.
    max_step : float
        Largest internal integration step [s].  Chosen per subsystem from the largest
        eigenvalue of its own state Jacobian with the inputs held (RK4 is stable for
        :math:`|\\lambda| \\Delta t < 2.78` and its local error is
        :math:`O((\\lambda \\Delta t)^5)`; docs/performance.md lists the eigenvalues).
    continuous : bool
        False for purely discrete subsystems (sensors, estimator): :meth:`advance`
        then skips the Runge-Kutta stages and only calls :meth:`update_discrete` at
        the end of each sub-step.
    scalar_state : bool
        True when :meth:`derivatives` and :meth:`update_discrete` only index ``x`` and
        ``u`` element by element (no array arithmetic, no numpy methods other than
        ``copy``): :meth:`advance` then runs the same RK4 on lists of Python floats,
        which is about 1.5x faster for these small vectors and gives the same numbers
        (same operations in the same order).  Off by default, so that a subsystem
        written with array arithmetic is never handed a list.
    """

    params_class: ClassVar[type] = Parameters
    states: ClassVar[tuple[Signal, ...]] = ()
    inputs: ClassVar[tuple[Signal, ...]] = ()
    outputs: ClassVar[tuple[Signal, ...]] = ()
    feedthrough: ClassVar[Mapping[str, Sequence[str]]] = {}
    max_step: ClassVar[float] = 1e-3
    continuous: ClassVar[bool] = True
    scalar_state: ClassVar[bool] = False

    def __init__(self, params: Parameters | None = None):
        if params is None:
            params = self.params_class()
        if not isinstance(params, self.params_class):
            raise HeactvError(f"{type(self).__name__} needs {self.params_class.__name__}, "
                              f"got {type(params).__name__}")
        self.params = params

    # -- to override -----------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        """State at the start time (default: each state's ``start``)."""
        return np.array([s.start for s in self.states], dtype=float)

    def derivatives(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Time derivative of the continuous state."""
        return np.zeros(len(self.states))

    def outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def update_discrete(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Discrete update after each internal sub-step ending at ``t`` (default: none)."""
        return x

    def get_extra_state(self) -> Any:
        """Internal state that is not in ``x`` (e.g. a random generator); deep-copied by FMUs."""
        return None

    def set_extra_state(self, state: Any) -> None:
        """Restore what :meth:`get_extra_state` returned."""

    # -- shared numerics ---------------------------------------------------------------
    def default_inputs(self) -> np.ndarray:
        return np.array([s.start for s in self.inputs], dtype=float)

    def advance(self, t0: float, h: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State at ``t0 + h`` from state ``x`` at ``t0`` with inputs ``u`` held constant.

        Raises
        ------
        ModelError
            If the state becomes non-finite.
        """
        if not h > 0.0:
            raise ModelError(f"{type(self).__name__}: step size must be > 0, got {h!r}")
        n = max(1, math.ceil(h / self.max_step - 1e-9))
        dt = h / n
        if self.scalar_state and self.continuous:
            xl = self._rk4_scalar(t0, dt, n, x, u)
            if not all_finite(xl):
                self._non_finite(xl, t0, h)
            return np.array(xl, dtype=float)
        x = np.array(x, dtype=float)
        if not self.continuous:
            for k in range(n):
                x = self.update_discrete(t0 + (k + 1) * dt, x, u)
            return x
        f = self.derivatives
        for k in range(n):
            t = t0 + k * dt
            # classical RK4, inputs held (zero-order hold)
            k1 = f(t, x, u)
            k2 = f(t + 0.5 * dt, x + 0.5 * dt * k1, u)
            k3 = f(t + 0.5 * dt, x + 0.5 * dt * k2, u)
            k4 = f(t + dt, x + dt * k3, u)
            x = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            x = self.update_discrete(t0 + (k + 1) * dt, x, u)
        if not all_finite(x.tolist()):
            self._non_finite(x, t0, h)
        return x

    def _non_finite(self, x, t0: float, h: float) -> None:
        bad = [s.name for s, v in zip(self.states, x) if not math.isfinite(v)]
        raise ModelError(f"{type(self).__name__}: state {', '.join(bad)} became non-finite "
                         f"in the step from t={t0!r} s with h={h!r} s")

    def _rk4_scalar(self, t0: float, dt: float, n: int, x, u) -> list[float]:
        """:meth:`advance`'s ``n`` RK4 sub-steps on Python floats (``scalar_state`` subsystems)."""
        f = self.derivatives
        # ndarray.tolist() gives Python floats of the same values (faster than float() each)
        ul = u.tolist() if isinstance(u, np.ndarray) else [float(v) for v in u]
        xl = x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]
        half = 0.5 * dt
        sixth = dt / 6.0
        for k in range(n):
            t = t0 + k * dt
            # classical RK4, inputs held (zero-order hold); same operations as the array path
            k1 = f(t, xl, ul).tolist()
            k2 = f(t + half, [a + half * b for a, b in zip(xl, k1)], ul).tolist()
            k3 = f(t + half, [a + half * b for a, b in zip(xl, k2)], ul).tolist()
            k4 = f(t + dt, [a + dt * b for a, b in zip(xl, k3)], ul).tolist()
            xl = [a + sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(xl, k1, k2, k3, k4)]
            xl = self.update_discrete(t0 + (k + 1) * dt, xl, ul)
        return xl

    # -- conveniences ------------------------------------------------------------------
    @classmethod
    def index(cls, kind: str) -> dict[str, int]:
        """``{name: position}`` of ``kind`` in ``("states", "inputs", "outputs")``."""
        return {s.name: i for i, s in enumerate(getattr(cls, kind))}

    def inputs_vector(self, values: Mapping[str, float] | None = None) -> np.ndarray:
        """Input vector from a mapping; missing inputs take their start value."""
        u = self.default_inputs()
        if values:
            idx = self.index("inputs")
            for k, v in values.items():
                if k not in idx:
                    raise HeactvError(f"{type(self).__name__} has no input {k!r}; "
                                      f"inputs: {', '.join(idx)}")
                u[idx[k]] = v
        return u

    def output_dict(self, t: float, x: np.ndarray, u: np.ndarray) -> dict[str, float]:
        y = self.outputs_of(t, x, u)
        return {s.name: float(v) for s, v in zip(self.outputs, y)}


def simulate(model: Subsystem, times: Sequence[float], inputs: np.ndarray,
             x0: np.ndarray | None = None) -> np.ndarray:
    """Run a component directly on an input series (the reference the FMU tests compare to).

    Parameters
    ----------
    model : Subsystem
    times : sequence of float
        Communication points ``t_0 < t_1 < ...`` (use ``start + k*h``).
    inputs : array, shape (len(times), n_inputs)
        Input held over ``[t_k, t_{k+1})``.

    Returns
    -------
    array, shape (len(times), n_outputs)
        Outputs at each ``t_k`` evaluated with the state at ``t_k`` and inputs ``u_k``.
    """
    x = model.initial_state() if x0 is None else np.array(x0, dtype=float)
    out = np.empty((len(times), len(model.outputs)))
    for k, t in enumerate(times):
        u = np.asarray(inputs[k], dtype=float)
        out[k] = model.outputs_of(t, x, u)
        if k + 1 < len(times):
            x = model.advance(t, times[k + 1] - t, x, u)
    return out
