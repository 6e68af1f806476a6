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
from heactv.system.ssp import read_ssp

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
