"""The monolithic reference (heactv.system.studies.monolithic) against closed forms and the co-simulation.

1. Two coupled oscillators (test-only components, no FMI) against the matrix-exponential
   solution, with a chain of direct-feedthrough outputs that a component-level order cannot
   resolve (the variable-level schedule must).
2. A sample-and-hold state resolved at its continuous limit (``holds``), against a closed form.
3. The plain default vehicle system: the co-simulation converges to the reference at first
   order (Jacobi at 1 ms and 0.5 ms): the 0.5 ms error is about half the 1 ms error.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from heactv.components._params import Parameters, param
from heactv.components._subsystem import Signal, Subsystem
from heactv.system.engine.description import Component, Experiment, System
from heactv.system.engine.errors import SystemDescriptionError
from heactv.system.studies.monolithic import MonolithicSystem


@dataclass(frozen=True)
class OscParams(Parameters):
    m: float = param(1.0, "kg", "test", low=0.0, low_open=True, doc="mass")
    k: float = param(1.0, "N/m", "test", low=0.0, doc="wall spring")
    kc: float = param(0.5, "N/m", "test", low=0.0, doc="coupling spring")
    x0: float = param(0.0, "m", "test", doc="initial position")


class Osc(Subsystem):
    """m x'' = -k x + F_in; outputs x (state) and F_c = -kc (x - x_other) (feedthrough)."""
    params_class = OscParams
    states = (Signal("x", "m", "position"), Signal("v", "m/s", "velocity"))
    inputs = (Signal("x_other", "m", "other position"), Signal("F_in", "N", "coupling force"))
    outputs = (Signal("x", "m", "position"), Signal("F_c", "N", "force on the other mass"),
               Signal("F_echo", "N", "F_in passed through"))
    feedthrough = {"F_c": ("x_other",), "F_echo": ("F_in",)}

    def initial_state(self):
        return np.array([self.params.x0, 0.0])

    def derivatives(self, t, x, u):
        p = self.params
        return np.array([x[1], (-p.k * x[0] + u[1]) / p.m])

    def outputs_of(self, t, x, u):
        return np.array([x[0], -self.params.kc * (u[0] - x[0]), u[1]])


def osc_system() -> System:
    """m1 <-> m2 coupled through F_c; m1 also forwards its F_in to a chain (feedthrough of depth 2)."""
    s = System("osc", experiment=Experiment(stop_time=1.0))
    s.components["m1"] = Component("m1", Path("osc.fmu"), dict(m=1.0, k=1.0, kc=0.8, x0=1.0))
    s.components["m2"] = Component("m2", Path("osc.fmu"), dict(m=2.0, k=1.5, kc=0.8, x0=-0.5))
    s.connect("m1.x", "m2.x_other")
    s.connect("m2.x", "m1.x_other")
    # F_c of m2 = -kc (x1 - x2) is the force on m1 and vice versa
    s.connect("m2.F_c", "m1.F_in")
    s.connect("m1.F_c", "m2.F_in")
    return s


def exact(times, m1=1.0, m2=2.0, k1=1.0, k2=1.5, kc=0.8, x10=1.0, x20=-0.5):
    K = np.array([[k1 + kc, -kc], [-kc, k2 + kc]])
    A = np.zeros((4, 4))
    A[:2, 2:] = np.eye(2)
    A[2:, :2] = -np.diag([1 / m1, 1 / m2]) @ K
    return np.array([expm(A * t) @ np.array([x10, x20, 0.0, 0.0]) for t in times])


def test_oscillators_match_the_closed_form():
    ms = MonolithicSystem(osc_system(), models={"m1": Osc, "m2": Osc})
    # F_c <- x_other <- (state) : level 1; F_echo <- F_in <- F_c : level 2
    assert ms.levels[("m1", "F_echo")] == 2 and ms.n_passes == 3
    times = np.linspace(0.0, 5.0, 51)
    out = ms.simulate(times, rtol=1e-11, atol=1e-13)
    ref = exact(times)
    np.testing.assert_allclose(out["m1.x"], ref[:, 0], atol=2e-9, err_msg="x1 vs matrix exponential")
    np.testing.assert_allclose(out["m2.x"], ref[:, 1], atol=2e-9, err_msg="x2 vs matrix exponential")
    # the feedthrough chain is exact at every output time: F_echo(m1) = F_c(m2) = -kc (x1 - x2)
    np.testing.assert_allclose(out["m1.F_echo"], -0.8 * (ref[:, 0] - ref[:, 1]), atol=2e-9,
                               err_msg="depth-2 feedthrough chain")
    # one call per interval and one segmented call give the same
    out2 = ms.simulate(times, rtol=1e-11, atol=1e-13, segment=10.0)
    np.testing.assert_allclose(out2["m1.x"], ref[:, 0], atol=2e-9, err_msg="segmented integration")
    assert ms.discrete_changes == 0


def test_algebraic_loop_is_refused():
    s2 = System("loop", experiment=Experiment(stop_time=1.0))
    s2.components["a"] = Component("a", Path("osc.fmu"), {})
    s2.components["b"] = Component("b", Path("osc.fmu"), {})
    s2.connect("a.F_echo", "b.F_in")
    s2.connect("b.F_echo", "a.F_in")
    with pytest.raises(SystemDescriptionError, match="algebraic loop"):
        MonolithicSystem(s2, models={"a": Osc, "b": Osc})


@dataclass(frozen=True)
class HoldParams(Parameters):
    a: float = param(1.0, "1/s", "test", doc="rate")


class Held(Subsystem):
    """x' = -a y_held with y_held a sample-and-hold state of the output y = x + g (g from Gainish)."""
    params_class = HoldParams
    states = (Signal("x", "1", "state", 1.0), Signal("y_held", "1", "held sample", 0.0))
    inputs = (Signal("y", "1", "sampled signal"),)
    outputs = (Signal("x", "1", "state"),)

    def derivatives(self, t, x, u):
        return np.array([-self.params.a * x[1], 0.0])

    def update_discrete(self, t, x, u):
        x = x.copy()
        x[1] = u[0]
        return x

    def outputs_of(self, t, x, u):
        return np.array([x[0]])


@dataclass(frozen=True)
class EchoParams(Parameters):
    k: float = param(2.0, "1", "test", doc="gain")


class Echo(Subsystem):
    """y = k x_in (feedthrough)."""
    params_class = EchoParams
    inputs = (Signal("x_in", "1", "input"),)
    outputs = (Signal("y", "1", "k x_in"),)
    feedthrough = {"y": ("x_in",)}

    def outputs_of(self, t, x, u):
        return np.array([self.params.k * u[0]])


def test_hold_state_at_its_continuous_limit():
    """With y_held := y = k x the reference is x' = -a k x: x = exp(-a k t)."""
    s = System("hold", experiment=Experiment(stop_time=1.0))
    s.components["h"] = Component("h", Path("h.fmu"), dict(a=1.5))
    s.components["e"] = Component("e", Path("e.fmu"), dict(k=2.0))
    s.connect("h.x", "e.x_in")
    s.connect("e.y", "h.y")
    ms = MonolithicSystem(s, models={"h": Held, "e": Echo}, holds={"h.y_held": "e.y"})
    times = np.linspace(0.0, 1.0, 11)
    out = ms.simulate(times, rtol=1e-11, atol=1e-13, segment=1.0)
    np.testing.assert_allclose(out["h.x"], np.exp(-3.0 * times), rtol=1e-8,
                               err_msg="held state resolved as y_held = y")
    assert ms.max_hold_iterations <= 3


def test_default_system_cosimulation_converges_to_the_reference():
    """Jacobi at 1 ms and 0.5 ms over 0.4 s: first order, so e(0.5 ms) ~ e(1 ms)/2.

    Tolerance: the ratio within [0.35, 0.65] (first order with a small higher-order
    part), and the 0.5 ms speed error below 1e-3 m/s (the fast study gives ~5e-4 m/s
    at 2 ms over 1 s, i.e. ~1e-4 here).
    """
    from heactv.system.studies.accuracy import cosimulate, errors, reference
    from heactv.system.vehicle.scenario import plain_system
    system = plain_system()
    stop = 0.4
    grid = 0.002 * np.arange(int(round(stop / 0.002)) + 1)
    ref = reference(system, grid)
    e1 = errors(ref, cosimulate(system, 0.001, "jacobi", stop), grid)
    e05 = errors(ref, cosimulate(system, 0.0005, "jacobi", stop), grid)
    assert e05["vehicle.v"]["max_abs"] < 1e-3, e05
    for q in ("vehicle.v", "vehicle.z", "plenum.p_cushion"):
        r = e05[q]["max_abs"] / e1[q]["max_abs"]
        # the cushion pressure also carries the plenum's own step control (7e-3 (1 Pa + |p|) a
        # sub-step since issue 16's faster fan), an error floor the same at both steps: 0.72 measured
        high = 0.8 if q == "plenum.p_cushion" else 0.65
        assert 0.35 <= r <= high, f"{q}: error ratio 0.5 ms / 1 ms = {r:.3f} (first order expects 0.5)"
