"""Error-controlled variable communication step (step doubling with rollback).

:class:`AdaptiveMaster` is a :class:`~heactv.system.engine.master.Master` whose stepping loop
(:class:`AdaptiveStep`, the master's :meth:`~.master.Master.stepping`) is its own; setup,
initialization, exchange in feedthrough order, loop iteration, observers and failure
handling are the Master's.

One macro-step from ``t`` with ``H`` (Jacobi), every FMU able to get/set its state::

    save the FMU states at t (fmi2GetFMUstate)
    step all with H, exchange at t+H        -> coupling outputs y_H
    restore the states, set the inputs at t (no getReal after setFMUstate before a doStep)
    step all with H/2, exchange at t+H/2, step all with H/2, exchange at t+H  -> y_H/2
    err = max_i |y_H,i - y_H/2,i| / (atol + rtol |y_H/2,i|)   over the connected outputs
    err <= 1: accept (the FMUs are at t+H with the two half steps)
    err  > 1: reject: restore the states at t (and the exchanged values), shrink H, retry

The coupling error of a zero-order-hold Jacobi step is first order (local error
``O(H^2)``), so ``|y_H - y_H/2|`` estimates the local error of the accepted (half-step)
solution and the controller is ``H_new = H * clip(safety * err^(-1/(order+1)), shrink,
grow)`` with ``order = 1``, kept in ``[h_min, h_max]``.  A ``doStep`` that returns
``fmi2Discard`` (our FMUs leave their state unchanged then) also rolls back and retries
with ``H * discard_shrink``; a Discard at ``h_min`` fails the run.  An error above the
tolerance at ``h_min`` is accepted (counted in ``result.adaptive["forced"]``, warned).

With ``estimate="extrapolation"`` the error costs no extra step: each attempt is one step of
every FMU from the inputs held at their values at ``t``, and the error is that of the hold, the
coupling outputs at ``t+H`` against the values the inputs were held at,
``err = max_i |y_i(t+H) - y_i(t)| / (atol + rtol |y_i(t)|)``; it is O(H), so the controller's
exponent is 1.  (One doStep per FMU and attempt instead of three; the state is still saved for
a rejection.)  With ``rollback=False`` as well no state is saved at all: every step is accepted
and its error only sizes the next one (``H_new`` as above; a step above the tolerance is counted
in ``result.adaptive["over"]``), the error control of FMUs that cannot get and set their state,
at the cost of one doStep per FMU and step.  A Discard then ends the run (nothing to retry from).

Communication points are accumulated (``t += H``); the last step ends exactly at the
stop time.  Multi-rate stepping, Gauss-Seidel and input extrapolation are not combined with it.
"""
from __future__ import annotations

import math
import warnings
from typing import Any, Sequence

from .description import System, split_name
from .errors import SimulationError, SystemDescriptionError, UsageError
from .algorithms import SteppingAlgorithm
from .master import Master
from .results import RunResult

__all__ = ["AdaptiveMaster", "AdaptiveStep", "run_adaptive", "ESTIMATES"]

#: the error estimates of :class:`AdaptiveMaster`
ESTIMATES = ("doubling", "extrapolation")



class AdaptiveMaster(Master):
    """Variable-step Jacobi master with a step-doubling error estimate (see module doc).

    Parameters (besides Master's ``stop_time``, ``start_time``, ``record``, ``out``,
    ``stop_condition``, ``progress``, ``iterate_loops``, ...)
    ----------
    tolerance : float
        ``rtol`` and ``atol`` of the mixed test (unless given separately).
    h_min, h_max, h0 : float
        Smallest, largest and first communication step [s].
    safety, grow, shrink : float
        Controller safety factor and limits of the step ratio per step.
    discard_shrink : float
        Step ratio after an ``fmi2Discard``.
    order : int
        Order of the coupling error (1 for zero-order hold): exponent ``1/(order+1)``.
    variables : list of str, optional
        The ``component.variable`` outputs the error is measured on (default: every
        connected output).
    estimate : "doubling" or "extrapolation"
        The error estimate: step doubling (3 doSteps per FMU and accepted step), or the
        difference between the coupling outputs predicted for ``t+H`` by the extrapolation the
        step's inputs are held at (zero-order hold: the values at ``t``) and the actual ones
        (1 doStep per FMU; error ~ H, so the controller's exponent is 1).
    rollback : bool
        ``False`` (``estimate="extrapolation"`` only): no FMU state is saved and no step is
        repeated; each step's error sizes the next (module doc).
    """

    def __init__(self, system: System, *, tolerance: float, h_min: float, h_max: float, h0: float | None = None,
                 rtol: float | None = None, atol: float | None = None, safety: float = 0.9,
                 grow: float = 2.0, shrink: float = 0.2, discard_shrink: float = 0.5, order: int = 1,
                 variables: Sequence[str] | None = None, stop_time: float | None = None,
                 start_time: float | None = None, loop_tolerance: float = 1e-10, estimate: str = "doubling",
                 rollback: bool = True, **kwargs: Any):
        for name in ("step", "algorithm", "rates"):
            if name in kwargs:
                raise UsageError(f"the adaptive master chooses its own step: {name!r} is not an option")
        if kwargs.get("extrapolation") not in (None, "none"):
            raise UsageError("the adaptive master does not extrapolate the coupling signals")
        kwargs["extrapolation"] = "none"
        start = float(start_time if start_time is not None else system.experiment.start_time)
        stop = float(stop_time if stop_time is not None else system.experiment.stop_time)
        slow = [n for n, c in system.components.items() if c.rate != 1]
        if slow:
            raise UsageError(f"the adaptive master does not do multi-rate stepping: components "
                             f"{', '.join(slow)} have rate != 1")
        if not (math.isfinite(stop) and stop > start):
            raise UsageError(f"stop time {stop!r} must be greater than start time {start!r}")
        if kwargs.get("iterate_loops") is None:
            kwargs["iterate_loops"] = bool(system.experiment.iterate_loops)
        # one "base step" over the whole run: Master's fixed-step checks then always hold
        super().__init__(system, step=stop - start, stop_time=stop, start_time=start, algorithm="jacobi",
                         tolerance=loop_tolerance, **kwargs)
        vals = dict(tolerance=tolerance, h_min=h_min, h_max=h_max)
        for k, v in vals.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise UsageError(f"{k} must be a finite number > 0, got {v!r}")
        if h_min > h_max:
            raise UsageError(f"h_min {h_min!r} must not exceed h_max {h_max!r}")
        h0 = h_max if h0 is None else h0
        if not (h_min <= h0 <= h_max):
            raise UsageError(f"h0 {h0!r} must lie in [h_min, h_max] = [{h_min!r}, {h_max!r}]")
        if not (0 < safety <= 1 and grow >= 1 and 0 < shrink <= 1 and 0 < discard_shrink < 1):
            raise UsageError("need 0 < safety <= 1, grow >= 1, 0 < shrink <= 1, 0 < discard_shrink < 1")
        self.rtol = float(tolerance if rtol is None else rtol)
        self.atol = float(tolerance if atol is None else atol)
        self.h_min, self.h_max, self.h0 = float(h_min), float(h_max), float(h0)
        self.safety, self.grow, self.shrink = float(safety), float(grow), float(shrink)
        self.discard_shrink = float(discard_shrink)
        if estimate not in ESTIMATES:
            raise UsageError(f"estimate must be one of {', '.join(ESTIMATES)}, got {estimate!r}")
        self.estimate = estimate
        if not rollback and estimate != "extrapolation":
            raise UsageError("rollback=False needs estimate=\"extrapolation\" (step doubling repeats the step)")
        self.rollback = bool(rollback)
        # step doubling: local error O(H^(order+1)); the extrapolation estimate of a zero-order
        # hold: |y(t+H) - y(t)| = O(H)
        self.exponent = 1.0 / (int(order) + 1) if estimate == "doubling" else 1.0
        self.error_variables = list(variables) if variables is not None else None
        #: accepted steps: (t_start, h, err); rejected attempts: (t_start, h, err or "discard")
        self.history: list[tuple[float, float, float]] = []
        self.rejections: list[tuple[float, float, Any]] = []

    # -- helpers ---------------------------------------------------------------------------
    def _prepare(self) -> None:
        super()._prepare()
        cannot = [n for n in self.names if not self.fmus[n].capabilities.get("canGetAndSetFMUstate")]
        if cannot and self.rollback:
            raise SystemDescriptionError(f"the adaptive master needs FMUs that can get and set their state "
                                         f"(canGetAndSetFMUstate): {', '.join(cannot)} cannot")
        if self.error_variables is None:
            keys = list(dict.fromkeys((c.src_component, c.src_variable) for c in self.system.connections))
        else:
            keys = [tuple(split_name(v, "error variable")) for v in self.error_variables]
            for c, v in keys:
                if c not in self.fmus or v not in self.fmus[c].variables \
                        or self.fmus[c].variables[v].causality != "output":
                    raise UsageError(f"error variable {c}.{v} is not an output of the system")
        self.err_keys = [k for k in keys if self.fmus[k[0]].variables[k[1]].type == "Real"]
        if not self.err_keys:
            raise UsageError("the adaptive master needs at least one Real coupling output to measure the error on")

    def _try_step(self, name: str, t: float, h: float) -> bool:
        """doStep; False on fmi2Discard, SimulationError on Error/Fatal."""
        return self.do_step(name, t, h, discard_ok=True)

    def _step_all(self, t: float, h: float) -> bool:
        """One Jacobi step of every FMU from the inputs set at ``t``, then the exchange at
        ``t+h``; False if an FMU discarded the step."""
        ok = True
        for n in self.names:
            if n not in self.loop_components and not self._try_step(n, t, h):
                ok = False
        if not ok:
            return False
        if self.loop_components:
            try:
                self.step_loops(self.loop_components, t, h)
            except SimulationError as exc:
                if exc.detail == "Discard":
                    return False
                raise
        self.exchange(self.names, t + h)
        return True

    def _restore(self, states, published, inputs_now, t: float) -> None:
        """Back to the saved point ``t``: FMU states, exchanged values, inputs at ``t``.
        No output is read here (FMI 2: undefined after setFMUstate until a doStep)."""
        for n, s in states.items():
            self.instances[n].set_state(s)
        self.published = dict(published)
        self.inputs_now = dict(inputs_now)
        for key, val in inputs_now.items():
            self.acc[key].set(val, t)

    def _factor(self, err: float) -> float:
        """The controller's step ratio: ``clip(safety * err^(-exponent), shrink, grow)``."""
        return self.grow if err == 0 else min(self.grow, max(self.shrink, self.safety * err ** -self.exponent))

    def _proposal(self, h: float, h_try: float, rest: float, factor: float) -> float:
        """The next step after an accepted ``h_try`` (a last step shortened to the remainder
        ``rest`` does not limit the proposal), in [h_min, h_max]."""
        return min(self.h_max, max(self.h_min, max(h, h_try) * factor if h_try == rest else h_try * factor))

    def _error(self, big: dict, small: dict) -> float:
        err = 0.0
        for k in self.err_keys:
            a, b = big[k], small[k]
            e = abs(a - b) / (self.atol + self.rtol * abs(b))
            if not math.isfinite(e):
                return math.inf
            if e > err:
                err = e
        return err

    def _attempt(self, t: float, h: float, states) -> float | None:
        """Error of the step (t, h) by the chosen estimate; None on Discard.  On return the FMUs
        are at ``t+h`` or, on Discard, back at ``t``."""
        if self.estimate == "extrapolation":
            return self._attempt_extrapolated(t, h, states)
        return self._attempt_doubling(t, h, states)

    def _attempt_extrapolated(self, t: float, h: float, states) -> float | None:
        """One step with the inputs held at their values at ``t``; the error is that of the
        hold: the coupling outputs at ``t+h`` against their values at ``t`` (what the inputs
        were held at)."""
        published, inputs_now = dict(self.published), dict(self.inputs_now)
        held = {k: self.published[k] for k in self.err_keys}
        if not self._step_all(t, h):
            self._restore(states, published, inputs_now, t)
            return None
        return self._error(held, {k: self.published[k] for k in self.err_keys})

    def _attempt_doubling(self, t: float, h: float, states) -> float | None:
        """Error of the step (t, h) by step doubling; None on Discard.  On return the FMUs
        are at ``t+h`` (two half steps) or, on Discard, back at ``t``."""
        published, inputs_now = dict(self.published), dict(self.inputs_now)
        if not self._step_all(t, h):
            self._restore(states, published, inputs_now, t)
            return None
        big = {k: self.published[k] for k in self.err_keys}
        self._restore(states, published, inputs_now, t)
        if not self._step_all(t, 0.5 * h) or not self._step_all(t + 0.5 * h, 0.5 * h):
            self._restore(states, published, inputs_now, t)
            return None
        return self._error(big, {k: self.published[k] for k in self.err_keys})

    # -- the loop ----------------------------------------------------------------------------
    def stepping(self) -> "AdaptiveStep":
        """The error-controlled step (the master's one stepping interface)."""
        return AdaptiveStep()

    def _adaptive_loop(self, observers: list[Any], rec_keys: list[tuple[str, str]]) -> None:
        res = self.result
        start, stop = self.start, self.stop
        res.status = "running"
        res.adaptive = {"accepted": 0, "rejected": 0, "discards": 0, "forced": 0, "over": 0,
                        "history": self.history, "rejections": self.rejections}
        t, h, k = start, self.h0, 0
        eps = 1e-12 * max(1.0, abs(stop))
        if not self.rollback:
            self._forward_loop(observers, rec_keys)
            return
        while True:
            if self.communication_point(observers, rec_keys, t, k, t >= stop - eps):
                break
            states = {n: self.instances[n].get_state() for n in self.names}
            saved = (dict(self.published), dict(self.inputs_now))
            try:
                while True:
                    if self._interrupt:   # asked to stop while retrying: end at t, nothing half-stepped
                        self._restore(states, *saved, t)
                        res.status, res.reason = "interrupted", f"interrupted at t={t:g} s"
                        return
                    rest = stop - t
                    h_try = min(h, rest)
                    # at the floor: the step cannot shrink further, so it is accepted whatever its
                    # error, also when it is widened to the remainder below
                    at_floor = h_try <= self.h_min * (1 + 1e-9)
                    if rest - h_try < self.h_min and rest <= self.h_max:
                        h_try = rest              # do not leave a sliver before the stop time
                    err = self._attempt(t, h_try, states)
                    if err is None:
                        res.adaptive["discards"] += 1
                        self.rejections.append((t, h_try, "discard"))
                        if h_try <= self.h_min * (1 + 1e-9):
                            raise SimulationError(f"an FMU discarded the step from t={t!r} s even at "
                                                  f"h_min = {self.h_min!r} s", time=t, detail="Discard",
                                                  log=[m for n in self.names for m in self.instances[n].log][-5:])
                        h = max(self.h_min, h_try * self.discard_shrink)
                        continue
                    factor = self._factor(err)
                    if err <= 1.0 or at_floor:
                        if err > 1.0:
                            res.adaptive["forced"] += 1
                            if res.adaptive["forced"] == 1:
                                warnings.warn(f"adaptive step: error {err:.3g} x tolerance at h_min = "
                                              f"{self.h_min:g} s (t={t:g} s, step {h_try:g} s) accepted",
                                              stacklevel=2)
                        self.history.append((t, h_try, err))
                        res.adaptive["accepted"] += 1
                        t = stop if h_try == rest else t + h_try
                        h = self._proposal(h, h_try, rest, factor)
                        break
                    res.adaptive["rejected"] += 1
                    self.rejections.append((t, h_try, err))
                    self._restore(states, *saved, t)       # rollback to t
                    h = max(self.h_min, h_try * factor)
            finally:
                for n, s in states.items():
                    try:
                        self.instances[n].free_state(s)
                    except Exception:  # pragma: no cover
                        pass
            k += 1


    def _forward_loop(self, observers: list[Any], rec_keys: list[tuple[str, str]]) -> None:
        """``rollback=False``: one extrapolation-estimated step after the other, none repeated;
        each step's error sizes the next."""
        res = self.result
        start, stop = self.start, self.stop
        t, h, k = start, self.h0, 0
        eps = 1e-12 * max(1.0, abs(stop))
        while not self.communication_point(observers, rec_keys, t, k, t >= stop - eps):
            rest = stop - t
            h_try = min(h, rest)
            if rest - h_try < self.h_min and rest <= self.h_max:
                h_try = rest                      # do not leave a sliver before the stop time
            held = {key: self.published[key] for key in self.err_keys}
            if not self._step_all(t, h_try):
                raise SimulationError(f"an FMU discarded the step from t={t!r} s (h = {h_try!r} s); "
                                      f"without rollback it cannot be retried", time=t, detail="Discard",
                                      log=[m for n in self.names for m in self.instances[n].log][-5:])
            err = self._error(held, {key: self.published[key] for key in self.err_keys})
            if err > 1.0:
                res.adaptive["over"] += 1
            self.history.append((t, h_try, err))
            res.adaptive["accepted"] += 1
            t = stop if h_try == rest else t + h_try
            h = self._proposal(h, h_try, rest, self._factor(err))
            k += 1


class AdaptiveStep(SteppingAlgorithm):
    """The error-controlled variable step of :class:`AdaptiveMaster` (the module doc)."""

    name = "adaptive"

    def run(self, m: AdaptiveMaster, observers: list[Any], rec_keys: list[tuple[str, str]]) -> None:
        m._adaptive_loop(observers, rec_keys)


def run_adaptive(system: System, *, tolerance: float, h_min: float, h_max: float, h0: float | None = None,
                 stop_time: float | None = None, stop_condition: Any = None, record: Sequence[str] | None = None,
                 out: Any = None, **kwargs: Any) -> RunResult:
    """Run ``system`` with the error-controlled step (see the module doc).

    ``result.steps`` counts the accepted macro-steps; ``result.adaptive`` holds
    ``accepted``, ``rejected``, ``discards``, ``forced``, ``over`` (accepted above the tolerance
    without rollback) and the ``history`` of accepted steps ``(t, h, err)``.  Other keyword arguments go to :class:`AdaptiveMaster`.
    """
    return AdaptiveMaster(system, tolerance=tolerance, h_min=h_min, h_max=h_max, h0=h0, stop_time=stop_time,
                          stop_condition=stop_condition, record=record, out=out, **kwargs).run()
