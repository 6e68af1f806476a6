"""Higher-order coupling: input extrapolation of the coupling signals (``extrapolation`` of the
experiment and the Master: none | linear | quadratic; docs/master.md, "Higher-order coupling").

Two first-order lags (the C test FMU ``first_order``, exact for its input over a step) coupled
crosswise form the linear system x' = M x, whose exact solution (matrix exponential) is the
reference, so every error is the coupling error.  Its observed order: halving h halves the error
with the zero-order hold and quarters it with linear extrapolation, for Jacobi and Gauss-Seidel.
An FMU that declares canInterpolateInputs gets fmi2SetRealInputDerivatives (order 1) instead of
the step's mean input: a copy of the C FMU patched to interpolate its input (built here from
tests/cfmu with three source changes) shows the same order.
"""
from __future__ import annotations

import importlib.util
import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from heactv.system.engine.algorithms import LeanLoop
from heactv.system.engine.description import Experiment, System
from heactv.system.engine.errors import UsageError
from heactv.system.engine.exchange import XSET
from heactv.system.engine.master import Master

from cfmu.build import build_all as build_c_fmus
from cfmu.build import unsupported_reason

REASON = unsupported_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=REASON or "")

A = dict(K=2.0, tau=0.5, x0=1.0)
B = dict(K=-0.7, tau=0.2, x0=-0.5)
STOP = 2.0
STEPS = (0.02, 0.01, 0.005)
#: the error ratio of halving h: 2 for a first-order coupling, 4 for a second-order one; the
#: observed ratios on this system are 1.96-2.09 and 3.84-4.10 (h from 40 to 5 ms)
FIRST_ORDER_RATIO = (1.8, 2.25)
SECOND_ORDER_RATIO = (3.5, 4.5)


@pytest.fixture(scope="module")
def first_order(tmp_path_factory):
    return build_c_fmus(tmp_path_factory.mktemp("extrapolation c fmus"))["first_order"]


@pytest.fixture(scope="module")
def interpolating(tmp_path_factory):
    """first_order patched to declare canInterpolateInputs and to integrate exactly an input
    that is linear over the step: u(t) = u(t_k) + du (t - t_k), du from fmi2SetRealInputDerivatives."""
    src = Path(__file__).parent / "cfmu"
    tmp = tmp_path_factory.mktemp("interpolating c fmu")
    work = tmp / "cfmu_interp"
    shutil.copytree(src, work, ignore=shutil.ignore_patterns("__pycache__"))

    def patch(name: str, old: str, new: str) -> None:
        text = (work / name).read_text()
        assert old in text, f"tests/cfmu/{name} changed: {old!r} not found"
        (work / name).write_text(text.replace(old, new))
    patch("build.py", '"canInterpolateInputs": "false"', '"canInterpolateInputs": "true"')
    patch("fmu_common.h", "    double x[N_STATES];     /* continuous states */",
          "    double x[N_STATES];     /* continuous states */\n"
          "    double du[N_VARIABLES]; /* first derivatives of the inputs */")
    patch("fmu_common.c", '    (void)vr; (void)nvr; (void)order; (void)value;\n'
                          '    return fail(inst, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs=false).");',
          '    for (size_t i = 0; i < nvr; i++) {\n'
          '        if (vr[i] >= N_VARIABLES || order[i] != 1)\n'
          '            return fail(inst, "fmi2SetRealInputDerivatives: order %d refused.", (int)order[i]);\n'
          '        inst->s.m.du[vr[i]] = value[i];\n'
          '    }\n'
          '    return fmi2OK;')
    patch("first_order.c", "    const double x = target + (m->x[0] - target) * exp(-h / m->r[VR_tau]);",
          "    const double slope = m->r[VR_K] * m->du[VR_u], tau = m->r[VR_tau];\n"
          "    const double x = target + slope * (h - tau) + (m->x[0] - target + slope * tau) * exp(-h / tau);")
    spec = importlib.util.spec_from_file_location("cfmu_interp_build", work / "build.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    try:
        spec.loader.exec_module(mod)
        return mod.build_fmu(mod.FIRST_ORDER, tmp / "out")
    finally:
        del sys.modules[spec.name]


def two_lags(fmu, extrapolation: str = "none", stop: float = STOP) -> System:
    s = System("two lags", experiment=Experiment(stop_time=stop, extrapolation=extrapolation))
    s.add("a", fmu, dict(A))
    s.add("b", fmu, dict(B))
    s.connect("a.y", "b.u")
    s.connect("b.y", "a.u")
    return s


def exact(times) -> np.ndarray:
    from scipy.linalg import expm
    M = np.array([[-1 / A["tau"], A["K"] / A["tau"]], [B["K"] / B["tau"], -1 / B["tau"]]])
    return np.array([expm(M * t) @ [A["x0"], B["x0"]] for t in times])


def coupling_error(fmu, h: float, t_from: float = 0.0, **kw) -> float:
    """The largest error of a.y and b.y at the communication points from ``t_from`` on."""
    res = Master(two_lags(fmu), step=h, keep_in_memory=True, **kw).run()
    assert res.status == "completed", res.reason
    t = np.asarray(res.column("time"))
    ref = exact(t)
    late = t >= t_from
    return float(max(np.abs(res.column("a.y") - ref[:, 0])[late].max(),
                     np.abs(res.column("b.y") - ref[:, 1])[late].max()))


def ratios(fmu, **kw) -> tuple[list[float], list[float]]:
    errs = [coupling_error(fmu, h, **kw) for h in STEPS]
    return errs, [errs[i] / errs[i + 1] for i in range(len(errs) - 1)]


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_observed_order_of_the_coupling_error(first_order, algorithm):
    zoh, r0 = ratios(first_order, algorithm=algorithm)
    lin, r1 = ratios(first_order, algorithm=algorithm, extrapolation="linear")
    quad, _ = ratios(first_order, algorithm=algorithm, extrapolation="quadratic")
    print(algorithm, "zoh", zoh, r0, "linear", lin, r1, "quadratic", quad)
    for r in r0:
        assert FIRST_ORDER_RATIO[0] <= r <= FIRST_ORDER_RATIO[1], (algorithm, "zoh", r0)
    for r in r1:
        assert SECOND_ORDER_RATIO[0] <= r <= SECOND_ORDER_RATIO[1], (algorithm, "linear", r1)
    # at the finest step extrapolation is 20x (Jacobi) to 60x (Gauss-Seidel) more accurate here
    assert lin[-1] < zoh[-1] / 15
    # quadratic: second order too (its first steps have less history, and the largest error is
    # that of the first steps, the same as linear's for Jacobi), never worse than linear; past the
    # start (t >= 1 s) 3x (Jacobi) and 2x (Gauss-Seidel) more accurate here
    for e_quad, e_lin in zip(quad, lin):
        assert e_quad <= e_lin * (1 + 1e-9)
    h = STEPS[0]
    late_lin = coupling_error(first_order, h, 1.0, algorithm=algorithm, extrapolation="linear")
    late_quad = coupling_error(first_order, h, 1.0, algorithm=algorithm, extrapolation="quadratic")
    assert late_quad < late_lin / 1.8, (late_quad, late_lin)


def test_input_derivatives_for_an_fmu_that_interpolates(interpolating, first_order):
    used = []

    class _Spy(Master):
        def stepping(self):
            algorithm = super().stepping()
            assert isinstance(algorithm, LeanLoop)
            used.extend(op.extrapolated for op in algorithm.programs[0] if op.kind == XSET)
            return algorithm

    res = _Spy(two_lags(interpolating), step=0.01, algorithm="jacobi", extrapolation="linear").run()
    assert res.status == "completed", res.reason
    assert len(used) == 2 and all(x.set_derivatives is not None and not x.set_values for x in used)
    # zero-order hold: the interpolating FMU with no derivative set is the plain one, bit for bit
    a = Master(two_lags(interpolating), step=0.01, keep_in_memory=True).run()
    b = Master(two_lags(first_order), step=0.01, keep_in_memory=True).run()
    np.testing.assert_array_equal(a.column("a.y"), b.column("a.y"))
    # with linear extrapolation the two differ: one integrates the interpolated input, the other
    # its mean over the step (the same order)
    c = Master(two_lags(interpolating), step=0.01, keep_in_memory=True, extrapolation="linear").run()
    d = Master(two_lags(first_order), step=0.01, keep_in_memory=True, extrapolation="linear").run()
    assert not np.array_equal(c.column("a.y"), d.column("a.y"))
    for algorithm in ("jacobi", "gauss-seidel"):
        errs, r = ratios(interpolating, algorithm=algorithm, extrapolation="linear")
        print(algorithm, "derivatives", errs, r)
        for x in r:
            assert SECOND_ORDER_RATIO[0] <= x <= SECOND_ORDER_RATIO[1], (algorithm, r)
        zoh = coupling_error(interpolating, STEPS[-1], algorithm=algorithm)
        assert errs[-1] < zoh / 15


def test_default_is_the_zero_order_hold(first_order):
    """No extrapolation unless asked: the default experiment and master say "none", and the run
    is bit-identical to an explicit "none"."""
    assert Experiment().extrapolation == "none"
    m = Master(two_lags(first_order), step=0.01)
    assert m.extrapolation == "none" and m.extrapolation_order == 0
    a = Master(two_lags(first_order), step=0.01, keep_in_memory=True).run()
    b = Master(two_lags(first_order), step=0.01, keep_in_memory=True, extrapolation="none").run()
    np.testing.assert_array_equal(a.column("a.y"), b.column("a.y"))
    # the experiment's own option is the master's default
    c = Master(two_lags(first_order, "linear"), step=0.01, keep_in_memory=True).run()
    d = Master(two_lags(first_order), step=0.01, keep_in_memory=True, extrapolation="linear").run()
    np.testing.assert_array_equal(c.column("a.y"), d.column("a.y"))
    assert not np.array_equal(a.column("a.y"), c.column("a.y"))


def test_refused_where_not_implemented(first_order):
    with pytest.raises(UsageError, match="extrapolation"):
        Experiment(extrapolation="cubic").check()
    with pytest.raises(UsageError, match="extrapolation"):
        Master(two_lags(first_order), step=0.01, extrapolation="cubic")
    with pytest.raises(UsageError, match="multi-rate"):
        Master(two_lags(first_order), step=0.01, extrapolation="linear", rates={"b": 2})
    with pytest.raises(UsageError, match="adaptive"):
        Experiment(algorithm="adaptive", tolerance=1e-3, extrapolation="linear").check()


def test_ssp_annotation_round_trip(first_order, tmp_path):
    from heactv.system.engine.ssp import export_ssp, read_ssp
    on = read_ssp(export_ssp(two_lags(first_order, "quadratic"), tmp_path / "on.ssp"))
    assert on.experiment.extrapolation == "quadratic"
    off_path = export_ssp(two_lags(first_order), tmp_path / "off.ssp")
    assert read_ssp(off_path).experiment.extrapolation == "none"
    import zipfile
    with zipfile.ZipFile(off_path) as z:
        assert b"extrapolation" not in z.read("SystemStructure.ssd")   # written only when on
