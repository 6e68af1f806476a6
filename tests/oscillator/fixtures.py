"""pytest fixtures shared by the system tests: the test FMUs and system builders."""
from __future__ import annotations

import pytest

from heactv.system.engine.description import Experiment, System

from .build import build_test_fmus

#: the coupled oscillators used throughout
P = dict(m1=1.0, m2=2.0, k1=1.0, k2=1.5, kc=0.8, x10=1.0, x20=-0.5)


@pytest.fixture(scope="session")
def test_fmus(tmp_path_factory):
    return build_test_fmus(tmp_path_factory.mktemp("osc_fmus"))


def oscillator_system(fmus, stop=2.0, step=None, **m1_extra) -> System:
    s = System("oscillators", experiment=Experiment(stop_time=stop, step=step))
    s.add("m1", fmus["mass"], dict(m=P["m1"], k=P["k1"], kc=P["kc"], x0=P["x10"], **m1_extra))
    s.add("m2", fmus["mass"], dict(m=P["m2"], k=P["k2"], kc=P["kc"], x0=P["x20"]))
    s.connect("m1.x", "m2.x_other")
    s.connect("m2.x", "m1.x_other")
    return s


def exact(times):
    from .exact import exact_solution
    return exact_solution(times, P["m1"], P["m2"], P["k1"], P["k2"], P["kc"], P["x10"], P["x20"])


def gain_loop_system(fmus, k1=0.5, b1=1.0, k2=-0.8, b2=2.0, stop=0.1) -> System:
    s = System("gain_loop", experiment=Experiment(stop_time=stop))
    s.add("g1", fmus["gain"], dict(k=k1, b=b1))
    s.add("g2", fmus["gain"], dict(k=k2, b=b2))
    s.connect("g1.y", "g2.u")
    s.connect("g2.y", "g1.u")
    return s
