"""Monolithic reference: the same component equations as one ODE, integrated by scipy.

No FMI is involved: the components of a :class:`~heactv.system.engine.description.System` are
instantiated directly (``heactv.components``), their outputs are evaluated at every
right-hand-side call in a *variable-level* direct-feedthrough schedule (repeated passes;
a component-level order does not exist in the vehicle system, see
:meth:`MonolithicSystem._feedthrough_order`), and the whole state vector is integrated
with :func:`scipy.integrate.solve_ivp` at tight tolerance.  This is the reference that the
co-simulation error study compares against (docs/accuracy.md): the difference between
the two is the error that the coupling (macro step, zero-order hold of the inputs,
Jacobi or Gauss-Seidel order) adds.

Sample-and-hold states that a co-simulation uses to break an algebraic loop (the
controller's ``v_bus_held``) can be given as ``holds={"comp.state": "comp.output"}``: the
reference then takes their continuous limit (state = output, by fixed-point iteration),
which is what the co-simulation converges to as the macro step goes to zero.

Discrete-time components (sensors, estimator) have no place in a continuous reference.
Other discrete state updates (``update_discrete``: the IC-engine hysteresis, clips) are
applied at segment ends only; ``discrete_changes`` counts the output times at which they
would have acted (0 in a 20 s default run: exact).
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np
from scipy.integrate import solve_ivp

from ...components._subsystem import Subsystem
from ..engine.description import System
from ..engine.errors import SystemDescriptionError

__all__ = ["MonolithicSystem"]


class MonolithicSystem:
    """One ODE from a system of heactv components.

    Parameters
    ----------
    system : System
        Components, connections and parameters (component names select the model
        class via ``models`` or :func:`heactv.fmus.catalog.model_classes`).
    models : mapping, optional
        ``{component: Subsystem class}`` for components whose name is not an FMU name.
    """

    def __init__(self, system: System, models: Mapping[str, type] | None = None,
                 holds: Mapping[str, str] | None = None, hold_tol: float = 1e-12):
        if models is None:
            from ...fmus.catalog import model_classes
            models = model_classes()
        self.system = system
        self.models: dict[str, Subsystem] = {}
        for name, comp in system.components.items():
            cls = models.get(name) or models.get(comp.fmu.stem)
            if cls is None:
                raise SystemDescriptionError(f"no component model for {name!r} ({comp.fmu.name})")
            params = {k: v for k, v in comp.parameters.items()
                      if k in {i.name for i in cls.params_class.info()}}
            self.models[name] = cls(cls.params_class.from_flat(params))
        self.names = list(self.models)
        sizes = [len(self.models[n].states) for n in self.names]
        offsets = np.cumsum([0] + sizes)
        self.slices = {n: slice(int(offsets[i]), int(offsets[i + 1])) for i, n in enumerate(self.names)}
        self.n_states = int(offsets[-1])
        # wiring: for each component, (input index, source component, output index)
        self.wires: dict[str, list[tuple[int, str, int]]] = {n: [] for n in self.names}
        for c in system.connections:
            if c.src_component not in self.models or c.dst_component not in self.models:
                continue
            src, dst = self.models[c.src_component], self.models[c.dst_component]
            self.wires[c.dst_component].append(
                (dst.index("inputs")[c.dst_variable], c.src_component, src.index("outputs")[c.src_variable]))
        self.fixed_inputs = {}
        for n in self.names:
            u = self.models[n].default_inputs()
            idx = self.models[n].index("inputs")
            for k, v in system.components[n].start_values.items():
                if k in idx:
                    u[idx[k]] = float(v)
            self.fixed_inputs[n] = u
        self.order = self._feedthrough_order()
        # sample-and-hold states solved as their continuous limit: state := output
        self.holds: list[tuple[str, int, str, int]] = []
        for st, outp in (holds or {}).items():
            cs, ss = st.split(".", 1)
            co, oo = outp.split(".", 1)
            if cs not in self.models or co not in self.models:
                raise SystemDescriptionError(f"hold {st} <- {outp}: unknown component")
            self.holds.append((cs, self.models[cs].index("states")[ss], co,
                               self.models[co].index("outputs")[oo]))
        self.hold_tol = float(hold_tol)
        self.max_hold_iterations = 0

    def _feedthrough_order(self) -> list[str]:
        """Evaluation schedule of the outputs: components in repeated passes.

        Feedthrough is resolved at the *variable* level (a component-level order does not
        exist in the vehicle system: ``vehicle.a_x`` needs ``terrain.F_traction``, which
        needs ``vehicle.z``).  The level of an output is 0 when it depends on states only
        (or on unconnected inputs) and ``1 + max(level of the outputs feeding its direct
        inputs)`` otherwise.  Evaluating every component once per pass, with the latest
        values, makes all outputs of level <= k exact after pass k (induction), so
        ``max level + 1`` passes give the exact outputs.  A cycle is an algebraic loop and
        is refused.
        """
        level: dict[tuple[str, str], int] = {}
        visiting: set[tuple[str, str]] = set()
        src_of: dict[tuple[str, str], tuple[str, str]] = {}
        for n, wires in self.wires.items():
            model = self.models[n]
            for i_in, src, i_out in wires:
                src_of[(n, model.inputs[i_in].name)] = (src, self.models[src].outputs[i_out].name)

        def lev(node: tuple[str, str]) -> int:
            if node in level:
                return level[node]
            if node in visiting:
                raise SystemDescriptionError(
                    f"algebraic loop of direct feedthrough through {node[0]}.{node[1]}")
            visiting.add(node)
            comp, out = node
            best = 0
            for inp in self.models[comp].feedthrough.get(out, ()):
                s = src_of.get((comp, inp))
                if s is not None:
                    best = max(best, lev(s) + 1)
            visiting.discard(node)
            level[node] = best
            return best

        for n in self.names:
            for s in self.models[n].outputs:
                lev((n, s.name))
        self.n_passes = 1 + max(level.values(), default=0)
        self.levels = level
        # pass k needs only the components with an output of level k (all lower levels are
        # exact already; a later evaluation only recomputes exact values)
        self.pass_members = [[n for n in self.names if k == 0 or any(
            level[(n, s.name)] == k for s in self.models[n].outputs)] for k in range(self.n_passes)]
        return list(self.names)

    def initial_state(self) -> np.ndarray:
        return np.concatenate([self.models[n].initial_state() for n in self.names]) \
            if self.n_states else np.zeros(0)

    def _evaluate_once(self, t: float, X: np.ndarray):
        us = {n: self.fixed_inputs[n].copy() for n in self.names}
        ys: dict[str, np.ndarray] = {}
        for k in range(self.n_passes):
            for n in self.pass_members[k]:
                u = us[n]
                for i_in, src, i_out in self.wires[n]:
                    if src in ys:
                        u[i_in] = ys[src][i_out]
                ys[n] = self.models[n].outputs_of(t, X[self.slices[n]], u)
        # the inputs that go with the final (exact) outputs
        for n in self.order:
            for i_in, src, i_out in self.wires[n]:
                us[n][i_in] = ys[src][i_out]
        return us, ys

    def resolve(self, t: float, X: np.ndarray):
        """``(X', inputs, outputs)`` at ``(t, X)``: X' is X with the held states resolved.

        Without ``holds`` X' is X.  With ``holds``, each held state is replaced by the
        output it samples (fixed-point iteration to ``hold_tol``, relative): the
        continuous limit (macro step -> 0) of a sample-and-hold that a co-simulation uses
        to break an algebraic loop.
        """
        if not self.holds:
            us, ys = self._evaluate_once(t, X)
            return X, us, ys
        X = np.array(X, dtype=float)
        change = math.inf
        for it in range(200):
            us, ys = self._evaluate_once(t, X)
            change = 0.0
            for cs, i_s, co, i_o in self.holds:
                j = self.slices[cs].start + i_s
                new = float(ys[co][i_o])
                change = max(change, abs(new - X[j]) / max(1.0, abs(new)))
                X[j] = new
            if change <= self.hold_tol:
                self.max_hold_iterations = max(self.max_hold_iterations, it + 1)
                if it > 0:  # outputs consistent with the final held values
                    us, ys = self._evaluate_once(t, X)
                return X, us, ys
        raise SystemDescriptionError(f"hold iteration did not converge at t={t} (change {change:.3g})")

    def evaluate(self, t: float, X: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Inputs and outputs of every component at ``(t, X)`` (exact: see ``n_passes``)."""
        _, us, ys = self.resolve(t, X)
        return us, ys

    def rhs(self, t: float, X: np.ndarray) -> np.ndarray:
        Xr, us, _ = self.resolve(t, X)
        dX = np.empty_like(Xr)
        for n in self.names:
            dX[self.slices[n]] = self.models[n].derivatives(t, Xr[self.slices[n]], us[n])
        for cs, i_s, _, _ in self.holds:
            dX[self.slices[cs].start + i_s] = 0.0
        return dX

    def simulate(self, times: np.ndarray, rtol: float = 1e-10, atol: float = 1e-12,
                 method: str = "LSODA", max_step: float = np.inf,
                 segment: float | None = None) -> dict[str, np.ndarray]:
        """Integrate over ``times`` and return ``{"time": ..., "component.output": ...}``.

        The state is integrated by one :func:`solve_ivp` call per segment (``segment``
        seconds of ``times``; default: one call per interval of ``times``), outputs are
        evaluated at every point of ``times``, and the discrete updates
        (``update_discrete``) are applied at the segment ends.  ``discrete_changes`` (an
        attribute after the run) counts the output times where a discrete update would
        have changed the state: 0 means the discrete logic never acted in between.
        """
        times = np.asarray(times, dtype=float)
        X = self.initial_state()
        Xr, _, _ = self.resolve(times[0], X)
        X = Xr
        out: dict[str, list[float]] = {"time": []}
        for n in self.names:
            for s in self.models[n].outputs:
                out[f"{n}.{s.name}"] = []
        self.discrete_changes = 0
        self.n_rhs = 0

        def record(t, X):
            Xr, us, ys = self.resolve(t, X)
            out["time"].append(float(t))
            for n in self.names:
                for s, v in zip(self.models[n].outputs, ys[n]):
                    out[f"{n}.{s.name}"].append(float(v))
            return Xr, us

        def discrete(t, X, us, apply):
            Xn = X.copy()
            for n in self.names:
                Xn[self.slices[n]] = self.models[n].update_discrete(t, X[self.slices[n]], us[n])
            held = {self.slices[cs].start + i_s for cs, i_s, _, _ in self.holds}
            mask = np.ones(len(X), bool)
            mask[list(held)] = False
            if np.any(Xn[mask] != X[mask]):
                self.discrete_changes += 1
            return Xn if apply else X

        record(times[0], X)
        # segment boundaries: indices into times
        if segment is None:
            bounds = list(range(len(times)))
        else:
            bounds = [0]
            for k in range(1, len(times)):
                if times[k] - times[bounds[-1]] >= segment - 1e-12 or k == len(times) - 1:
                    bounds.append(k)

        def fun(t, y):
            self.n_rhs += 1
            return self.rhs(t, y)

        for a, b in zip(bounds[:-1], bounds[1:]):
            t_eval = times[a:b + 1]
            sol = solve_ivp(fun, (times[a], times[b]), X, method=method, rtol=rtol,
                            atol=atol, max_step=max_step, t_eval=t_eval)
            if not sol.success:
                raise SystemDescriptionError(f"monolithic reference failed after t={times[a]}: {sol.message}")
            for k in range(1, len(t_eval)):
                Xk = sol.y[:, k]
                Xr, us = record(t_eval[k], Xk)
                Xd = discrete(t_eval[k], Xr, us, apply=(k == len(t_eval) - 1))
                if k == len(t_eval) - 1:
                    X = Xd
        return {k: np.asarray(v) for k, v in out.items()}
