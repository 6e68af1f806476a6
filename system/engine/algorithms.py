"""The time-stepping schemes of the master: one class each behind one interface.

:meth:`~.master.Master.run` does the life cycle (load, check, instantiate, initialize, observe,
fail, free) and hands the stepping from the initialized state to the end to
:meth:`SteppingAlgorithm.run`; :meth:`~.master.Master.stepping` picks the scheme.  Every scheme
calls :meth:`~.master.Master.communication_point` at each communication point ``start + k*h``
(record, progress, stop time, stop condition, interrupt), so recording, counting and failures
are the same for all.  The error-controlled step is :class:`heactv.system.engine.adaptive.AdaptiveStep`.

The lean loops (:class:`LeanJacobi` with multi-rate, :class:`LeanGaussSeidel`,
:class:`AfterStepJacobi`; :func:`lean_stepping` builds them) run each step as a precomputed
program (:class:`~.exchange.FlatOp`: the raw FMI functions with their argument arrays) on two
flat lists, the values of every output and of every connected input (:func:`flat_layout`),
with no per-step dictionary work: recording and the stop condition read the flat lists
(:meth:`~.master.Master.attach_flat`), the master's ``published``/``inputs_now`` are brought up
to date from them at the end of the run.  They make the FMI calls of the batched exchange of
:meth:`~.master.Master.exchange` with the same values.  :class:`Jacobi` and
:class:`GaussSeidel` are the general path (algebraic loops, non-Real ports, multi-rate with
after-step sampling).
"""
from __future__ import annotations

import math
import operator
import time as _time
from typing import TYPE_CHECKING, Any, Sequence

from .description import EXTRAPOLATIONS as _EXTRAPOLATION_NAMES
from .exchange import GET, SET, STEP, XSET, Extrapolated, FlatLayout, FlatOp, PortOp

if TYPE_CHECKING:  # pragma: no cover
    from .master import Master

__all__ = ["SteppingAlgorithm", "Jacobi", "GaussSeidel", "LeanLoop", "LeanJacobi", "LeanGaussSeidel",
           "AfterStepJacobi", "flat_layout", "lean_stepping", "run_program", "MAX_PHASES", "EXTRAPOLATIONS",
           "mean_weights", "derivative_weights"]

#: the most distinct step patterns (the least common multiple of the rates) a lean multi-rate loop
#: precomputes; beyond it the general :class:`Jacobi` runs
MAX_PHASES = 4096

#: input extrapolation of the coupling signals: its name (description.EXTRAPOLATIONS) -> the
#: polynomial order (none: 0, the zero-order hold; linear: 1; quadratic: 2)
EXTRAPOLATIONS = {name: order for order, name in enumerate(_EXTRAPOLATION_NAMES)}

#: the mean over the step [t_k, t_k + h] of the polynomial through the source's values, as
#: weights of (latest, t_k, t_k-1, t_k-2) (exchange.HISTORY), by order: a source not yet stepped
#: ("behind": points t_k, t_k-1, t_k-2, the Adams-Bashforth weights) and, in Gauss-Seidel, one
#: already at t_k+1 ("ahead": points t_k+1, t_k, t_k-1, the Adams-Moulton weights); order 0 is
#: the zero-order hold of the plain algorithms
_MEAN = {False: {0: (0.0, 1.0, 0.0, 0.0), 1: (0.0, 1.5, -0.5, 0.0), 2: (0.0, 23 / 12, -16 / 12, 5 / 12)},
         True: {0: (1.0, 0.0, 0.0, 0.0), 1: (0.5, 0.5, 0.0, 0.0), 2: (5 / 12, 8 / 12, -1 / 12, 0.0)}}
#: h times the first derivative at t_k of the same polynomials
_SLOPE = {False: {0: (0.0, 0.0, 0.0, 0.0), 1: (0.0, 1.0, -1.0, 0.0), 2: (0.0, 1.5, -2.0, 0.5)},
          True: {0: (0.0, 0.0, 0.0, 0.0), 1: (1.0, -1.0, 0.0, 0.0), 2: (0.5, 0.0, -0.5, 0.0)}}


def mean_weights(order: int, ahead: bool) -> tuple[float, float, float, float]:
    """The weights of (latest, t_k, t_k-1, t_k-2) of the step's mean input (see ``_MEAN``)."""
    return _MEAN[ahead][order]


def derivative_weights(order: int, ahead: bool, h: float) -> tuple[float, float, float, float]:
    """The weights of (latest, t_k, t_k-1, t_k-2) of the input's derivative at t_k [1/s]."""
    return tuple(w / h for w in _SLOPE[ahead][order])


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
    order); each takes the outputs at ``t + h`` of those already stepped.  The general path,
    one value per FMI call (algebraic loops iterated, non-Real ports); without them
    :class:`LeanGaussSeidel` runs."""

    name = "gauss-seidel"

    def __init__(self, order: Sequence[str]):
        self.order = list(order)

    def run(self, m: "Master", observers: list[Any], rec_keys: list[tuple[str, str]]) -> None:
        h, order = m.h, self.order
        for _, t, t1 in fixed_points(m, observers, rec_keys):
            stepped_loop = False
            for n in order:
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


# ----------------------------------------------------------------------------------------
# the lean loops
# ----------------------------------------------------------------------------------------
def _span(slots: Sequence[int]) -> tuple[int, int, tuple[int, ...] | None]:
    """``(lo, hi, None)`` for slots that are one ascending run ``lo, lo+1, ..., hi-1``, else
    ``(0, 0, slots)``."""
    slots = tuple(slots)
    if slots and slots == tuple(range(slots[0], slots[0] + len(slots))):
        return slots[0], slots[0] + len(slots), None
    return 0, 0, slots


def flat_layout(m: "Master", plan: Sequence[PortOp] | None) -> FlatLayout:
    """The slots of the flat lists: per component (declaration order) its outputs, and its
    connected inputs, each in the order of the batched ops of ``plan`` (the exchange plan of
    every component, :meth:`~.master.Master.exchange_plan`), so that every op of that plan and
    every per-component port of the lean loops is one contiguous run of slots."""
    outs: dict[str, list] = {c: [] for c in m.names}
    ins: dict[str, list] = {c: [] for c in m.names}
    for op in plan or ():
        (ins if op.is_input else outs)[op.component].extend(op.keys)
    for c in m.names:   # ports the plan does not hold (there is none in a full plan: a safety net)
        fmu = m.fmus[c]
        outs[c] += [k for k in ((c, v.name) for v in fmu.outputs) if k not in outs[c]]
        ins[c] += [k for k in ((c, v.name) for v in fmu.inputs) if k in m.src_of and k not in ins[c]]
    out_keys = [k for c in m.names for k in outs[c]]
    in_keys = [k for c in m.names for k in ins[c]]
    return FlatLayout(out_keys, in_keys, {k: i for i, k in enumerate(out_keys)},
                      {k: i for i, k in enumerate(in_keys)})


class _Builder:
    """Makes the :class:`~.exchange.FlatOp` of a step program for one master and layout."""

    def __init__(self, m: "Master", layout: FlatLayout):
        self.m, self.layout = m, layout
        self.index = {c: i for i, c in enumerate(m.names)}

    def step(self, c: str, h: float) -> FlatOp:
        inst = self.m.instances[c]
        return FlatOp(STEP, c, inst, inst.fmi2DoStep, inst.component, None, 0, None, None, (), None, 0, 0, None,
                      self.index[c], h, False)

    def set(self, c: str, keys: Sequence[tuple[str, str]], at_end: bool) -> FlatOp:
        m, lay = self.m, self.layout
        inst = m.instances[c]
        port = inst.port([v for _, v in keys])
        gather = operator.itemgetter(*[lay.out_slot[m.src_of[k]] for k in keys])
        lo, hi, scattered = _span([lay.in_slot[k] for k in keys])
        return FlatOp(SET, c, inst, inst.fmi2SetReal, inst.component, port.vrs, port.n, port.values, None,
                      tuple(port.names), gather, lo, hi, scattered, self.index[c], 0.0, at_end)

    def get(self, c: str, keys: Sequence[tuple[str, str]], at_end: bool = True) -> FlatOp:
        m, lay = self.m, self.layout
        inst = m.instances[c]
        port = inst.port([v for _, v in keys])
        lo, hi, scattered = _span([lay.out_slot[k] for k in keys])
        view = memoryview(port.values).cast("B").cast("d")[:port.n]
        return FlatOp(GET, c, inst, inst.fmi2GetReal, inst.component, port.vrs, port.n, port.values, view,
                      tuple(port.names), None, lo, hi, scattered, self.index[c], 0.0, at_end)

    def xset(self, c: str, keys: Sequence[tuple[str, str]], order: int, k: int, ahead: set[str],
             values_set: bool) -> FlatOp:
        """The extrapolated inputs of ``c`` for its step from the ``k``-th point (order
        ``min(order, k)`` from a source not yet stepped, ``min(order, k + 1)`` from one in
        ``ahead``, already at t+h): an FMU that declares canInterpolateInputs (in this process)
        gets the values at t_k (unless ``values_set``: they are, from the exchange) and their
        derivatives (fmi2SetRealInputDerivatives, order 1); any other the mean of the
        extrapolation polynomial over the step."""
        m, lay = self.m, self.layout
        inst = m.instances[c]
        port = inst.port([v for _, v in keys])
        sources = tuple(lay.out_slot[m.src_of[key]] for key in keys)
        is_ahead = [m.src_of[key][0] in ahead for key in keys]
        orders = [min(order, k + 1) if a else min(order, k) for a in is_ahead]
        set_derivatives = _input_derivatives(m, c)
        if set_derivatives is None:
            weights = tuple(mean_weights(p, a) for p, a in zip(orders, is_ahead))
            extra = Extrapolated(sources, weights, True, None, None, None, None)
        else:
            import ctypes
            weights = tuple(mean_weights(0, False) for _ in keys)   # the values at t_k
            slopes = tuple(derivative_weights(p, a, m.h) for p, a in zip(orders, is_ahead))
            n = max(1, len(keys))
            extra = Extrapolated(sources, weights, not values_set, set_derivatives, slopes,
                                 (ctypes.c_int * n)(*([1] * n)), (ctypes.c_double * n)())
        lo, hi, scattered = _span([lay.in_slot[key] for key in keys])
        return FlatOp(XSET, c, inst, inst.fmi2SetReal, inst.component, port.vrs, port.n, port.values, None,
                      tuple(port.names), None, lo, hi, scattered, self.index[c], 0.0, False, extra)

    def inputs_of(self, c: str) -> list[tuple[str, str]]:
        return [k for k in self.layout.in_keys if k[0] == c]

    def outputs_of(self, c: str) -> list[tuple[str, str]]:
        return [k for k in self.layout.out_keys if k[0] == c]

    def exchange(self, due: Sequence[str], consistent: bool) -> list[FlatOp] | None:
        """The exchange at the end of a step for the components in ``due``: the batched plan in
        feedthrough order (consistent sampling), or every due output read and then every due
        input set (after-step sampling).  None where the master has no batched plan."""
        m = self.m
        if consistent:
            plan = m.exchange_plan(set(due))
            if plan is None:
                return None
            return [self.set(op.component, op.keys, True) if op.is_input else self.get(op.component, op.keys)
                    for op in plan]
        ops = [self.get(c, self.outputs_of(c)) for c in m.names if c in due]
        ops += [self.set(c, self.inputs_of(c), True) for c in m.names if c in due and self.inputs_of(c)]
        return ops


def run_program(m: "Master", program: Sequence[FlatOp], outs: list[float], ins: list[float], t: float,
                t1: float, spent: list[float], count: list[int], check: bool,
                history: Sequence[list[float]] = ()) -> None:
    """Run one step program (:class:`~.exchange.FlatOp`) from ``t`` to ``t1``: STEP calls
    fmi2DoStep (timed into ``spent``, counted in ``count``), SET gathers the inputs from the outputs ``outs`` and
    calls fmi2SetReal (the values also kept in ``ins``), GET calls fmi2GetReal and keeps the
    values in ``outs`` (finiteness checked through their sum); XSET sets extrapolated inputs from
    ``outs`` and ``history``, the outputs at t_k, t_k-1, t_k-2 (:class:`~.exchange.Extrapolated`)."""
    perf = _time.perf_counter
    isfinite = math.isfinite
    step_kind, set_kind = STEP, SET
    for kind, c, inst, call, handle, vrs, n, vals, view, names, gather, lo, hi, scattered, i, h, at_end, x \
            in program:
        if kind is step_kind:
            inst.worst_logged = 0
            t0 = perf()
            st = call(handle, t, h, 1)
            spent[i] += perf() - t0
            count[i] += 1
            if st:
                m.step_status(c, inst, st, t, h)
        elif kind is set_kind:
            got = gather(outs)
            if n == 1:
                vals[0] = got
                ins[lo] = got
            else:
                vals[:n] = got
                if scattered is None:
                    ins[lo:hi] = got
                else:
                    _scatter(ins, scattered, got)
            st = call(handle, vrs, n, vals)
            if st > 1:
                inst.check_status(f"fmi2SetReal({', '.join(names)})", st, t1 if at_end else t)
        elif kind == XSET:
            _set_extrapolated(inst, call, handle, vrs, n, vals, names, lo, hi, scattered, x, outs, ins,
                              history, t)
        else:
            st = call(handle, vrs, n, vals)
            if st > 1:
                inst.check_status(f"fmi2GetReal({', '.join(names)})", st, t1 if at_end else t)
            got = view.tolist()
            if check and not isfinite(sum(got)):
                m.not_finite(c, names, got, t1 if at_end else t)
            if scattered is None:
                outs[lo:hi] = got
            else:
                _scatter(outs, scattered, got)


def _scatter(dst: list[float], slots: Sequence[int], values) -> None:
    """``dst[slots[i]] = values[i]``: a port whose slots in a flat list are not contiguous (the
    contiguous ones are one slice assignment, inline in the loop)."""
    for s, v in zip(slots, values):
        dst[s] = v


def _set_extrapolated(inst, call, handle, vrs, n: int, vals, names, lo: int, hi: int, scattered, x: Extrapolated,
                      outs: list[float], ins: list[float], history: Sequence[list[float]], t: float) -> None:
    """An XSET op (see :meth:`_Builder.xset`)."""
    now, past1, past2 = history
    if x.set_values:
        got = [w0 * outs[s] + w1 * now[s] + w2 * past1[s] + w3 * past2[s]
               for s, (w0, w1, w2, w3) in zip(x.sources, x.weights)]
        vals[:n] = got
        if scattered is None:
            ins[lo:hi] = got
        else:
            _scatter(ins, scattered, got)
        st = call(handle, vrs, n, vals)
        if st > 1:
            inst.check_status(f"fmi2SetReal({', '.join(names)})", st, t)
    if x.set_derivatives is not None:
        x.derivatives[:n] = [w0 * outs[s] + w1 * now[s] + w2 * past1[s] + w3 * past2[s]
                             for s, (w0, w1, w2, w3) in zip(x.sources, x.derivative_weights)]
        st = x.set_derivatives(handle, vrs, n, x.orders, x.derivatives)
        if st > 1:
            inst.check_status(f"fmi2SetRealInputDerivatives({', '.join(names)})", st, t)


def _input_derivatives(m: "Master", c: str):
    """fmi2SetRealInputDerivatives of ``c`` as a function returning the status, for an FMU that
    declares canInterpolateInputs and runs in this process; None otherwise."""
    if not m.fmus[c].capabilities.get("canInterpolateInputs"):
        return None
    slave = getattr(m.instances[c], "slave", None)
    f = getattr(slave, "fmi2SetRealInputDerivatives", None)
    if f is None:
        return None
    from fmpy.fmi1 import FMICallException

    def set_derivatives(handle, vrs, n, orders, values) -> int:
        try:
            return f(handle, vrs, n, orders, values)
        except FMICallException as exc:
            return exc.status
    return set_derivatives


class LeanLoop(SteppingAlgorithm):
    """A lean loop: at base point ``k`` the program ``startup[k]`` (the first points of an
    extrapolation, with less history) or ``programs[k % len(programs)]`` runs on the flat lists
    of ``layout`` (see the module doc); with ``extrapolation`` (the order) the outputs at the
    last three points are kept for the XSET ops."""

    def __init__(self, layout: FlatLayout, programs: Sequence[Sequence[FlatOp]],
                 startup: Sequence[Sequence[FlatOp]] = (), extrapolation: int = 0):
        self.layout = layout
        self.programs = [list(p) for p in programs]
        self.startup = [list(p) for p in startup]
        self.extrapolation = extrapolation

    def run(self, m: "Master", observers: list[Any], rec_keys: list[tuple[str, str]]) -> None:
        res, lay, programs = m.result, self.layout, self.programs
        outs = [m.published[k] for k in lay.out_keys]
        ins = [m.inputs_now[k] for k in lay.in_keys]
        m.attach_flat(lay, outs, ins)
        check = m.check_finite
        spent = [0.0] * len(m.names)
        count = [0] * len(m.names)
        period = len(programs)
        startup, n_startup = self.startup, len(self.startup)
        try:
            if not self.extrapolation:
                for k, t, t1 in fixed_points(m, observers, rec_keys):
                    run_program(m, programs[k % period], outs, ins, t, t1, spent, count, check)
                return
            past1, past2 = outs[:], outs[:]   # (weight 0 until there is such a point)
            for k, t, t1 in fixed_points(m, observers, rec_keys):
                now = outs[:]
                program = startup[k] if k < n_startup else programs[k % period]
                run_program(m, program, outs, ins, t, t1, spent, count, check, (now, past1, past2))
                past1, past2 = now, past1
        finally:
            for i, c in enumerate(m.names):
                res.dostep_time_s[c] += spent[i]
                res.dosteps[c] += count[i]
            m.sync_flat()


class LeanJacobi(LeanLoop):
    """Jacobi (every due FMU steps from the same exchanged values, then the due exchange in
    feedthrough order), multi-rate included: one program per phase ``k mod lcm(rates)``."""

    name = "jacobi"


class LeanGaussSeidel(LeanLoop):
    """Gauss-Seidel on flat buffers: per component in ``order`` one fmi2SetReal of its connected
    inputs (the latest values), fmi2DoStep, one fmi2GetReal of its outputs; then the exchange
    at ``t+h``."""

    name = "gauss-seidel"


class AfterStepJacobi(LeanLoop):
    """Plain Jacobi with outputs sampled right after doStep, every component at the macro step
    (libcosim's and ecos' semantics, the bench's figure of record): per step every fmi2DoStep,
    then one fmi2GetReal of all outputs per component, then one fmi2SetReal of the connected
    inputs per component."""

    name = "jacobi (after-step)"


def lean_stepping(m: "Master") -> LeanLoop | None:
    """The lean loop for ``m``'s algorithm and sampling, or None where only the general path
    runs: algebraic loops (iterated or refused), non-Real ports (no batched exchange plan),
    after-step sampling with multi-rate, a multi-rate period above :data:`MAX_PHASES`."""
    if m.loop_components or m.loops:
        return None
    if m.component_ports() is None:
        return None
    names, rates, h = m.names, m.rates, m.h
    consistent = m.output_sampling == "consistent"
    full = m.exchange_plan(set(names))
    if consistent and full is None:
        return None
    layout = flat_layout(m, full)
    b = _Builder(m, layout)
    order = m.extrapolation_order
    if m.algorithm == "gauss-seidel":
        from .graph import gauss_seidel_order
        end = b.exchange(names, consistent)
        if end is None:
            return None

        def gauss_seidel(k: int) -> list[FlatOp]:
            program: list[FlatOp] = []
            done: set[str] = set()
            for c in gauss_seidel_order(m.system):
                keys = b.inputs_of(c)
                if keys:
                    program.append(b.xset(c, keys, order, k, done, False) if order else b.set(c, keys, False))
                program.append(b.step(c, h))
                program.append(b.get(c, b.outputs_of(c)))
                done.add(c)
            return program + end
        return LeanGaussSeidel(layout, [gauss_seidel(order)], [gauss_seidel(k) for k in range(order)], order)
    period = 1
    for c in names:
        period = period * rates[c] // math.gcd(period, rates[c])
    if period > MAX_PHASES or (period > 1 and not consistent):
        return None
    if order:   # multi-rate is refused with extrapolation (Master): period 1
        end = b.exchange(names, consistent)
        if end is None:
            return None

        def jacobi(k: int) -> list[FlatOp]:
            program: list[FlatOp] = []
            for c in names:
                keys = b.inputs_of(c)
                if keys:   # the values at t_k are set (exchange): only the extrapolation
                    program.append(b.xset(c, keys, order, k, set(), True))
                program.append(b.step(c, h))
            return program + end
        cls = LeanJacobi if consistent else AfterStepJacobi
        return cls(layout, [jacobi(order)], [jacobi(k) for k in range(order)], order)
    cache: dict[tuple[frozenset, frozenset], list[FlatOp]] = {}
    programs = []
    for k in range(period):
        stepping = frozenset(c for c in names if k % rates[c] == 0)
        publishing = frozenset(c for c in names if (k + 1) % rates[c] == 0)
        key = (stepping, publishing)
        if key not in cache:
            end = b.exchange([c for c in names if c in publishing], consistent)
            if end is None:
                return None
            cache[key] = [b.step(c, rates[c] * h) for c in names if c in stepping] + end
        programs.append(cache[key])
    if not consistent:
        return AfterStepJacobi(layout, programs)
    return LeanJacobi(layout, programs)
