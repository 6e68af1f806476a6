"""The time-stepping schemes of the master: one class each behind one interface.

:meth:`~.master.Master.run` does the life cycle (load, check, instantiate, initialize, observe,
fail, free) and hands the stepping from the initialized state to the end to
:meth:`SteppingAlgorithm.run`; :meth:`~.master.Master.stepping` picks the scheme.  Every scheme
calls :meth:`~.master.Master.communication_point` at each communication point ``start + k*h``
(record, progress, stop time, stop condition, interrupt) and steps through the master's
:meth:`~.master.Master.do_step` / exchange methods, so timing, counting and failures are the
same for all.  The error-controlled step is :class:`heactv.system.engine.adaptive.AdaptiveStep`.
"""
from __future__ import annotations

import math
import time as _time
from typing import TYPE_CHECKING, Any, Sequence

from .exchange import AfterStepOp, ComponentPorts

if TYPE_CHECKING:  # pragma: no cover
    from .master import Master

__all__ = ["SteppingAlgorithm", "Jacobi", "GaussSeidel", "AfterStepJacobi"]


class SteppingAlgorithm:
    """A time-stepping scheme: :meth:`run` steps an initialized master to the end of its run."""

    #: the name reported in docs and messages
    name = "?"

    def run(self, m: "Master", observers: list[Any], rec_keys: list[tuple[str, str]]) -> None:
        raise NotImplementedError


def fixed_points(m: "Master", observers: list[Any], rec_keys: list[tuple[str, str]]):
    """``(k, t_k, t_k+1)`` for the fixed-step schemes, ``t_k = start + k h`` (never accumulated):
    each communication point is passed through :meth:`~.master.Master.communication_point`
    first, and the iteration ends where it says the run ends."""
    h, start = m.h, m.start
    m.result.status = "running"
    k = 0
    while True:
        t = start + k * h
        if m.communication_point(observers, rec_keys, t, k, k >= m.n_steps):
            return
        yield k, t, start + (k + 1) * h
        k += 1


class Jacobi(SteppingAlgorithm):
    """Every FMU steps from the same exchanged values, then the outputs are exchanged in
    feedthrough order.  Multi-rate: component ``c`` steps at ``rate[c] * h`` from its own
    communication points and publishes its outputs when it reaches the next one.  Algebraic
    loops (with ``iterate_loops``) are iterated by :meth:`~.master.Master.step_loops`."""

    name = "jacobi"

    def run(self, m: "Master", observers: list[Any], rec_keys: list[tuple[str, str]]) -> None:
        h, names, rates = m.h, m.names, m.rates
        uniform = not m.loop_components and all(rates[n] == 1 for n in names)
        for k, t, t1 in fixed_points(m, observers, rec_keys):
            if uniform:   # every component at the macro step, no algebraic loop: the common case
                for n in names:
                    m.do_step(n, t, h)
                m.exchange(names, t1)
            else:
                due = [n for n in names if k % rates[n] == 0]
                loop_due = [n for n in due if n in m.loop_components]
                for n in due:
                    if n not in m.loop_components:
                        m.do_step(n, t, rates[n] * h)
                if loop_due:
                    m.step_loops(loop_due, t, h)
                m.exchange([n for n in names if (k + 1) % rates[n] == 0], t1)


class GaussSeidel(SteppingAlgorithm):
    """The FMUs step one after the other in ``order`` (the connection graph's topological
    order); each takes the outputs at ``t + h`` of those already stepped.  ``ports``: the
    batched per-component exchange (:meth:`~.master.Master.component_ports`), or None for the
    per-variable path (algebraic loops, non-Real ports)."""

    name = "gauss-seidel"

    def __init__(self, order: Sequence[str], ports: dict[str, ComponentPorts] | None):
        self.order = list(order)
        self.ports = ports

    def run(self, m: "Master", observers: list[Any], rec_keys: list[tuple[str, str]]) -> None:
        h, order, ports = m.h, self.order, self.ports
        for _, t, t1 in fixed_points(m, observers, rec_keys):
            stepped_loop = False
            for n in order:
                if ports is not None:
                    # batched: one fmi2SetReal of the connected inputs, the step, one fmi2GetReal
                    # of all outputs (the same values as the per-variable path)
                    p = ports[n]
                    if p.inputs is not None:
                        m.run_plan((p.inputs,), t)
                    m.do_step(n, t, h)
                    m.run_plan((p.outputs,), t1)
                    continue
                if n in m.loop_components:
                    if not stepped_loop:
                        m.set_inputs(m.loop_components, t)
                        m.step_loops(m.loop_components, t, h)
                        stepped_loop = True
                        m.read_outputs(m.loop_components, t1)
                    continue
                m.set_inputs([n], t)
                m.do_step(n, t, h)
                m.read_outputs([n], t1)
            m.exchange(m.names, t1)


class AfterStepJacobi(SteppingAlgorithm):
    """Plain Jacobi with outputs sampled right after doStep, every component at the macro step
    (libcosim's and ecos' semantics, the bench's figure of record), on flat buffers: per step and
    component one fmi2DoStep, then one fmi2GetReal of all outputs each, then one fmi2SetReal of
    the connected inputs each, gathered from the step's flat list of outputs.  The same calls and
    values as the batched :meth:`~.master.Master.exchange` (tests/test_exchange.py); the master's
    ``published``/``inputs_now`` are brought up to date whenever something reads them
    (recording, a stop condition, the end of the run)."""

    name = "jacobi (after-step)"

    def __init__(self, plan: Sequence[AfterStepOp]):
        self.plan = list(plan)

    def run(self, m: "Master", observers: list[Any], rec_keys: list[tuple[str, str]]) -> None:
        res, plan = m.result, self.plan
        h = m.h
        check = m.check_finite
        sync = bool(observers) or m.stop_condition is not None
        perf = _time.perf_counter
        spent = [0.0] * len(plan)
        count = [0] * len(plan)
        try:
            for _, t, t1 in fixed_points(m, observers, rec_keys):
                for i, op in enumerate(plan):
                    inst = op.instance
                    inst.worst_logged = 0
                    t0 = perf()
                    st = op.do_step(inst.component, t, h, 1)
                    spent[i] += perf() - t0
                    count[i] += 1
                    if st:
                        m.step_status(op.component, inst, st, t, h)
                flat: list[float] = []
                for op in plan:
                    inst, pout = op.instance, op.out_port
                    st = op.get_real(inst.component, pout.vrs, pout.n, pout.values)
                    if st > 1:
                        inst.check_status(f"fmi2GetReal({', '.join(pout.names)})", st, t1)
                    got = pout.values[:pout.n]
                    if check and not math.isfinite(sum(got)):
                        m.not_finite(op.component, pout.names, got, t1)
                    flat += got
                for op in plan:
                    pin = op.in_port
                    if pin is None:
                        continue
                    if pin.n == 1:
                        pin.values[0] = op.gather(flat)
                    else:
                        pin.values[:pin.n] = op.gather(flat)
                    st = op.set_real(op.instance.component, pin.vrs, pin.n, pin.values)
                    if st > 1:
                        op.instance.check_status(f"fmi2SetReal({', '.join(pin.names)})", st, t1)
                m.after_step_outputs(flat, sync)
        finally:
            for i, op in enumerate(plan):
                res.dostep_time_s[op.component] += spent[i]
                res.dosteps[op.component] += count[i]
            m.sync_after_step()
