"""Property/fuzz tests (hypothesis, derandomized): readers and parameter validation
raise only HeactvError subclasses; physics properties of the terrain."""
from __future__ import annotations

import importlib
import inspect
import zipfile

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from heactv.components._params import Parameters
from heactv.components.errors import HeactvError
from heactv.components.terrain import gross_traction, sinkage
from heactv.system.engine.ssp import read_ssp

SETTINGS = dict(derandomize=True, max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

MODULES = ["terrain", "vehicle", "plenum", "propeller", "electrical", "controller", "sensors", "estimator"]
CLASSES = sorted({c for m in MODULES for _, c in inspect.getmembers(
    importlib.import_module(f"heactv.components.{m}"), inspect.isclass)
    if issubclass(c, Parameters) and c is not Parameters}, key=lambda c: c.__name__)

values = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                   st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5))


def test_all_parameter_classes_found():
    names = {c.__name__ for c in CLASSES}
    for n in ("TerrainParams", "VehicleParams", "PlenumParams", "PropellerParams", "ElectricalParams",
              "ControllerParams", "EstimatorParams"):
        assert n in names, names


@settings(**SETTINGS)
@given(st.data())
def test_parameter_validation_raises_only_heactv_errors(data):
    cls = data.draw(st.sampled_from(CLASSES))
    names = [i.name for i in cls.info()] + ["no_such_parameter"]
    flat = data.draw(st.dictionaries(st.sampled_from(names), values, max_size=4))
    try:
        cls.from_flat(flat)
    except HeactvError:
        pass


@settings(**SETTINGS)
@given(st.binary(max_size=400) | st.text(max_size=400).map(str.encode))
def test_ssd_reader_raises_only_heactv_errors(tmp_path_factory, blob):
    d = tmp_path_factory.mktemp("fuzz")
    p = d / "f.ssp"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("SystemStructure.ssd", blob)
    try:
        read_ssp(p)
    except HeactvError:
        pass
    q = d / "g.ssd"
    q.write_bytes(b'<?xml version="1.0"?><ssd:SystemStructureDescription xmlns:ssd='
                  b'"http://ssp-standard.org/SSP1/SystemStructureDescription" version="1.0" name="x">'
                  + blob + b"</ssd:SystemStructureDescription>")
    try:
        read_ssp(q)
    except HeactvError:
        pass


pos = st.floats(1e-3, 1e7, allow_nan=False)


@settings(**SETTINGS)
@given(pos, pos, st.floats(1.0, 1e6), st.floats(0.0, 1e5), st.floats(0.05, 5.0))
def test_sinkage_grows_with_pressure(p1, p2, k_p, m_m, D_h):
    lo, hi = sorted((p1, p2))
    assert sinkage(lo, k_p, m_m, D_h) <= sinkage(hi, k_p, m_m, D_h)
    assert sinkage(lo, k_p, m_m, D_h) >= 0.0


@settings(**SETTINGS)
@given(st.floats(-1.0, 1.0), st.floats(0.0, 1e5), st.floats(0.1, 5.0), st.floats(1e-3, 1.0),
       st.sampled_from([0, 1]))
def test_traction_never_exceeds_cap(slip, cap, L, K_w, law):
    F = float(gross_traction(slip, cap, L, K_w, law))
    assert abs(F) <= cap * (1 + 1e-12), (F, cap)


# -- plenum, battery: invariants under arbitrary bounded inputs --------------------------
from heactv.components.electrical import Electrical, ElectricalParams  # noqa: E402
from heactv.components.errors import ModelError  # noqa: E402
from heactv.components.plenum import Plenum  # noqa: E402


@settings(**SETTINGS)
@given(st.floats(0.0, 400.0), st.floats(-0.05, 0.05), st.floats(-0.5, 0.5), st.floats(0.0, 4000.0))
def test_plenum_pressure_never_negative(fan_cmd, gap, gap_rate, p0):
    model = Plenum()
    x = np.array([p0, 0.0])
    u = np.array([fan_cmd, gap, gap_rate, 0.0, 0.0])  # rigid ground under the cushion
    for k in range(20):
        x = model.advance(k * 0.01, 0.01, x, u)
        y = model.output_dict((k + 1) * 0.01, x, u)
        assert y["p_cushion"] >= 0.0, f"negative cushion pressure {y['p_cushion']} at step {k}"


def _electrical_run(soc0, cmd, F, P_fan, P_prop, h, n):
    """Outputs of the electrical component at t = k h under constant inputs (or None if the
    pack refuses the load with a ModelError)."""
    model = Electrical(ElectricalParams(soc0=soc0))
    x = model.initial_state()
    u = np.array([cmd, F, P_fan, P_prop])
    out = [model.output_dict(0.0, x, u)]
    try:
        for k in range(n):
            x = model.advance(k * h, h, x, u)
            out.append(model.output_dict((k + 1) * h, x, u))
    except ModelError:
        return None  # the pack cannot deliver that power: a clean refusal, not a violation
    return out


@settings(**SETTINGS)
@given(st.floats(0.0, 1.0), st.floats(0.0, 13.0), st.floats(0.0, 400.0), st.floats(0.0, 1500.0),
       st.floats(0.0, 1500.0))
def test_soc_stays_in_unit_interval(soc0, cmd, F, P_fan, P_prop):
    out = _electrical_run(soc0, cmd, F, P_fan, P_prop, h=0.05, n=40)
    for y in out or []:
        assert 0.0 <= y["soc"] <= 1.0, f"SOC {y['soc']} outside [0, 1]"


@settings(**SETTINGS)
@given(st.floats(0.05, 1.0), st.floats(0.0, 13.0), st.floats(0.0, 400.0), st.floats(0.0, 1500.0),
       st.floats(0.0, 1500.0))
def test_energy_balance_closes(soc0, cmd, F, P_fan, P_prop):
    """Battery plus alternator energy = energy delivered to the loads (the flat-battery
    regime, SOC 0, switches the motors off and on: excluded from this smooth check)."""
    h, n = 1e-3, 500
    out = _electrical_run(soc0, cmd, F, P_fan, P_prop, h=h, n=n)
    if out is None:
        return
    loads = [y["P_track_electric"] + P_fan + P_prop for y in out]
    y = out[-1]
    delivered = float(np.trapezoid(loads, dx=h))
    np.testing.assert_allclose(y["E_drawn"] + y["E_charged"], delivered, rtol=2e-3, atol=0.05,
                               err_msg="energy balance of the electrical system")


@settings(**SETTINGS)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=20))
def test_all_finite_equals_the_elementwise_test(xs):
    """The one-sum finiteness test of Subsystem.advance and the FMUs' doStep agrees with
    numpy's element-wise test, including finite values whose sum overflows."""
    from heactv.components._subsystem import all_finite
    assert all_finite(xs) == bool(np.all(np.isfinite(np.array(xs, dtype=float)))), xs
    assert all_finite([1e308, 1e308, -1.0]) is True
    assert all_finite([1e308, float("nan")]) is False


def test_advance_names_the_non_finite_state():
    """Both RK4 paths (Python floats and arrays) refuse a non-finite state, naming it."""
    import pytest
    from heactv.components.errors import ModelError
    from heactv.components.vehicle import VehicleBody
    model = VehicleBody()
    u = model.default_inputs()
    u[0] = np.nan     # F_traction: the speed and position become NaN
    for scalar in (True, False):
        model.scalar_state = scalar
        with pytest.raises(ModelError, match=r"state x, v became non-finite in the step from t=0.0 s"):
            model.advance(0.0, 0.01, model.initial_state(), u)
