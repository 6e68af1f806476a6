"""The co-simulation master on fmpy's ``FMU2Slave``.

Algorithms (see docs/master.md for the details and the reasoning):

* ``"jacobi"`` - fixed step: every FMU steps from the same exchanged values, then the
  outputs are exchanged.  Multi-rate: component ``c`` steps at ``rate[c] * h`` from its
  own communication points; its inputs are sampled there, and its outputs are
  published (held for the others) only when it reaches its next communication point.
* ``"gauss-seidel"`` - the FMUs step one after the other in the order of the
  connection graph (topological order of the component graph; cycles are broken
  deterministically, see :func:`gauss_seidel_order`); each uses the outputs at
  ``t + h`` of those already stepped.

Communication points are ``start + k*h`` (never accumulated).  Exchange at a
communication point follows the direct-feedthrough dependency order of the outputs
(from each FMU's ModelStructure), so feedthrough outputs are consistent with their
inputs.  Cycles of direct feedthrough (algebraic loops) are refused, naming the loop,
or iterated by fixed point with FMU state rollback when ``iterate_loops=True``.
"""
from __future__ import annotations

import logging
import math
import operator
import re
import sys
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from .checks import check_system, convert_value
from .description import MAX_STEPS, System, split_name
from .errors import ParameterValueError, SimulationError, SystemDescriptionError, UsageError
from .fmu import STATUS_NAMES, Instance, load_system_fmus
from .exchange import ComponentPorts, PortOp
from .graph import gauss_seidel_order, port_graph, topo_sccs
from .results import CsvObserver, MemoryObserver, RunResult

__all__ = ["Master", "simulate", "StopCondition"]

log = logging.getLogger("heactv.system.engine.master")

ALGORITHMS = ("jacobi", "gauss-seidel")


# ----------------------------------------------------------------------------------------
# stop condition
# ----------------------------------------------------------------------------------------
_OPS = {">=": operator.ge, "<=": operator.le, ">": operator.gt, "<": operator.lt,
        "==": operator.eq, "!=": operator.ne}


@dataclass(frozen=True)
class StopCondition:
    """``variable op value``, e.g. ``StopCondition.parse("vehicle.x >= 50")``."""
    variable: str
    op: str
    value: float

    @classmethod
    def parse(cls, text: str) -> "StopCondition":
        m = re.fullmatch(r"\s*([\w.\[\]]+)\s*(>=|<=|==|!=|>|<)\s*([-+0-9.eE]+)\s*", str(text))
        if not m:
            raise UsageError(f"stop condition {text!r} is not of the form 'component.variable >= value'")
        split_name(m.group(1), "stop condition variable")
        try:
            value = float(m.group(3))
        except ValueError:
            raise UsageError(f"stop condition {text!r}: {m.group(3)!r} is not a number") from None
        return cls(m.group(1), m.group(2), value)

    def __call__(self, value: float) -> bool:
        return _OPS[self.op](value, self.value)

    def __str__(self) -> str:
        return f"{self.variable} {self.op} {self.value:g}"


# ----------------------------------------------------------------------------------------
# the master
# ----------------------------------------------------------------------------------------
class _Accessor:
    """Fast typed get/set of one variable of one instance."""

    __slots__ = ("inst", "port", "type", "name")

    def __init__(self, inst: Instance, name: str):
        self.inst = inst
        self.name = name
        self.type = inst.var(name).type
        self.port = inst.port([name]) if self.type == "Real" else None

    def get(self, t: float | None = None) -> Any:
        if self.port is not None:
            return self.inst.get_port(self.port, t)[0]
        return self.inst.get(self.name)

    def set(self, value: Any, t: float | None = None) -> None:
        if self.port is not None:
            self.port.values[0] = value
            self.inst.set_port(self.port, t)
        else:
            self.inst.set(self.name, value)


class _Pacer:
    """Real-time pacing: communication point ``t`` is not passed before wall time
    ``wall0 + (t - t0) / factor``; one reached later than that is an overrun (its lateness
    counted in :attr:`report`: ``overruns``, ``worst_lateness_s``, ``points``)."""

    #: a lateness below this is the clock's and the scheduler's jitter, not an overrun [s]
    JITTER = 1e-3

    def __init__(self, factor: float, t0: float):
        self.factor, self.t0 = factor, t0
        self.wall0 = _time.perf_counter()
        self.report = {"factor": factor, "points": 0, "overruns": 0, "worst_lateness_s": 0.0}

    def wait_for(self, t: float) -> None:
        due = self.wall0 + (t - self.t0) / self.factor
        now = _time.perf_counter()
        self.report["points"] += 1
        if now < due:
            _time.sleep(due - now)
        elif now - due > self.JITTER:
            self.report["overruns"] += 1
            self.report["worst_lateness_s"] = max(self.report["worst_lateness_s"], now - due)


class Master:
    """Run a :class:`~heactv.system.engine.description.System`.

    Parameters
    ----------
    system : System
    step : float
        Base communication step ``h`` [s] (default: ``system.experiment.step``).
    stop_time, start_time : float, optional
        Default: the system's experiment.
    algorithm : "jacobi" or "gauss-seidel"
    rates : dict, optional
        ``{component: m}``: the component steps at ``m*h`` (multi-rate, Jacobi only).
        Default: each component's ``rate``.
    iterate_loops : bool
        Iterate algebraic loops by fixed point (with FMU state rollback) instead of
        refusing them; ``tolerance`` (relative+absolute on the loop inputs) and
        ``max_iterations`` per step.
    record : list of str, optional
        ``component.variable`` names to record (default: every output).
    out : path, optional
        Result CSV (incremental); ``flush_every`` rows per flush.
    keep_in_memory : bool
        Also keep the rows in memory (``result.column(name)``).
    stop_condition : str, StopCondition or callable(t, values) -> bool, optional
        Stop before ``stop_time`` when true, e.g. ``"vehicle.x >= 50"``.
    progress : callable(t, start, stop), optional
        Called after each step, and with ``t = start`` right after each FMU is instantiated.
    realtime : float, optional
        Pace the run to the wall clock (simulated seconds per wall second; 1: real time) for
        hardware- and human-in-the-loop use; ``result.realtime`` counts the overruns.
    """

    def __init__(self, system: System, *, step: float | None = None, stop_time: float | None = None,
                 start_time: float | None = None, algorithm: str = "jacobi",
                 rates: dict[str, int] | None = None, iterate_loops: bool = False,
                 tolerance: float = 1e-10, max_iterations: int = 100,
                 record: Sequence[str] | None = None, out: str | Path | None = None,
                 flush_every: int = 1, keep_in_memory: bool = True,
                 stop_condition: Any = None, progress: Callable[[float, float, float], None] | None = None,
                 check_finite: bool = True, fmi_log: Sequence[str] | None = None,
                 isolate: Sequence[str] | str | None = None, step_timeout: float | None = None,
                 realtime: float | None = None, memory_columns: Sequence[str] | None = None,
                 output_sampling: str = "consistent", extrapolation: str | None = None):
        self.system = system
        self.h = float(step if step is not None else (system.experiment.step if system.experiment.step else 0.0))
        self.start = float(start_time if start_time is not None else system.experiment.start_time)
        self.stop = float(stop_time if stop_time is not None else system.experiment.stop_time)
        if not (math.isfinite(self.h) and self.h > 0):
            raise UsageError(f"step size must be > 0, got {self.h!r}")
        if not (math.isfinite(self.stop) and self.stop > self.start):
            raise UsageError(f"stop time {self.stop!r} must be greater than start time {self.start!r}")
        if algorithm not in ALGORITHMS:
            raise UsageError(f"unknown algorithm {algorithm!r}; choose one of {', '.join(ALGORITHMS)}")
        self.algorithm = algorithm
        self.rates = {n: c.rate for n, c in system.components.items()}
        for n, m in (rates or {}).items():
            system.component(n)
            if isinstance(m, float) and m.is_integer():
                m = int(m)
            if not isinstance(m, int) or isinstance(m, bool) or m < 1:
                raise UsageError(f"rate of component {n!r} must be a whole multiple (>= 1) of the "
                                 f"base step, got {m!r}")
            self.rates[n] = m
        if algorithm == "gauss-seidel" and any(m != 1 for m in self.rates.values()):
            raise UsageError("multi-rate stepping is implemented for the Jacobi algorithm only")
        n_steps = (self.stop - self.start) / self.h
        if not (self.h >= sys.float_info.min and n_steps <= MAX_STEPS):
            raise UsageError(f"step size {self.h!r} s makes {n_steps:.3g} steps over {self.stop - self.start!r} s "
                             f"(at most {MAX_STEPS:.0e})")
        self.n_steps = int(round(n_steps))
        if abs(n_steps - self.n_steps) > 1e-9 * max(1.0, n_steps):
            raise UsageError(f"stop - start = {self.stop - self.start!r} s is not a whole multiple of "
                             f"the step {self.h!r} s")
        for n, m in self.rates.items():
            if self.n_steps % m:
                raise UsageError(f"component {n!r}: its step {m}*h = {m * self.h!r} s does not divide "
                                 f"the run length {self.stop - self.start!r} s")
        self.iterate_loops = iterate_loops
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)
        # a name given twice is one column
        self.record_names = list(dict.fromkeys(record)) if record is not None else None
        self.out = Path(out) if out is not None else None
        self.flush_every = flush_every
        self.keep_in_memory = keep_in_memory
        if isinstance(stop_condition, str):
            stop_condition = StopCondition.parse(stop_condition)
        self.stop_condition = stop_condition
        self.progress = progress
        self.check_finite = check_finite
        self.fmi_log = fmi_log
        #: components whose FMU runs in a child process ("all": every one); docs/isolation.md
        if isinstance(isolate, str) and isolate != "all":
            raise UsageError(f"isolate must be 'all' or a list of component names, got {isolate!r}")
        if isolate is not None and isolate != "all":
            for n in isolate:
                system.component(n)   # an unknown name: UsageError naming it
        if step_timeout is not None and not (math.isfinite(step_timeout) and step_timeout > 0):
            raise UsageError(f"step_timeout must be a finite number > 0 [s], got {step_timeout!r}")
        self.isolate = isolate
        self.step_timeout = step_timeout
        if realtime is not None and not (math.isfinite(realtime) and realtime > 0):
            raise UsageError(f"realtime factor must be a finite number > 0, got {realtime!r}")
        #: pace the communication points to the wall clock: simulated time / wall time = realtime
        self.realtime = realtime
        self._pace: _Pacer | None = None
        #: with ``keep_in_memory``: the recorded columns kept in memory (None: all of them)
        self.memory_columns = memory_columns
        if output_sampling not in ("consistent", "after-step"):
            raise UsageError(f"output_sampling must be 'consistent' or 'after-step', got {output_sampling!r}")
        self.output_sampling = output_sampling
        from .algorithms import EXTRAPOLATIONS
        if extrapolation is None:
            extrapolation = system.experiment.extrapolation
        if extrapolation not in EXTRAPOLATIONS:
            raise UsageError(f"extrapolation must be one of {', '.join(EXTRAPOLATIONS)}, got {extrapolation!r}")
        #: input extrapolation of the coupling signals (docs/master.md, "Higher-order coupling")
        self.extrapolation = extrapolation
        self.extrapolation_order = EXTRAPOLATIONS[extrapolation]
        if self.extrapolation_order and any(m != 1 for m in self.rates.values()):
            raise UsageError(f"extrapolation {extrapolation!r} is implemented with every component at the "
                             f"base step only (no multi-rate)")
        self._interrupt = False
        self.instances: dict[str, Instance] = {}
        #: batched exchange plans per set of due components (:meth:`exchange_plan`); None
        #: until the instances exist
        self._plans: dict[frozenset, Any] | None = None
        #: batched after-step ports (:meth:`component_ports`); False: not built yet
        self._ports_after_step: Any = False
        #: a lean loop's flat lists (layout, outputs, inputs): :meth:`attach_flat`
        self._flat: tuple[Any, list[float], list[float]] | None = None
        #: the recorded row's gather from the flat outputs: (keys, gather or None, outputs list)
        self._row_getter: tuple[Any, Any, Any] | None = None
        self.result = RunResult(start_time=self.start, end_time=self.start)

    def interrupt(self) -> None:
        """Ask the run to stop after the current step (status "interrupted")."""
        self._interrupt = True

    # -- setup -------------------------------------------------------------------------
    def _prepare(self) -> None:
        sysm = self.system
        self.fmus = load_system_fmus(sysm)
        # plain Jacobi with outputs sampled after doStep delays every loop by one step
        # (libcosim's semantics), so loops need no refusal/iteration there
        self._plain = self.output_sampling == "after-step"
        self.result.warnings = check_system(sysm, self.fmus, iterate_loops=self.iterate_loops or self._plain)
        if self.stop_condition is not None and isinstance(self.stop_condition, StopCondition):
            c, v = split_name(self.stop_condition.variable)
            if c not in self.fmus or v not in self.fmus[c].variables:
                raise UsageError(f"stop condition {self.stop_condition}: unknown variable "
                                 f"{self.stop_condition.variable!r}")
        self.names = list(sysm.components)
        self._names_frozen = frozenset(self.names)
        self.src_of: dict[tuple[str, str], tuple[str, str]] = {
            (c.dst_component, c.dst_variable): (c.src_component, c.src_variable) for c in sysm.connections}
        # output ports in direct-feedthrough dependency order (SCCs = loops)
        nodes, succ = port_graph(sysm, self.fmus)
        self.port_order = topo_sccs(nodes, succ)
        self.loops = [s for s in self.port_order if len(s) > 1 or s[0] in succ.get(s[0], ())]
        if self._plain:
            self.loops = []
        self.loop_components = sorted({c for s in self.loops for c, _ in s}, key=self.names.index)
        if self.loop_components:
            slow = [c for c in self.loop_components if self.rates[c] != 1]
            if slow:
                raise UsageError(f"components {', '.join(slow)} are in an algebraic loop: iterating a loop "
                                 f"is implemented at the base step only (rate 1)")
            for c in self.loop_components:
                if not self.fmus[c].capabilities.get("canGetAndSetFMUstate"):
                    raise SystemDescriptionError(
                        f"component {c!r} is in an algebraic loop but its FMU cannot get/set its state "
                        f"(canGetAndSetFMUstate is false), so the loop cannot be iterated")
        self.loop_inputs = [(c, v) for s in self.loops for (c, v) in s
                            if self.fmus[c].variables[v].causality == "input" and (c, v) in self.src_of]
        if self.record_names is None:
            self.record_names = [f"{c}.{v.name}" for c in self.names for v in self.fmus[c].outputs]
        for r in self.record_names:
            c, v = split_name(r, "recorded variable")
            if c not in self.fmus:
                raise UsageError(f"recorded variable {r!r}: unknown component {c!r}")
            if v not in self.fmus[c].variables:
                raise UsageError(f"recorded variable {r!r}: component {c!r} has no variable {v!r}")

    def _new_instance(self, name: str):
        """An :class:`~.fmu.Instance`, or for an isolated component its child-process proxy
        (:class:`~.isolation.IsolatedInstance`, the same interface)."""
        isolated = self.isolate == "all" or (self.isolate is not None and not isinstance(self.isolate, str)
                                             and name in self.isolate)
        if isolated:
            from .isolation import IsolatedInstance
            return IsolatedInstance(self.fmus[name], name, fmi_log=self.fmi_log, timeout=self.step_timeout)
        return Instance.acquire(self.fmus[name], name, fmi_log=self.fmi_log)

    def _instantiate(self) -> None:
        for name in self.names:
            inst = self._new_instance(name)
            self.instances[name] = inst
            if self.progress is not None:
                # the caller's hook right after each instantiation too: an FMU may change the
                # process's state there (the CLI puts back its signal handlers in this hook)
                self.progress(self.start, self.start, self.stop)
            self.result.dostep_time_s[name] = 0.0
            self.result.dosteps[name] = 0
        self.acc: dict[tuple[str, str], _Accessor] = {}
        for name in self.names:
            fmu = self.fmus[name]
            for v in fmu.variables.values():
                if v.causality in ("input", "output"):
                    self.acc[(name, v.name)] = _Accessor(self.instances[name], v.name)
        for r in self.record_names:
            key = tuple(split_name(r))
            if key not in self.acc:
                self.acc[key] = _Accessor(self.instances[key[0]], key[1])

    def _apply_values(self, when: str) -> None:
        """Parameters (fixed/tunable) and start values, after instantiate and in init mode."""
        for name, comp in self.system.components.items():
            inst = self.instances[name]
            for pname, value in {**comp.start_values, **comp.parameters}.items():
                var = inst.var(pname)
                value = convert_value(value, var.type, f"{name}.{pname}")
                try:
                    inst.set(pname, value)
                except SimulationError as exc:
                    raise SimulationError(f"setting {name}.{pname} = {value!r} ({when}) failed: {exc}",
                                          component=name, time=self.start, log=list(inst.log)) from None

    # -- exchange ----------------------------------------------------------------------
    def exchange(self, due: Iterable[str], t: float) -> None:
        """At communication point ``t`` for the components in ``due``: set their inputs from
        the published values and read (publish) their outputs, in feedthrough order."""
        if self.output_sampling == "after-step" and self._stepping:
            # libcosim's semantics: outputs sampled right after doStep, then transferred
            comps = self.names if due is self.names else [c for c in self.names if c in set(due)]
            ports = self._ports_after_step
            if ports is False:
                ports = self._ports_after_step = self.component_ports()
            if ports is None:
                self.read_outputs(comps, t)
                self.set_inputs(comps, t)
                return
            for c in comps:   # batched: one fmi2GetReal per component, then one fmi2SetReal
                self.run_plan((ports[c].outputs,), t)
            for c in comps:
                if ports[c].inputs is not None:
                    self.run_plan((ports[c].inputs,), t)
            return
        fdue = self._names_frozen if due is self.names else frozenset(due)
        plan = self._plans.get(fdue, False) if self._plans is not None else None
        if plan is False:
            plan = self._plans[fdue] = self.exchange_plan(set(fdue))
        if plan is not None:
            self.run_plan(plan, t)
            return
        due = set(fdue)
        pub = self.published
        done: set[tuple[str, str]] = set()
        for scc in self.port_order:
            for key in scc:
                c = key[0]
                if c not in due:
                    continue
                if key in self.input_keys:
                    src = self.src_of.get(key)
                    if src is not None and src in pub:  # (not yet published: inside a loop at init)
                        val = pub[src]
                        self.acc[key].set(val, t)
                        self.inputs_now[key] = val
                    done.add(key)
                else:
                    val = self.acc[key].get(t)
                    if self.check_finite and isinstance(val, float) and not math.isfinite(val):
                        self.not_finite(c, [key[1]], [val], t)
                    pub[key] = val

    def exchange_plan(self, due: set[str]) -> list[PortOp] | None:
        """The exchange as few batched FMI calls: a topological order of the port graph
        (restricted to the components in ``due``) that groups the inputs/outputs of one
        component into one ``fmi2SetReal``/``fmi2GetReal`` whenever the dependencies allow, as
        :class:`~.exchange.PortOp`.  None (per-variable path) with algebraic loops or non-Real
        variables."""
        if self.loops:
            return None
        nodes: list[tuple[str, str]] = []
        for c in self.names:
            if c not in due:
                continue
            for v in self.fmus[c].variables.values():
                if v.causality == "output" or (v.causality == "input" and (c, v.name) in self.src_of):
                    if v.type != "Real":
                        return None
                    nodes.append((c, v.name))
        node_set = set(nodes)
        succ = {n: [] for n in nodes}
        indeg = {n: 0 for n in nodes}
        for c in set(due):
            fmu = self.fmus[c]
            for out in fmu.outputs:
                for u in fmu.feedthrough_inputs(out.name):
                    if (c, u) in node_set:
                        succ[(c, u)].append((c, out.name))
                        indeg[(c, out.name)] += 1
        for dst, src in self.src_of.items():
            if dst in node_set and src in node_set:
                succ[src].append(dst)
                indeg[dst] += 1
        is_in = {n: self.fmus[n[0]].variables[n[1]].causality == "input" for n in nodes}
        pos = {n: i for i, n in enumerate(nodes)}
        ready = [n for n in nodes if indeg[n] == 0]
        groups: list[tuple[bool, str, list[tuple[str, str]]]] = []
        left: dict[tuple[bool, str], int] = {}   # unscheduled ports per (direction, component)
        for n in nodes:
            left[(is_in[n], n[0])] = left.get((is_in[n], n[0]), 0) + 1
        while ready:
            # next: a (component, direction) all of whose remaining ports are ready (one call
            # for all of them), else the one with the most ready ports; all ready ones at once
            count: dict[tuple[bool, str], int] = {}
            for n in ready:
                count[(is_in[n], n[0])] = count.get((is_in[n], n[0]), 0) + 1
            best = max(count, key=lambda g: (count[g] == left[g], count[g], g[0],
                                             -min(pos[n] for n in ready if (is_in[n], n[0]) == g)))
            left[best] -= count[best]
            batch = sorted((n for n in ready if (is_in[n], n[0]) == best), key=pos.__getitem__)
            ready = [n for n in ready if (is_in[n], n[0]) != best]
            groups.append((best[0], best[1], batch))
            for n in batch:
                for w in succ[n]:
                    indeg[w] -= 1
                    if indeg[w] == 0:
                        ready.append(w)
        if sum(len(g[2]) for g in groups) != len(nodes):  # pragma: no cover - a cycle
            return None
        plan = []
        for inp, c, keys in groups:
            inst = self.instances[c]
            port = inst.port([v for _, v in keys])
            # inputs: an itemgetter of the source keys (C-level gather from the published values)
            plan.append(PortOp(inp, c, port, operator.itemgetter(*[self.src_of[k] for k in keys]) if inp else keys,
                               keys))
        return plan

    def component_ports(self) -> dict[str, ComponentPorts] | None:
        """Per component, the Gauss-Seidel exchange as two batched :class:`~.exchange.PortOp`: its
        connected inputs (one ``fmi2SetReal``; None if it has none) and all its outputs (one
        ``fmi2GetReal``).  None (per-variable path) with algebraic loops or non-Real ports."""
        if self.loops:
            return None
        out: dict[str, tuple[list | None, list]] = {}
        for c in self.names:
            fmu = self.fmus[c]
            in_keys = [(c, v.name) for v in fmu.inputs if (c, v.name) in self.src_of]
            out_keys = [(c, v.name) for v in fmu.outputs]
            if any(fmu.variables[k[1]].type != "Real" for k in in_keys + out_keys):
                return None
            inst = self.instances[c]
            op_in = PortOp(True, c, inst.port([k[1] for k in in_keys]),
                           operator.itemgetter(*[self.src_of[k] for k in in_keys]), in_keys) if in_keys else None
            op_out = PortOp(False, c, inst.port([k[1] for k in out_keys]), out_keys, out_keys)
            out[c] = ComponentPorts(op_in, op_out)
        return out

    def run_plan(self, plan: list[PortOp], t: float) -> None:
        """Run batched exchange ops (see :meth:`exchange_plan`): the value moves are
        C-level (``operator.itemgetter``, ``dict.update``), and the finiteness of a whole
        port is checked through its sum (finite values whose sum overflows are then
        checked one by one)."""
        pub, now, check = self.published, self.inputs_now, self.check_finite
        insts = self.instances
        for inp, c, port, refs, keys in plan:
            vals = port.values
            n = port.n
            if inp:
                got = refs(pub)
                if n == 1:
                    vals[0] = got
                    now[keys[0]] = got
                else:
                    vals[:n] = got
                    now.update(zip(keys, got))
                insts[c].set_port(port, t)
            else:
                insts[c].get_port(port, t)
                got = vals[:n]
                if check and not math.isfinite(sum(got)):
                    self.not_finite(c, [k[1] for k in keys], got, t)
                pub.update(zip(keys, got))

    def do_step(self, name: str, t: float, h: float, *, discard_ok: bool = False) -> bool:
        """fmi2DoStep with timing and counting.  Error/Fatal (and Discard unless
        ``discard_ok``) raise SimulationError; returns False on an accepted Discard."""
        inst = self.instances[name]
        t0 = _time.perf_counter()
        st = inst.do_step(t, h)
        self.result.dostep_time_s[name] += _time.perf_counter() - t0
        self.result.dosteps[name] += 1
        if st == 2 and discard_ok:
            return False
        if st > 1:
            self._step_failed(name, inst, st, t, h)
        return True

    def step_loops(self, comps: list[str], t: float, h: float) -> None:
        """Fixed-point iteration of the algebraic loops over one step.

        The loop inputs are guessed (the values at ``t``), the loop FMUs step, their outputs
        at ``t+h`` are read and mapped through the connections to new loop inputs; if these
        differ by more than the tolerance, the FMU states are restored and the step is
        repeated with the new inputs.  No getReal follows a setFMUstate without a doStep.
        """
        insts = {c: self.instances[c] for c in comps}
        states = {c: insts[c].get_state() for c in comps}
        try:
            guess = {k: self.inputs_now.get(k, self.published[self.src_of[k]]) for k in self.loop_inputs}
            for it in range(1, self.max_iterations + 1):
                for k, v in guess.items():
                    self.acc[k].set(v, t)
                for c in comps:
                    self.do_step(c, t, h)
                self.result.loop_iterations += 1
                outs = {self.src_of[k]: self.acc[self.src_of[k]].get(t + h) for k in self.loop_inputs}
                new = {k: outs[self.src_of[k]] for k in self.loop_inputs}
                err = max((abs(new[k] - guess[k]) / (1.0 + abs(new[k])) for k in new), default=0.0)
                if not math.isfinite(err):
                    raise SimulationError(f"algebraic loop iteration diverged (non-finite) at t={t!r} s",
                                          time=t)
                if err <= self.tolerance:
                    for k, v in new.items():
                        self.inputs_now[k] = v
                    for src, v in outs.items():
                        self.published[src] = v
                    return
                for c in comps:
                    insts[c].set_state(states[c])
                guess = new
            raise SimulationError(f"algebraic loop ({', '.join(comps)}) did not converge in "
                                  f"{self.max_iterations} iterations at t={t!r} s (last change {err:.3g}, "
                                  f"tolerance {self.tolerance:g})", time=t, detail="loop")
        finally:
            for c in comps:
                try:
                    insts[c].free_state(states[c])
                except Exception:  # pragma: no cover
                    pass

    def _init_loops(self, t: float) -> None:
        """Initialization-mode fixed point: exchange until the loop inputs settle."""
        for _ in range(self.max_iterations):
            before = {k: self.inputs_now.get(k) for k in self.loop_inputs}
            self.exchange(self.names, t)
            err = max((abs(self.inputs_now[k] - before[k]) / (1.0 + abs(self.inputs_now[k]))
                       if before[k] is not None else math.inf for k in self.loop_inputs), default=0.0)
            if err <= self.tolerance:
                return
        raise SimulationError(f"algebraic loop initialization did not converge in {self.max_iterations} "
                              f"iterations", time=t, detail="loop")

    # -- run -----------------------------------------------------------------------------
    def run(self) -> RunResult:
        """Run; returns the :class:`RunResult`.  On an FMU failure raises SimulationError
        (with ``.result`` set, status "failed") after flushing the results and freeing
        every instance."""
        res = self.result
        wall0 = _time.perf_counter()
        observers: list[Any] = []
        try:
            self._stepping = False
            self._prepare()
            res.columns = ["time", *self.record_names]
            if self.keep_in_memory:
                res.memory = MemoryObserver(self.record_names, keep=self.memory_columns)
                observers.append(res.memory)
            if self.out is not None:
                observers.append(CsvObserver(self.out, self.record_names, self.flush_every))
                res.csv_path = self.out
            self._instantiate()
            self._plans = {}                         # batched exchange plans (exchange_plan)
            self._ports_after_step = False           # batched after-step ports (component_ports)
            self.input_keys = {k for k in self.acc if self.fmus[k[0]].variables[k[1]].causality == "input"}
            self.published: dict[tuple[str, str], Any] = {}
            self.inputs_now: dict[tuple[str, str], Any] = {}
            rec_keys = [tuple(split_name(r)) for r in self.record_names]
            # initialization: values after instantiate, then in initialization mode
            self._apply_values("after instantiate")
            for n in self.names:
                self.instances[n].setup_experiment(self.start, self.stop)
            for n in self.names:
                self.instances[n].enter_initialization_mode()
            self._apply_values("in initialization mode")
            if self.loops:
                self._init_loops(self.start)
            else:
                self.exchange(self.names, self.start)
            for n in self.names:
                try:
                    self.instances[n].exit_initialization_mode()
                except SimulationError as exc:
                    bad = _invalid_parameter(self.instances[n].log)
                    if bad is not None:  # the components' validation refused a value: bad input
                        pname, pval, valid = bad
                        src = f"{self.system.source}: " if self.system.source else ""
                        raise ParameterValueError(
                            f"{src}component {n!r} ({self.fmus[n].path.name}): parameter {pname} = {pval} "
                            f"is invalid; valid range: {valid}", component=n, parameter=pname,
                            value=pval, valid=valid, time=self.start) from None
                    raise SimulationError(f"FMU {n!r}: fmi2ExitInitializationMode failed (invalid "
                                          f"parameters?): {exc}", component=n, time=self.start,
                                          detail=exc.detail, log=list(self.instances[n].log)) from None
            # step mode at t0: exchange again (outputs now reflect the parameters)
            self._stepping = self._plain
            self.exchange_all(self.start)
            self._stepping = True

            self.stepping().run(self, observers, rec_keys)
        except SimulationError as exc:
            res.status, res.reason = "failed", str(exc)
            exc.result = res
            raise
        except KeyboardInterrupt:
            res.status, res.reason = "interrupted", f"interrupted at t={res.end_time:g} s"
            raise
        finally:
            for o in observers:
                try:
                    o.close()
                except Exception:  # pragma: no cover
                    pass
            self._free()
            res.wall_time_s = _time.perf_counter() - wall0
        return res

    def stepping(self):
        """The time-stepping scheme of this run (:mod:`.algorithms`), one interface for all:
        the lean loop of the algorithm and output sampling (:func:`~.algorithms.lean_stepping`:
        Jacobi with multi-rate, Gauss-Seidel, after-step Jacobi) where the system allows it, else
        the general Jacobi (multi-rate, loops) or Gauss-Seidel.
        :class:`~.adaptive.AdaptiveMaster` gives its error-controlled step instead."""
        from .algorithms import GaussSeidel, Jacobi, lean_stepping
        lean = lean_stepping(self)
        if lean is not None:
            return lean
        if self.extrapolation_order:
            raise UsageError(f"extrapolation {self.extrapolation!r} needs the batched exchange: no algebraic "
                             f"loop and only Real inputs and outputs")
        if self.algorithm == "gauss-seidel":
            return GaussSeidel(gauss_seidel_order(self.system))
        return Jacobi()

    def communication_point(self, observers: list[Any], rec_keys: list[tuple[str, str]], t: float,
                             k: int, at_stop: bool) -> bool:
        """At communication point ``t`` (the ``k``-th): record, report progress, then True (with
        the result's status and reason set) if the run ends here: stop time reached (``at_stop``),
        stop condition met or interrupted.  Shared by every stepping loop."""
        res = self.result
        if self.realtime is not None:
            if self._pace is None:   # the first communication point starts the clock
                self._pace = _Pacer(self.realtime, t)
                res.realtime = self._pace.report
            self._pace.wait_for(t)
        self.record(observers, t, rec_keys)
        res.steps, res.end_time = k, t
        if self.progress is not None:
            self.progress(t, self.start, self.stop)
        if at_stop:
            res.status, res.reason = "completed", f"stop time {self.stop:g} s reached"
            return True
        cond = self.stop_condition
        if cond is not None:
            hit = cond(self._value(tuple(split_name(cond.variable)))) if isinstance(cond, StopCondition) \
                else cond(t, self._values_dict(rec_keys))
            if hit:
                res.status, res.reason = "stopped", f"stop condition {cond} met at t={t:g} s"
                return True
        if self._interrupt:
            res.status, res.reason = "interrupted", f"interrupted at t={t:g} s"
            return True
        return False

    def attach_flat(self, layout: Any, outs: list[float], ins: list[float]) -> None:
        """A lean loop's flat lists (:mod:`.algorithms`): the values of every output and every
        connected input, in ``layout``'s slots.  From now on recording and the stop condition
        read them (:meth:`record`, :meth:`_value`); :meth:`sync_flat` copies them into
        ``published`` and ``inputs_now`` (at the end of the run)."""
        self._flat = (layout, outs, ins)
        self._row_getter = None

    def sync_flat(self) -> None:
        """``published`` and ``inputs_now`` from the lean loop's flat lists (see :meth:`attach_flat`)."""
        if self._flat is None:
            return
        layout, outs, ins = self._flat
        self.published.update(zip(layout.out_keys, outs))
        self.inputs_now.update(zip(layout.in_keys, ins))

    def step_status(self, c: str, inst: Instance, st: int, t: float, h: float) -> None:
        """A non-OK fmi2DoStep status of the lean loop (the raw call), as :meth:`do_step` sees it
        through :meth:`Instance.do_step`: a Discard that logged Error/Fatal is that status."""
        if st == 2 and inst.worst_logged > 2:
            st = inst.worst_logged
        if st > 1:
            self._step_failed(c, inst, st, t, h)

    @staticmethod
    def _step_failed(c: str, inst: Instance, st: int, t: float, h: float) -> None:
        """The one failure of a doStep status Discard (not accepted), Error or Fatal."""
        label = STATUS_NAMES[st] if st < len(STATUS_NAMES) else str(st)
        raise SimulationError(f"FMU {c!r}: fmi2DoStep(t={t!r} s, h={h!r} s) returned {label}",
                              component=c, time=t, detail=label, log=list(inst.log))

    def not_finite(self, c: str, names: Sequence[str], values: Sequence[float], t: float) -> None:
        """The one failure of a non-finite output: the first of ``names`` whose value is not finite
        (all values finite: their sum overflowed, nothing to report)."""
        for name, v in zip(names, values):
            if not math.isfinite(v):
                raise SimulationError(f"FMU {c!r}: output {name} = {v!r} is not finite at t={t!r} s",
                                      component=c, time=t, detail=name, log=list(self.instances[c].log))

    def exchange_all(self, t: float) -> None:
        if self.loops:
            # step mode at t0 (no FMU state was restored): iterate the exchange to a fixed point
            self._init_loops(t)
        else:
            self.exchange(self.names, t)

    def set_inputs(self, comps: list[str], t: float) -> None:
        for c in comps:
            for v in self.fmus[c].inputs:
                key = (c, v.name)
                src = self.src_of.get(key)
                if src is not None:
                    val = self.published[src]
                    self.acc[key].set(val, t)
                    self.inputs_now[key] = val

    def read_outputs(self, comps: list[str], t: float) -> None:
        for c in comps:
            for v in self.fmus[c].outputs:
                key = (c, v.name)
                val = self.acc[key].get(t)
                if self.check_finite and isinstance(val, float) and not math.isfinite(val):
                    self.not_finite(c, [v.name], [val], t)
                self.published[key] = val

    def _value(self, key: tuple[str, str]) -> Any:
        flat = self._flat
        if flat is not None:   # a lean loop's flat lists are the current values
            layout, outs, ins = flat
            i = layout.out_slot.get(key)
            if i is not None:
                return outs[i]
            i = layout.in_slot.get(key)
            if i is not None:
                return ins[i]
        if key in self.published:
            return self.published[key]
        if key in self.inputs_now:
            return self.inputs_now[key]
        return self.acc[key].get()

    def _values_dict(self, keys) -> dict[str, Any]:
        return {f"{c}.{v}": self._value((c, v)) for c, v in keys}

    def record(self, observers, t: float, keys) -> None:
        if not observers:
            return
        row = self._flat_row(keys)
        if row is None:
            row = [self._value(k) for k in keys]
        for o in observers:
            o.write(t, row)

    def _flat_row(self, keys) -> Sequence[Any] | None:
        """The recorded row straight from a lean loop's outputs list (one C-level gather) when
        every recorded variable is an output; None otherwise."""
        flat = self._flat
        if flat is None:
            return None
        getter = self._row_getter
        if getter is None or getter[0] is not keys:
            layout, outs, _ = flat
            slots = [layout.out_slot.get(k) for k in keys]
            gather = None
            if keys and None not in slots:
                gather = operator.itemgetter(*slots)
                if len(slots) == 1:
                    one = gather
                    gather = lambda values: (one(values),)   # noqa: E731
            getter = self._row_getter = (keys, gather, outs)
        _, gather, outs = getter
        return gather(outs) if gather is not None else None

    def _free(self) -> None:
        """fmi2Terminate when possible, then fmi2Reset into the instance pool (fmi2FreeInstance
        after a failure); never unload the library."""
        for name, inst in self.instances.items():
            terminated = False
            try:
                if self.result.status in ("completed", "stopped", "interrupted"):
                    inst.terminate()
                    terminated = True
            except Exception:
                pass
            # a terminated instance is reset for the next run of this FMU (Instance.release)
            if terminated:
                inst.release()
            else:
                inst.free()
        self.instances = {}


_INVALID_PARAMETER = re.compile(r"parameter (\S+) = (.+?) is invalid; valid range: (.+)$")


def _invalid_parameter(log: Iterable[str]) -> tuple[str, str, str] | None:
    """(name, value, valid range) of a ParameterError an FMU logged at status Error."""
    for line in log:
        if line.startswith("[Error]") or line.startswith("[Fatal]"):
            m = _INVALID_PARAMETER.search(line.strip().splitlines()[0])
            if m:
                return m.group(1), m.group(2), m.group(3)
    return None


def simulate(system: System, **kwargs: Any) -> RunResult:
    """Run ``system`` with :class:`Master` (keyword arguments as for Master)."""
    return Master(system, **kwargs).run()
