"""Corpus of bad inputs: each case makes ONE defect in an otherwise valid input.

The inputs are generated from the default system's exported ``.ssp`` (``heactv
export-ssp``) by :func:`make` in a session fixture (tests/test_corpus.py), so they stay
valid apart from the one defect.  Each case gives

* ``name``: identifier (also the generated file's stem);
* ``make(base, fmu, out) -> list[str]``: writes the input file(s) under ``out`` and
  returns the command line (``base`` is the valid .ssp, ``fmu`` a valid FMU file);
* ``needles``: substrings the one-line message must contain (besides exit status 2).
"""
from __future__ import annotations

import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

SSD = "SystemStructure.ssd"


@dataclass(frozen=True)
class Case:
    name: str
    make: Callable[[Path, Path, Path], list[str]]
    needles: tuple[str, ...]
    exit: int = 2


def _rezip(src: Path, dst: Path, edit=None, add: dict | None = None) -> Path:
    """Copy a zip, ``edit(name, bytes) -> bytes | None`` (None drops the member)."""
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w", zipfile.ZIP_STORED) as zo:
        for n in zi.namelist():
            data = zi.read(n)
            if edit is not None:
                data = edit(n, data)
            if data is not None:
                zo.writestr(n, data)
        for n, data in (add or {}).items():
            zo.writestr(n, data)
    return dst


def _sub(member: str, old: str, new: str, count: int = 1):
    def edit(n, data):
        if n != member:
            return data
        text = data.decode()
        assert old in text, (member, old)
        return text.replace(old, new, count).encode()
    return edit


def ssd_case(name, old, new, needles, extra=(), member=SSD, count=1):
    def make(base, fmu, out):
        p = _rezip(base, out / f"{name}.ssp", _sub(member, old, new, count))
        return ["run", str(p), "--quiet", "--out", str(out / f"{name}.csv"), *extra]
    return Case(name, make, (f"{name}.ssp", *needles))


def raw_ssp(name, content: bytes, needles):
    def make(base, fmu, out):
        p = out / f"{name}.ssp"
        p.write_bytes(content if content != b"HALF" else base.read_bytes()[: base.stat().st_size // 2])
        return ["run", str(p), "--quiet"]
    return Case(name, make, (f"{name}.ssp", *needles))


def ssp_edit(name, edit, needles, add=None):
    def make(base, fmu, out):
        p = _rezip(base, out / f"{name}.ssp", edit, add)
        return ["run", str(p), "--quiet", "--out", str(out / f"{name}.csv")]
    return Case(name, make, (f"{name}.ssp", *needles))


def fmu_case(name, edit, needles, add=None):
    def make(base, fmu, out):
        p = _rezip(fmu, out / f"{name}.fmu", edit, add)
        return ["inspect", str(p)]
    return Case(name, make, (f"{name}.fmu", *needles))


def cli_case(name, extra, needles):
    def make(base, fmu, out):
        return ["run", str(base), "--quiet", "--out", str(out / f"{name}.csv"), *extra]
    return Case(name, make, needles)


def _md_sub(old, new):
    def edit(n, data):
        if n != "modelDescription.xml":
            return data
        t = data.decode()
        t2 = re.sub(old, new, t, count=1, flags=re.S)
        assert t2 != t, old
        return t2.encode()
    return edit


_CONN = '<ssd:Connection startElement="vehicle" startConnector="x" endElement="terrain" endConnector="x"/>'
_TER = 'resources/terrain.ssv'

CASES: list[Case] = [
    # --- system files: archive ------------------------------------------------------
    raw_ssp("ssp_not_zip", b"this is not a zip\n", ["not a zip"]),
    raw_ssp("ssp_empty", b"", ["not a zip"]),
    raw_ssp("ssp_truncated", b"HALF", ["not an SSP archive"]),
    ssp_edit("ssp_no_ssd", lambda n, d: None if n == SSD else d, ["has no SystemStructure.ssd"]),
    ssp_edit("ssp_member_slip", None, ["'../evil.txt'", "points outside the archive"],
             add={"../evil.txt": b"x"}),
    # --- SSD: XML and schema ----------------------------------------------------------
    ssd_case("ssd_malformed", "</ssd:System>", "", ["SystemStructure.ssd", "malformed XML"]),
    ssp_edit("ssd_garbage", lambda n, d: b"\xff\xfe\x00garbage" if n == SSD else d,
             ["SystemStructure.ssd", "malformed XML"]),
    ssd_case("ssd_schema_element", "<ssd:Elements>", "<ssd:Elements><ssd:Bogus/>",
             ["SystemStructure.ssd", "SSP 1.0 schema", "Bogus"]),
    ssd_case("ssd_schema_version", 'version="1.0" name="heactv_default">', 'name="heactv_default">',
             ["SSP 1.0 schema", "version"]),
    ssd_case("ssd_schema_start_time", '<ssd:DefaultExperiment startTime="0.0"',
             '<ssd:DefaultExperiment startTime="soon"', ["SSP 1.0 schema", "soon"]),
    # --- SSD: components and connections ---------------------------------------------
    ssd_case("conn_unknown_component", _CONN, _CONN.replace('endElement="terrain"', 'endElement="terrainX"'),
             ["unknown component 'terrainX'", "vehicle.x -> terrainX.x"]),
    ssd_case("conn_unknown_variable", _CONN, _CONN.replace('startConnector="x"', 'startConnector="xx"'),
             ["component 'vehicle'", "no variable 'xx'"]),
    ssd_case("conn_output_to_output",
             '<ssd:Connection startElement="terrain" startConnector="F_traction" endElement="vehicle" endConnector="F_traction"/>',
             '<ssd:Connection startElement="terrain" startConnector="F_traction" endElement="vehicle" endConnector="v"/>',
             ["terrain.F_traction -> vehicle.v", "causality 'output'"]),
    ssd_case("conn_input_to_input", _CONN, _CONN.replace('startConnector="x"', 'startConnector="F_traction"'),
             ["vehicle.F_traction -> terrain.x", "causality 'input'"]),
    ssd_case("conn_two_sources", _CONN, _CONN + '\n      <ssd:Connection startElement="vehicle" '
             'startConnector="z" endElement="terrain" endConnector="x"/>', ["terrain.x", "two sources"]),
    ssd_case("connector_type_mismatch", '<ssd:Connector name="x" kind="output">\n            <ssc:Real unit="m"/>',
             '<ssd:Connector name="x" kind="output">\n            <ssc:Integer/>',
             ["component 'vehicle'", "connector 'x'", "Integer", "Real", "type mismatch"]),
    ssd_case("connector_kind_mismatch", '<ssd:Connector name="x" kind="output">',
             '<ssd:Connector name="x" kind="input">', ["connector 'x'", "kind 'input'", "causality 'output'"]),
    ssd_case("connector_unknown", '<ssd:Connector name="x" kind="output">',
             '<ssd:Connector name="x_nope" kind="output">', ["connector 'x_nope'", "no such variable"]),
    ssd_case("fmu_zip_slip", 'source="resources/terrain.fmu"', 'source="../../terrain.fmu"',
             ["'../../terrain.fmu'", "points outside the SSP"]),
    ssd_case("fmu_absolute_path", 'source="resources/terrain.fmu"', 'source="/etc/passwd"',
             ["'/etc/passwd'", "points outside the SSP"]),
    ssd_case("fmu_url", 'source="resources/terrain.fmu"', 'source="https://example.org/t.fmu"',
             ["only relative paths"]),
    ssd_case("fmu_missing", 'source="resources/terrain.fmu"', 'source="resources/nothere.fmu"',
             ["component 'terrain'", "'resources/nothere.fmu' not found in the SSP"]),
    ssp_edit("fmu_in_ssp_not_zip", lambda n, d: b"not an fmu" if n == "resources/plenum.fmu" else d,
             ["component 'plenum'", "plenum.fmu", "not a zip"]),
    ssd_case("duplicate_component", '<ssd:Component name="terrain"', '<ssd:Component name="vehicle"',
             ["duplicate component name 'vehicle'"]),
    ssd_case("component_not_fmu", '<ssd:Component name="terrain" type="application/x-fmu-sharedlibrary"',
             '<ssd:Component name="terrain" type="application/x-ssp-package"',
             ["component 'terrain'", "'application/x-ssp-package'", "not supported"]),
    # --- parameter values (.ssv) ------------------------------------------------------
    ssd_case("ssv_wrong_type", '<ssv:Parameter name="patch1.enabled">\n      <ssv:Boolean value="true"/>',
             '<ssv:Parameter name="patch1.enabled">\n      <ssv:Real value="1.0"/>',
             ["terrain", "'patch1.enabled'", "Boolean in the FMU", "Real"], member=_TER),
    ssd_case("ssv_unknown_parameter", '<ssv:Parameter name="soil.phi">', '<ssv:Parameter name="soil.psi">',
             ["component 'terrain'", "unknown parameter 'soil.psi'"], member=_TER),
    ssd_case("ssv_not_a_number", '<ssv:Parameter name="soil.phi">\n      <ssv:Real value="20.0"/>',
             '<ssv:Parameter name="soil.phi">\n      <ssv:Real value="twenty"/>',
             ["terrain.ssv", "SSP 1.0 schema", "twenty"], member=_TER),
    ssd_case("ssv_malformed", "</ssv:ParameterSet>", "", ["terrain.ssv", "malformed XML"], member=_TER),
    ssp_edit("ssv_missing", lambda n, d: None if n == _TER else d,
             ["'resources/terrain.ssv' not found in the SSP"]),
    ssd_case("ssv_out_of_range", '<ssv:Parameter name="soil.phi">\n      <ssv:Real value="20.0"/>',
             '<ssv:Parameter name="soil.phi">\n      <ssv:Real value="95.0"/>',
             ["component 'terrain'", "TerrainParams.soil.phi", "95.0", "[0, 90) deg"], member=_TER),
    # --- experiment in the SSD ----------------------------------------------------------
    ssd_case("experiment_stop_before_start", 'stopTime="60.0"', 'stopTime="-1.0"',
             ["stop time -1.0", "greater than start time 0.0"]),
    ssd_case("experiment_negative_step", 'step="0.01"', 'step="-0.01"', ["step size must be > 0", "-0.01"]),
    ssd_case("experiment_step_not_multiple", 'step="0.01"', 'step="0.07"',
             ["not a whole multiple", "0.07"]),
    ssd_case("experiment_bad_stop_condition", 'stopCondition="', 'stopCondition="?? ',
             ["stop condition", "not of the form"]),
    # --- FMU files ------------------------------------------------------------------------
    Case("fmu_not_zip", lambda b, f, o: (o.joinpath("fmu_not_zip.fmu").write_text("x"),
                                         ["inspect", str(o / "fmu_not_zip.fmu")])[1],
         ("fmu_not_zip.fmu", "not a zip")),
    fmu_case("fmu_no_model_description", lambda n, d: None if n == "modelDescription.xml" else d,
             ["no modelDescription.xml"]),
    fmu_case("fmu_malformed_md", lambda n, d: d[: len(d) // 2] if n == "modelDescription.xml" else d,
             ["modelDescription.xml", "not well-formed XML"]),
    fmu_case("fmu_fmi1", _md_sub(r'fmiVersion="2.0"', 'fmiVersion="1.0"'),
             ["FMI version '1.0'", "FMI 2.0 co-simulation"]),
    fmu_case("fmu_fmi3", _md_sub(r'fmiVersion="2.0"', 'fmiVersion="3.0"'),
             ["FMI version '3.0'", "FMI 2.0 co-simulation"]),
    fmu_case("fmu_model_exchange_only", _md_sub(r'<CoSimulation\b[^>]*?modelIdentifier="([^"]+)"[^>]*/>',
                                               r'<ModelExchange modelIdentifier="\1"/>'),
             ["model exchange only", "FMI 2.0 co-simulation"]),
    fmu_case("fmu_no_binary", lambda n, d: None if n.startswith("binaries/") else d,
             ["no binary for platform"]),
    fmu_case("fmu_wrong_root", _md_sub(r"<fmiModelDescription\b.*</fmiModelDescription>", "<model/>"),
             ["root element <model>"]),
    # --- CLI and parameters ---------------------------------------------------------------
    cli_case("set_unknown_component", ["--set", "nocomp.x=1"], ["--set nocomp.x", "unknown component 'nocomp'"]),
    cli_case("set_unknown_variable", ["--set", "terrain.soil.psi=1"],
             ["--set terrain.soil.psi", "no variable 'soil.psi'"]),
    cli_case("set_not_assignment", ["--set", "terrain.soil.phi"], ["'terrain.soil.phi'", "NAME=VALUE"]),
    cli_case("set_non_numeric", ["--set", "terrain.soil.phi=abc"], ["--set terrain.soil.phi", "'abc' is not a number"]),
    cli_case("set_nan", ["--set", "terrain.soil.phi=nan"], ["--set terrain.soil.phi", "not a finite number"]),
    cli_case("set_out_of_range", ["--set", "terrain.soil.phi=95", "--stop-time", "0.1"],
             ["component 'terrain'", "TerrainParams.soil.phi", "95.0", "[0, 90) deg"]),
    cli_case("set_negative_weight", ["--set", "vehicle.W=-5", "--stop-time", "0.1"],
             ["component 'vehicle'", "VehicleParams.W", "-5.0"]),
    cli_case("set_output", ["--set", "vehicle.x=1"], ["--set vehicle.x", "causality 'output'"]),
    cli_case("set_integer_fraction", ["--set", "sensors.seed=1.5"], ["sensors.seed", "1.5", "Integer"]),
    cli_case("step_zero", ["--step", "0"], ["--step must be > 0", "0.0"]),
    cli_case("step_negative", ["--step", "-0.01"], ["--step must be > 0", "-0.01"]),
    cli_case("step_not_number", ["--step", "abc"], ["--step", "'abc'"]),
    cli_case("step_nan", ["--step", "nan"], ["--step must be > 0", "nan"]),
    cli_case("stop_zero", ["--stop-time", "0"], ["--stop-time must be > 0"]),
    cli_case("step_not_multiple", ["--step", "0.07", "--stop-time", "1"],
             ["stop - start = 1.0 s is not a whole multiple of the step 0.07 s"]),
    cli_case("algorithm_unknown", ["--algorithm", "rk45"], ["--algorithm", "'rk45'"]),
    cli_case("record_unknown", ["--record", "vehicle.nope"], ["recorded variable 'vehicle.nope'", "no variable 'nope'"]),
    cli_case("replace_missing_fmu", ["--replace", "terrain=/nonexistent/t.fmu"], ["--replace terrain", "/nonexistent/t.fmu"]),
    Case("system_missing", lambda b, f, o: ["run", str(o / "nothere.ssp")], ("nothere.ssp", "not found")),
]
