"""FMUs run the code they carry, side by side, in one process.

* a variant terrain FMU built from a modified component runs beside the original;
* a host that already imported (and even patched) heactv does not change an FMU;
* two FMUs of this project and two instances of one FMU run side by side;
* instantiation does not grow sys.path; an invalid parameter is reported through the
  FMI logger and the host survives and frees the instance.
"""
from __future__ import annotations

import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from heactv.fmus.build import carried_hash
from heactv.fmus.build import build_in_subprocess
import heactv.components as components_pkg

from _fmi import free, open_slave

COMPONENTS = Path(components_pkg.__file__).parent
TERRAIN_INPUTS = ["x", "z", "z_dot", "slip", "v", "F_cushion"]
U = [20.0, 0.07, 0.0, 0.05, 2.5, 500.0]

VARIANT_PATCH = '''

# --- variant for tests/test_fmu_isolation.py: every output doubled -------------
_heactv_original_outputs_of = Terrain.outputs_of


def _heactv_variant_outputs_of(self, t, x, u):
    return 2.0 * _heactv_original_outputs_of(self, t, x, u)


Terrain.outputs_of = _heactv_variant_outputs_of
'''


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("isolation")
    variant_dir = out / "components_variant"
    shutil.copytree(COMPONENTS, variant_dir, ignore=shutil.ignore_patterns("__pycache__"))
    with open(variant_dir / "terrain.py", "a") as fh:
        fh.write(VARIANT_PATCH)
    # built in a child process, as everywhere (docs/reliability.md: build + run in one process)
    terrain, vehicle = build_in_subprocess(["terrain", "vehicle"], out)
    variant, = build_in_subprocess(["terrain"], out, components_dir=variant_dir, fmu_name="terrain_variant")
    return {"terrain": terrain, "variant": variant, "vehicle": vehicle}


def _outputs(slave, vrs, md):
    slave.setReal([vrs[n] for n in TERRAIN_INPUTS], U)
    names = [v.name for v in md.modelVariables if v.causality == "output"]
    return np.array(slave.getReal([vrs[n] for n in names]))


def test_variant_and_original_run_side_by_side(fmus):
    orig, vr_o, md_o = open_slave(fmus["terrain"], "original")
    var, vr_v, md_v = open_slave(fmus["variant"], "variant")
    try:
        y_o = _outputs(orig, vr_o, md_o)
        y_v = _outputs(var, vr_v, md_v)
        assert np.any(y_o != 0.0), "terrain outputs are all zero: the comparison would be empty"
        np.testing.assert_array_equal(y_v, 2.0 * y_o,
                                      err_msg="the variant FMU must run its own (modified) code")
        # and the original is still the original after the variant was loaded
        np.testing.assert_array_equal(_outputs(orig, vr_o, md_o), y_o,
                                      err_msg="loading the variant changed the original FMU")
    finally:
        free(orig)
        free(var)


def test_carried_code_is_named_by_its_hash(fmus):
    names = {}
    for key in ("terrain", "variant"):
        with zipfile.ZipFile(fmus[key]) as z:
            names[key] = z.read("resources/slavemodule.txt").decode().strip()
    assert names["terrain"] != names["variant"], "different code must give different module names"
    shim = Path(sys.modules["heactv.fmus.build"].__file__).parent / "terrain_fmu.py"
    assert names["terrain"].endswith(carried_hash(COMPONENTS, shim))


def test_host_that_imported_and_patched_heactv_does_not_change_the_fmu(fmus, monkeypatch):
    from heactv.components import terrain as host_terrain

    ref, vr, md = open_slave(fmus["terrain"], "before_patch")
    y_ref = _outputs(ref, vr, md)
    monkeypatch.setattr(host_terrain.Terrain, "outputs_of",
                        lambda self, t, x, u: np.zeros(len(self.outputs)))
    fresh, vr2, md2 = open_slave(fmus["terrain"], "after_patch")
    try:
        np.testing.assert_array_equal(_outputs(fresh, vr2, md2), y_ref,
                                      err_msg="the FMU used the host's (patched) heactv module")
    finally:
        free(ref)
        free(fresh)


def test_two_fmus_and_two_instances_side_by_side(fmus):
    a, vr_a, md_a = open_slave(fmus["terrain"], "terrain_a")
    b, vr_b, md_b = open_slave(fmus["terrain"], "terrain_b", parameters={"soil.k_p": 119650.0})
    veh, vr_v, _ = open_slave(fmus["vehicle"], "vehicle")
    try:
        ya, yb = _outputs(a, vr_a, md_a), _outputs(b, vr_b, md_b)
        idx = [v.name for v in md_a.modelVariables if v.causality == "output"].index("F_support")
        assert yb[idx] > ya[idx], "the stiffer instance must carry more load at the same sinkage"
        for k in range(10):
            veh.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
            a.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
        np.testing.assert_array_equal(_outputs(b, vr_b, md_b), yb,
                                      err_msg="stepping instance a changed instance b")
    finally:
        for s in (a, b, veh):
            free(s)


def test_instantiation_keeps_sys_path_bounded(fmus):
    slaves = [open_slave(fmus["vehicle"], f"v{i}")[0] for i in range(20)]
    try:
        resources = [p for p in sys.path if p.endswith("resources") and "tmp" in p]
        assert len(resources) == len(set(resources)), f"duplicate sys.path entries: {resources}"
    finally:
        for s in slaves:
            free(s)


def test_invalid_parameter_is_reported_and_host_survives(fmus):
    messages = []
    bad, _, _ = open_slave(fmus["terrain"], "bad", parameters={"soil.phi": 95.0}, log=messages)
    text = " ".join(messages)
    assert "phi" in text and "95" in text and "[0, 90)" in text, text
    with pytest.raises(FMICallException) as info:
        bad.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    assert info.value.status == 2, "steps of an instance with an invalid parameter are discarded"
    free(bad)
    import gc
    gc.collect()  # pythonfmu's exception path used to corrupt the interpreter here
    # the host is still alive and can run another instance
    ok, vr, md = open_slave(fmus["terrain"], "good")
    ok.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    free(ok)


def test_every_real_variable_has_an_fmi_unit(fmus):
    from fmpy import read_model_description
    for key in ("terrain", "vehicle"):
        md = read_model_description(str(fmus[key]))
        units = {u.name for u in md.unitDefinitions}
        for v in md.modelVariables:
            if v.type == "Real" and "[1]" not in (v.description or ""):
                assert v.unit in units, f"{key}.{v.name} has no declared unit ({v.description})"
