"""FMUs that are not pythonfmu FMUs: our C test FMUs (tests/cfmu) against fmpy's validator,
against FMI's call-sequence rules, and in heactv's master through the CLI.

* ``first_order`` (dx/dt = (K u - x)/tau, exact step) runs alone from an SSP and matches the
  closed form x(t) = K u + (x0 - K u) exp(-t/tau);
* ``propeller_c`` (components/propeller.py in C) has our propeller FMU's interface and
  replaces it in the default scenario (``heactv run/compare --replace``).

The C FMUs are as strict as the Modelica Reference FMUs: fmi2SetDebugLogging with a category
they do not declare is fmi2Error, so a master that passes pythonfmu's category names fails at
t = 0 with them.
"""
from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy import calloc, extract, free as free_memory
from fmpy.validation import validate_fmu

from cfmu.build import build_all as build_c_fmus
from cfmu.build import unsupported_reason

REASON = unsupported_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=REASON or "")

FMI2_ERROR = 3
#: relative agreement of the default scenario with the C propeller and with ours; see
#: test_compare_with_the_c_propeller_agrees_with_the_baseline
SCENARIO_RTOL = 1e-9


def heactv(*args: str, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    exe = shutil.which("heactv") or str(Path(sys.executable).with_name("heactv"))
    return subprocess.run([exe, *args], capture_output=True, text=True, cwd=cwd, timeout=timeout)


def heactv_popen(*args: str, cwd: Path) -> subprocess.Popen:
    exe = shutil.which("heactv") or str(Path(sys.executable).with_name("heactv"))
    return subprocess.Popen([exe, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def c_fmus(tmp_path_factory) -> dict[str, Path]:
    return build_c_fmus(tmp_path_factory.mktemp("c fmus"))


@pytest.fixture(scope="module")
def our_propeller(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("our_fmus")
    proc = heactv("build-fmus", "--out", str(out), "propeller")
    assert proc.returncode == 0, proc.stderr
    return out / "propeller.fmu"


# -- the FMUs themselves ---------------------------------------------------------------------
@pytest.mark.parametrize("name", ["first_order", "propeller_c"])
def test_fmpy_validate_finds_no_problems(c_fmus, name):
    assert validate_fmu(str(c_fmus[name])) == []
    with zipfile.ZipFile(c_fmus[name]) as z:
        names = set(z.namelist())
    assert f"binaries/linux64/{name}.so" in names and "sources/fmu_common.c" in names


def test_c_propeller_has_the_interface_of_ours(c_fmus, our_propeller):
    theirs = read_model_description(str(c_fmus["propeller_c"]))
    ours = read_model_description(str(our_propeller))
    assert [v.name for v in theirs.modelVariables] == [v.name for v in ours.modelVariables]
    for a, b in zip(theirs.modelVariables, ours.modelVariables):
        for attr in ("valueReference", "causality", "variability", "type", "initial", "unit"):
            assert getattr(a, attr) == getattr(b, attr), f"{a.name}.{attr}"
        # pythonfmu writes start values with 16 significant digits, which do not always
        # round-trip (K_e = 0.07 is written 0.07000000000000001): 1 ulp is the same value
        assert math.isclose(float(a.start), float(b.start), rel_tol=4e-16, abs_tol=0.0), a.name
    for flag in ("canGetAndSetFMUstate", "canSerializeFMUstate", "needsExecutionTool",
                 "canHandleVariableCommunicationStepSize"):
        assert getattr(theirs.coSimulation, flag) == getattr(ours.coSimulation, flag), flag

    def deps(md):
        return {o.variable.name: sorted(d.name for d in o.dependencies) for o in md.outputs}
    assert deps(theirs) == deps(ours)


class Logged:
    """An FMU2Slave of a C FMU with its log messages captured."""

    def __init__(self, fmu: Path, unzipdir: Path, logging_on: bool = True):
        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[tuple[int, str, str]] = []
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(
            lambda env, name, status, category, message:
            self.messages.append((status, category.decode(), message.decode())))
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free_memory)
        self._cb = cb
        if not unzipdir.exists():
            extract(str(fmu), unzipdir=str(unzipdir))
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=str(unzipdir),
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="probe")
        self.slave.instantiate(callbacks=cb, loggingOn=logging_on)

    def initialized(self, stop_time: float | None = None, **parameters: float) -> "Logged":
        self.slave.setupExperiment(startTime=0.0, stopTime=stop_time)
        self.slave.enterInitializationMode()
        for name, value in parameters.items():
            self.slave.setReal([self.vr[name]], [value])
        self.slave.exitInitializationMode()
        return self

    def fails(self, call, *args, match: str) -> None:
        """``call(*args)`` returns fmi2Error and logs a message matching ``match``."""
        before = len(self.messages)
        with pytest.raises(FMICallException) as info:
            call(*args)
        assert info.value.status == FMI2_ERROR
        new = [m for s, _, m in self.messages[before:] if s == FMI2_ERROR]
        assert any(match in m for m in new), new

    def free(self) -> None:
        self.slave.fmi2FreeInstance(self.slave.component)


def test_set_debug_logging_accepts_only_declared_categories(c_fmus, tmp_path):
    p = Logged(c_fmus["first_order"], tmp_path / "fo")
    try:
        declared = [c.name if hasattr(c, "name") else c for c in p.md.logCategories]
        assert declared == ["logEvents", "logStatusDiscard", "logStatusError"]
        p.slave.setDebugLogging(True, declared)
        p.slave.setDebugLogging(True, [])  # no names: every category
        p.slave.setDebugLogging(False, [])
        # what pythonfmu declares (and a master passing its names would send)
        p.fails(p.slave.setDebugLogging, True, ["logStatusWarning", "logStatusError"],
                match="log category 'logStatusWarning' is not declared")
        # after fmi2Error only getters, fmi2SetFMUstate, fmi2Reset and fmi2FreeInstance remain
        p.fails(p.slave.setupExperiment, None, 0.0, match="Illegal call sequence")
        p.slave.reset()
        p.initialized()
        assert p.slave.getReal([p.vr["y"]]) == [1.0]
    finally:
        p.free()


def test_call_sequence_and_values_are_checked(c_fmus, tmp_path):
    unzipdir = tmp_path / "fo"
    fo = Logged(c_fmus["first_order"], unzipdir)
    try:
        fo.fails(fo.slave.doStep, 0.0, 0.1, match="fmi2DoStep: Illegal call sequence")
    finally:
        fo.free()

    fo = Logged(c_fmus["first_order"], unzipdir).initialized(stop_time=1.0)
    try:
        vr = fo.vr
        state = fo.slave.getFMUstate()
        fo.fails(fo.slave.doStep, 0.5, 0.1, match="currentCommunicationPoint = 0.5 s, but the instance is at t = 0 s")
        # fmi2SetFMUstate leads back out of the error phase
        fo.slave.setFMUstate(state)
        fo.slave.doStep(0.0, 0.25)
        fo.fails(fo.slave.setReal, [vr["tau"]], [1.0], match="parameter tau is fixed")
        fo.slave.setFMUstate(state)
        fo.fails(fo.slave.setReal, [vr["y"]], [1.0], match="y is an output")
        fo.slave.setFMUstate(state)
        fo.fails(fo.slave.setReal, [vr["u"]], [math.nan], match="not a finite number")
        fo.slave.setFMUstate(state)
        fo.fails(fo.slave.doStep, 0.0, 1.5, match="passes stopTime = 1 s")
        fo.slave.setFMUstate(state)
        fo.fails(fo.slave.doStep, 0.0, 0.0, match="must be > 0")
        fo.slave.freeFMUstate(state)
    finally:
        fo.free()

    fo = Logged(c_fmus["first_order"], unzipdir)
    try:
        fo.fails(lambda: fo.initialized(tau=-1.0), match="parameter tau = -1 is invalid; valid range: (0, inf) s")
    finally:
        fo.free()

    pc = Logged(c_fmus["propeller_c"], tmp_path / "pc")
    try:
        pc.fails(lambda: pc.initialized(D=7.0), match="parameter D = 7 is invalid; valid range: (0, 5] m")
    finally:
        pc.free()


# -- heactv's master ------------------------------------------------------------------------
SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"


def write_first_order_ssp(fmu: Path, path: Path, parameters: dict[str, float], stop_time: float) -> Path:
    """A minimal SSP 1.0: one component ``first`` with its parameters bound inline."""
    from lxml import etree

    def q(ns: str, tag: str) -> str:
        return f"{{{ns}}}{tag}"

    root = etree.Element(q(SSD, "SystemStructureDescription"), nsmap={"ssd": SSD, "ssc": SSC, "ssv": SSV},
                         version="1.0", name="first_order_alone")
    system = etree.SubElement(root, q(SSD, "System"), name="first_order_alone")
    elements = etree.SubElement(system, q(SSD, "Elements"))
    comp = etree.SubElement(elements, q(SSD, "Component"), name="first",
                            type="application/x-fmu-sharedlibrary", source="resources/first_order.fmu")
    connectors = etree.SubElement(comp, q(SSD, "Connectors"))
    for name, kind in (("u", "input"), ("y", "output"), *((p, "parameter") for p in parameters)):
        etree.SubElement(etree.SubElement(connectors, q(SSD, "Connector"), name=name, kind=kind), q(SSC, "Real"))
    binding = etree.SubElement(etree.SubElement(comp, q(SSD, "ParameterBindings")), q(SSD, "ParameterBinding"))
    pset = etree.SubElement(etree.SubElement(binding, q(SSD, "ParameterValues")), q(SSV, "ParameterSet"),
                            version="1.0", name="default")
    params = etree.SubElement(pset, q(SSV, "Parameters"))
    for name, value in parameters.items():
        etree.SubElement(etree.SubElement(params, q(SSV, "Parameter"), name=name), q(SSV, "Real"),
                         value=repr(float(value)))
    etree.SubElement(root, q(SSD, "DefaultExperiment"), startTime="0.0", stopTime=repr(float(stop_time)))
    ssd = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    import fmpy
    schema = etree.XMLSchema(etree.parse(str(Path(fmpy.__file__).parent / "ssp" / "schema"
                                             / "SystemStructureDescription.xsd")))
    schema.assertValid(etree.fromstring(ssd))
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.write(fmu, "resources/first_order.fmu")
    return path


def read_csv_columns(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return {name: np.array([float(r[j]) for r in rows[1:]]) for j, name in enumerate(rows[0])}


def test_first_order_alone_from_an_ssp_matches_the_closed_form(c_fmus, tmp_path):
    """Parameters bound in the SSP (not the FMU's defaults K = 2, tau = 0.5, x0 = 1), the
    input held with ``--set first.u=...``; the step is exact, so the closed form holds to
    rounding at every communication point."""
    K, tau, x0, u = 3.0, 0.25, -1.0, 1.5
    ssp = write_first_order_ssp(c_fmus["first_order"], tmp_path / "first.ssp",
                                {"K": K, "tau": tau, "x0": x0}, stop_time=2.0)
    proc = heactv("run", str(ssp), "--step", "0.01", "--stop-time", "2.0", "--set", f"first.u={u}",
                  "--out", str(tmp_path / "f.csv"), "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    cols = read_csv_columns(tmp_path / "f.csv")
    t, y = cols["time"], cols["first.y"]
    np.testing.assert_allclose(t, np.arange(201) * 0.01, rtol=0, atol=1e-12)
    exact = K * u + (x0 - K * u) * np.exp(-t / tau)
    np.testing.assert_allclose(y, exact, rtol=0, atol=1e-9)
    # it moved: from x0 to within exp(-8) of the gap to K u after 8 tau
    assert y[0] == x0 and abs(y[-1] - K * u) < 1e-3 * abs(x0 - K * u)


@pytest.fixture(scope="module")
def scenario_runs(c_fmus, tmp_path_factory):
    """``heactv run --replace`` and ``heactv compare --replace`` with the C propeller on the default
    system exported with the drag-following propeller rule, side by side (each is one process:
    two cores)."""
    d = tmp_path_factory.mktemp("scenario")
    replace = f"propeller={c_fmus['propeller_c']}"
    # the drag-following propeller rule (prop_mode 1), so that the propeller pushes the whole run
    # (the default rule commands it only as the slip nears its limit: a few newtons here)
    export = heactv("export-ssp", "--set", "controller.prop_mode=1", "--out", str(d / "drag.ssp"))
    assert export.returncode == 0, export.stderr
    run = heactv_popen("run", "drag.ssp", "--replace", replace, "--out", "run.csv", "--summary-json", "run.json",
                       "--quiet", cwd=d)
    compare = heactv_popen("compare", "drag.ssp", "--replace", replace, "--out", "compare", cwd=d)
    results = {}
    for name, p in (("run", run), ("compare", compare)):
        out, err = p.communicate(timeout=600)
        results[name] = subprocess.CompletedProcess(p.args, p.returncode, out, err)
    return d, results


def test_c_propeller_drives_the_default_scenario_to_50_m(scenario_runs):
    d, results = scenario_runs
    proc = results["run"]
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((d / "run.json").read_text())
    assert summary["status"] == "stopped", summary
    assert summary["distance_m"] >= 49.9, summary
    cols = read_csv_columns(d / "run.csv")
    assert cols["propeller.thrust"].max() > 50.0  # the propeller pushed


def test_compare_with_the_c_propeller_agrees_with_the_baseline(scenario_runs):
    """The C propeller solves the same equations with the same RK4 sub-steps, and IEEE-754
    arithmetic (+ - * / sqrt correctly rounded, no FMA contraction) evaluated in the same order
    as components/propeller.py: each propeller step agrees to the last bit
    (test_c_host.py::test_c_propeller_matches_ours_in_the_c_host), and the whole run came out
    identical when measured (108 columns over the whole run, difference 0.0).  A master that wrote the
    FMUs' XML start values would give the C propeller K_e = 0.07 and ours 0.07000000000000001
    (pythonfmu's 16 digits), and the closed loop (PI speed control, stop condition) could
    amplify such a rounding-level difference by a few orders of magnitude; so the summary
    numbers and every recorded signal are held to SCENARIO_RTOL = 1e-9 relative: room for
    rounding, none for a different physics: a 1 % larger figure of merit (FM = 0.7272) moved
    energy_used_Wh by -1.4e-3 and mean_speed_mps by 4.8e-5 relative when measured."""
    d, results = scenario_runs
    proc = results["compare"]
    assert proc.returncode == 0, proc.stderr
    data = json.loads((d / "compare" / "compare.json").read_text())
    base, swapped = data["summaries"]["baseline"], data["summaries"]["swapped"]
    assert base["status"] == swapped["status"] == "stopped"
    assert base["steps"] == swapped["steps"]
    for key, value in base.items():
        if key in ("status", "wall_time_s", "reason") or not isinstance(value, (int, float)):
            continue
        assert swapped[key] == pytest.approx(value, rel=SCENARIO_RTOL, abs=1e-12), key
        assert data["difference"][key] == pytest.approx(swapped[key] - value, abs=1e-12), key
    a = read_csv_columns(d / "compare" / "baseline.csv")
    b = read_csv_columns(d / "compare" / "swapped.csv")
    assert set(a) == set(b) and len(a["time"]) == len(b["time"])
    for name in a:
        np.testing.assert_allclose(b[name], a[name], rtol=SCENARIO_RTOL, atol=1e-12, err_msg=name)


def _without_state(fmu: Path, out: Path) -> Path:
    """A copy of ``fmu`` whose modelDescription says canGetAndSetFMUstate="false"."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = (data.replace(b'canGetAndSetFMUstate="true"', b'canGetAndSetFMUstate="false"')
                            .replace(b'canSerializeFMUstate="true"', b'canSerializeFMUstate="false"'))
                assert b'canGetAndSetFMUstate="false"' in data
            dst.writestr(item, data)
    return out


def test_adaptive_step_without_rollback_runs_an_fmu_that_cannot_save_its_state(c_fmus, tmp_path):
    """The error-controlled step without rollback needs no fmi2GetFMUstate: the C first-order FMU,
    declared unable to get and set its state, is refused with rollback and runs without it; its
    step is exact for a held input, so the result is the closed form at every (variable) point."""
    from heactv.system.engine.adaptive import AdaptiveMaster
    from heactv.system.engine.errors import SystemDescriptionError
    from heactv.system.engine.ssp import read_ssp
    K, tau, x0, u = 3.0, 0.25, -1.0, 1.5
    fmu = _without_state(c_fmus["first_order"], tmp_path / "first_order.fmu")
    system = read_ssp(write_first_order_ssp(fmu, tmp_path / "first.ssp", {"K": K, "tau": tau, "x0": x0},
                                            stop_time=2.0))
    system.set("first.u", u)
    kw = dict(tolerance=0.05, h_min=1e-3, h_max=0.5, h0=0.01, variables=["first.y"], estimate="extrapolation",
              record=["first.y"])
    with pytest.raises(SystemDescriptionError, match="canGetAndSetFMUstate"):
        AdaptiveMaster(system, **kw).run()
    res = AdaptiveMaster(system, rollback=False, **kw).run()
    assert res.status == "completed" and res.adaptive["rejected"] == 0
    t, y = np.asarray(res.column("time")), np.asarray(res.column("first.y"))
    np.testing.assert_allclose(y, K * u + (x0 - K * u) * np.exp(-t / tau), rtol=0, atol=1e-9)
    h = np.diff(t)
    # the step follows the change of y: small while it moves fast, grown as it settles
    assert h[0] < 0.05 and h[-2] > 4 * h[0] and t[-1] == pytest.approx(2.0)
