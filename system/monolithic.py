"""Monolithic reference: the same component equations as one ODE, integrated by scipy.

No FMI is involved: the components of a :class:`~heactv.system.description.System` are
instantiated directly (``heactv.components``), their outputs are evaluated in
direct-feedthrough order at every right-hand-side call, and the whole state vector is
integrated with :func:`scipy.integrate.solve_ivp` at tight tolerance.  This is the
reference that the co-simulation error study compares against (docs/accuracy.md): the
difference between the two is the error that the coupling (macro step, zero-order hold
of the inputs, Jacobi or Gauss-Seidel order) adds.

Discrete-time components (sensors, estimator) have no place in a continuous reference;
discrete state updates (``update_discrete``) are applied at the reference's output
times only, which is exact for states that do not switch during the run (the IC-engine
hysteresis of a 50 m run).
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
from scipy.integrate import solve_ivp

from ..components._subsystem import Subsystem
from .description import System
from .errors import SystemDescriptionError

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

    def __init__(self, system: System, models: Mapping[str, type] | None = None):
        if models is None:
            from ..fmus.catalog import model_classes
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

    def _feedthrough_order(self) -> list[str]:
        """Components in an order where every direct-feedthrough input is computed first."""
        needs: dict[str, set[str]] = {n: set() for n in self.names}
        for n, wires in self.wires.items():
            model = self.models[n]
            ft_inputs = {i for deps in model.feedthrough.values() for i in deps}
            for i_in, src, _ in wires:
                if model.inputs[i_in].name in ft_inputs and src != n:
                    needs[n].add(src)
        order, done = [], set()
        while len(order) < len(self.names):
            ready = [n for n in self.names if n not in done and needs[n] <= done]
            if not ready:
                rest = [n for n in self.names if n not in done]
                raise SystemDescriptionError(f"algebraic loop of direct feedthrough among {rest}")
            for n in ready:
                order.append(n)
                done.add(n)
        return order

    def initial_state(self) -> np.ndarray:
        return np.concatenate([self.models[n].initial_state() for n in self.names]) \
            if self.n_states else np.zeros(0)

    def evaluate(self, t: float, X: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Inputs and outputs of every component at ``(t, X)``."""
        ys: dict[str, np.ndarray] = {}
        us: dict[str, np.ndarray] = {}
        for n in self.order:
            u = self.fixed_inputs[n].copy()
            for i_in, src, i_out in self.wires[n]:
                if src in ys:
                    u[i_in] = ys[src][i_out]
            us[n] = u
            ys[n] = self.models[n].outputs_of(t, X[self.slices[n]], u)
        # inputs from components later in the order depend on states only: fill them now
        for n in self.order:
            for i_in, src, i_out in self.wires[n]:
                us[n][i_in] = ys[src][i_out]
        return us, ys

    def rhs(self, t: float, X: np.ndarray) -> np.ndarray:
        us, _ = self.evaluate(t, X)
        dX = np.empty_like(X)
        for n in self.names:
            dX[self.slices[n]] = self.models[n].derivatives(t, X[self.slices[n]], us[n])
        return dX

    def simulate(self, times: np.ndarray, rtol: float = 1e-10, atol: float = 1e-12,
                 method: str = "LSODA", max_step: float = np.inf) -> dict[str, np.ndarray]:
        """Integrate over ``times`` and return ``{"time": ..., "component.output": ...}``."""
        times = np.asarray(times, dtype=float)
        X = self.initial_state()
        out: dict[str, list[float]] = {"time": []}
        for n in self.names:
            for s in self.models[n].outputs:
                out[f"{n}.{s.name}"] = []

        def record(t, X):
            _, ys = self.evaluate(t, X)
            out["time"].append(t)
            for n in self.names:
                for s, v in zip(self.models[n].outputs, ys[n]):
                    out[f"{n}.{s.name}"].append(float(v))

        record(times[0], X)
        for k in range(len(times) - 1):
            sol = solve_ivp(self.rhs, (times[k], times[k + 1]), X, method=method, rtol=rtol,
                            atol=atol, max_step=max_step)
            if not sol.success:
                raise SystemDescriptionError(f"monolithic reference failed at t={times[k]}: {sol.message}")
            X = sol.y[:, -1]
            us, _ = self.evaluate(times[k + 1], X)
            for n in self.names:
                X[self.slices[n]] = self.models[n].update_discrete(times[k + 1], X[self.slices[n]], us[n])
            record(times[k + 1], X)
        return {k: np.asarray(v) for k, v in out.items()}
