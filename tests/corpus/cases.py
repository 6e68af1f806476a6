"""Corpus of bad inputs: each case makes ONE defect in an otherwise valid input.

The inputs are generated from the default system's exported ``.ssp`` (``heactv
export-ssp``) by :func:`make` in a session fixture (tests/test_corpus.py), so they stay
valid apart from the one defect.  Each case gives

* ``name``: identifier (also the generated file's stem);
* ``make(base, fmu, out) -> list[str]``: writes the input file(s) under ``out`` and
  returns the command line (``base`` is the valid .ssp, ``fmu`` a valid FMU file);
* ``needles``: substrings the one-line message must contain (besides exit status 2);
* ``kind``: the class of bad input or fault (docs/reliability.md counts the cases of each);
* ``exit``, ``prefix``: the exit status and how the one line starts (default 2, "heactv: error:");
* ``check(folder)``: what the files must be afterwards, besides the rule every case obeys (an
  exit-2 case leaves every file of its folder as it was: byte for byte, nothing added, no
  temporary file; tests/test_corpus.py puts an earlier result at each ``--out``/``--summary-json``
  of a run first);
* ``child``: run as the ``heactv`` console script in a child process (an FMU that fails inside
  pythonfmu's error path, which may leave the host interpreter unusable).

The FMU-door cases (``--replace`` with an FMU lacking a connected variable, with a variable of
another type, without a binary for this platform, with a broken binary in an isolated child
process) and the faults (an FMU whose constructor raises) use variants of the default system's
plenum FMU made by :func:`plenum_variant`.
"""
from __future__ import annotations

import json
import os
import re
import sys
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

SSD = "SystemStructure.ssd"


@dataclass(frozen=True)
class Case:
    name: str
    make: Callable[[Path, Path, Path], list[str]]
    needles: tuple[str, ...]
    exit: int = 2
    kind: str = ""
    prefix: str = "heactv: error:"
    check: Callable[[Path], None] | None = None
    child: bool = False


def kind(name: str, cases: list[Case]) -> list[Case]:
    return [replace(c, kind=name) for c in cases]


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

CASES: list[Case] = [*kind("system file: archive", [
    raw_ssp("ssp_not_zip", b"this is not a zip\n", ["not a zip"]),
    raw_ssp("ssp_empty", b"", ["not a zip"]),
    raw_ssp("ssp_truncated", b"HALF", ["not an SSP archive"]),
    ssp_edit("ssp_no_ssd", lambda n, d: None if n == SSD else d, ["has no SystemStructure.ssd"]),
    ssp_edit("ssp_member_slip", None, ["'../evil.txt'", "points outside the archive"],
             add={"../evil.txt": b"x"}),
    ]), *kind("system file: SSD XML and schema", [
    ssd_case("ssd_malformed", "</ssd:System>", "", ["SystemStructure.ssd", "malformed XML"]),
    ssp_edit("ssd_garbage", lambda n, d: b"\xff\xfe\x00garbage" if n == SSD else d,
             ["SystemStructure.ssd", "malformed XML"]),
    ssd_case("ssd_schema_element", "<ssd:Elements>", "<ssd:Elements><ssd:Bogus/>",
             ["SystemStructure.ssd", "SSP 1.0 schema", "Bogus"]),
    ssd_case("ssd_schema_version", 'version="1.0" name="heactv_default">', 'name="heactv_default">',
             ["SSP 1.0 schema", "version"]),
    ssd_case("ssd_schema_start_time", '<ssd:DefaultExperiment startTime="0.0"',
             '<ssd:DefaultExperiment startTime="soon"', ["SSP 1.0 schema", "soon"]),
    ]), *kind("system file: components and connections", [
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
    ]), *kind("system file: parameter values (.ssv)", [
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
    ]), *kind("system file: experiment", [
    ssd_case("experiment_stop_before_start", 'stopTime="60.0"', 'stopTime="-1.0"',
             ["stop time -1.0", "greater than start time 0.0"]),
    ssd_case("experiment_negative_step", 'step="0.01"', 'step="-0.01"', ["step size must be > 0", "-0.01"]),
    ssd_case("experiment_step_not_multiple", 'step="0.01"', 'step="0.07"',
             ["not a whole multiple", "0.07"]),
    ssd_case("experiment_bad_stop_condition", 'stopCondition="', 'stopCondition="?? ',
             ["stop condition", "not of the form"]),
    ]), *kind("FMU file", [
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
    ]), *kind("command line: names and values", [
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
    cli_case("step_zero", ["--step", "0"], ["--step", "must be a finite number > 0", "'0'"]),
    cli_case("step_negative", ["--step", "-0.01"], ["--step", "must be a finite number > 0", "'-0.01'"]),
    cli_case("step_not_number", ["--step", "abc"], ["--step", "'abc'"]),
    cli_case("step_nan", ["--step", "nan"], ["--step", "must be a finite number", "'nan'"]),
    cli_case("stop_zero", ["--stop-time", "0"], ["--stop-time", "must be a finite number > 0"]),
    cli_case("step_not_multiple", ["--step", "0.07", "--stop-time", "1"],
             ["stop - start = 1.0 s is not a whole multiple of the step 0.07 s"]),
    cli_case("algorithm_unknown", ["--algorithm", "rk45"], ["--algorithm", "'rk45'"]),
    cli_case("record_unknown", ["--record", "vehicle.nope"], ["recorded variable 'vehicle.nope'", "no variable 'nope'"]),
    cli_case("replace_missing_fmu", ["--replace", "terrain=/nonexistent/t.fmu"], ["--replace terrain", "/nonexistent/t.fmu"]),
    Case("system_missing", lambda b, f, o: ["run", str(o / "nothere.ssp")], ("nothere.ssp", "not found")),
])]


# ----------------------------------------------------------------------------------------
# the cases of issue 15: outputs, values, sweep SPECs, the FMU door, faults
# ----------------------------------------------------------------------------------------
def plenum_variant(fmu: Path, dst: Path, *, md=None, script=None, drop=None, binary: bytes | None = None) -> Path:
    """A copy of the plenum FMU ``fmu``: ``md(text) -> text`` edits modelDescription.xml,
    ``script(text) -> text`` its Python shim, ``drop(name) -> bool`` leaves members out,
    ``binary`` replaces the linux64 library."""
    with zipfile.ZipFile(fmu) as zi:
        module = zi.read("resources/slavemodule.txt").decode().strip()

    def edit(n, data):
        if drop is not None and drop(n):
            return None
        if md is not None and n == "modelDescription.xml":
            return md(data.decode()).encode()
        if script is not None and n == f"resources/{module}.py":
            return script(data.decode()).encode()
        if binary is not None and n.startswith("binaries/linux64/"):
            return binary
        return data
    return _rezip(fmu, dst, edit)


def _rename_variable(old: str, new: str):
    def md(text):
        assert f'name="{old}"' in text
        return text.replace(f'name="{old}"', f'name="{new}"', 1)
    return md


def _retype_variable(name: str):
    """The variable ``name`` made a discrete Integer (a valid FMU, the wrong type for the system)."""
    def md(text):
        t = re.sub(rf'(<ScalarVariable name="{name}"[^>]*?)variability="continuous"([^>]*>\s*)<Real[^>]*/>',
                   r'\1variability="discrete"\2<Integer start="0"/>', text, count=1)
        assert t != text
        return t
    return md


def _constructor_raises(text: str) -> str:
    cls = re.search(r"^class (\w+)\(", text, re.M).group(1)
    return text + (f"\n\ndef _heactv_test_init(self, **kwargs):\n"
                   f"    raise RuntimeError('heactv test: the constructor of {cls} fails')\n\n\n"
                   f"{cls}.__init__ = _heactv_test_init\n")


def replace_case(name, variant, needles, extra=(), **kw):
    """``run --replace plenum=VARIANT`` (an earlier result at --out must survive)."""
    def make(base, fmu, out):
        p = plenum_variant(fmu, out / f"{name}.fmu", **variant)
        return ["run", str(base), "--quiet", "--stop-time", "0.05", "--out", str(out / f"{name}.csv"),
                "--summary-json", str(out / f"{name}.json"), "--replace", f"plenum={p}", *extra]
    return Case(name, make, (f"{name}.fmu", *needles), **kw)


def out_case(name, make, needles):
    """A command whose output paths are bad: ``make(base, fmu, out) -> argv``."""
    return Case(name, make, tuple(needles))


def _run(base, *more) -> list[str]:
    return ["run", str(base), "--quiet", "--stop-time", "0.05", *map(str, more)]


def _write(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


def _copy(src: Path, dst: Path) -> Path:
    dst.write_bytes(src.read_bytes())
    return dst


def _unwritable(out: Path) -> Path:
    """A folder this process cannot create files in (/sys for root, a 0555 folder otherwise)."""
    if os.geteuid() == 0:
        return Path("/sys")
    d = out / "readonly"
    d.mkdir(exist_ok=True)
    d.chmod(0o555)
    return d


def _spec_case(name, text, needles, extra=()):
    """``heactv sweep SPEC`` with a SPEC that must be refused before any run (the system is the
    corpus base: ``{base}`` in ``text``)."""
    def make(base, fmu, out):
        p = out / f"{name}.toml"
        if text is None:
            p.write_bytes(b"\xff\xfe not text\n")
        else:
            p.write_text(text.replace("{base}", str(base).replace("\\", "/")))
        return ["sweep", str(p), "--workers", "0", "--quiet", "--out", str(out / "sweep_out"), *extra]

    def check(out):
        assert not (out / "sweep_out").exists(), "the refused sweep created its folder"
    return Case(name, make, (f"{name}.toml", *needles), check=check)


_SPEC_OK = ('[sweep]\nsystem = "{base}"\nstop_time = 0.05\nstep = 0.01\nstop_condition = "none"\n'
            '[parameters."vehicle.W"]\nvalues = [3000.0, 3500.0]\n[outputs]\nsummary = ["distance_m"]\n')


def _csv_header(out: Path, name: str) -> list[str]:
    return (out / name).read_text().splitlines()[0].split(",")


def _check_record_merged(out: Path) -> None:
    assert _csv_header(out, "record_duplicate.csv") == ["time", "vehicle.x", "vehicle.v"]


def _check_failed_constructor(out: Path) -> None:
    s = json.loads((out / "fault_constructor_raises.json").read_text())
    assert s["status"] == "failed" and s["steps"] == 0, s
    assert "plenum" in s["reason"] and "fmi2Instantiate" in s["reason"], s["reason"]
    assert (out / "fault_constructor_raises.csv").read_text() == EARLIER, "the earlier result was lost"


#: what tests/test_corpus.py writes at each output of a run before it (an earlier result)
EARLIER = "time,earlier.result\n0.0,1.0\n"

_PYTHON = "import sys; from heactv.system.entry import console_main; console_main()"

CASES += [*kind("output paths", [
    out_case("out_is_the_system", lambda b, f, o: _run(_copy(b, o / "sys.ssp"), "--out", o / "sys.ssp"),
             ["--out", "sys.ssp", "is an input"]),
    out_case("out_is_a_replace_fmu",
             lambda b, f, o: _run(b, "--replace", f"plenum={_copy(f, o / 'p.fmu')}", "--out", o / "p.fmu"),
             ["--out", "p.fmu", "is an input"]),
    out_case("out_equals_summary_json", lambda b, f, o: _run(b, "--out", o / "x.json", "--summary-json", o / "x.json"),
             ["--out and --summary-json", "same path", "x.json"]),
    out_case("out_is_a_folder", lambda b, f, o: _run(b, "--out", o), ["--out", "is a folder"]),
    out_case("summary_json_is_a_folder", lambda b, f, o: _run(b, "--out", o / "r.csv", "--summary-json", o),
             ["--summary-json", "is a folder"]),
    out_case("out_under_a_file", lambda b, f, o: _run(b, "--out", _write(o / "r.txt", "x") / "x.csv"),
             ["--out", "r.txt", "is not a folder"]),
    out_case("out_unwritable_folder", lambda b, f, o: _run(b, "--out", _unwritable(o) / "r.csv"),
             ["--out", "cannot write in"]),
    out_case("summary_json_dev_full", lambda b, f, o: _run(b, "--out", o / "r.csv", "--summary-json", "/dev/full"),
             ["--summary-json", "/dev/full", "cannot write", "No space left"]),
    out_case("export_out_is_the_system",
             lambda b, f, o: ["export-ssp", str(_copy(b, o / "sys.ssp")), "--out", str(o / "sys.ssp")],
             ["--out", "sys.ssp", "is an input"]),
    out_case("plot_out_is_a_file",
             lambda b, f, o: ["plot", str(_write(o / "r.csv", "time,a\n0,1\n")), "--out", str(_write(o / "f", "x"))],
             ["--out", "is a file, not a folder"]),
    out_case("compare_out_is_a_replace_fmu",
             lambda b, f, o: ["compare", str(b), "--replace", f"plenum={_copy(f, o / 'p.fmu')}", "--out", str(o / "p.fmu")],
             ["--out", "p.fmu", "is a file, not a folder"]),
    out_case("sweep_out_is_the_spec",
             lambda b, f, o: ["sweep", str(_write(o / "s.toml", _SPEC_OK.replace("{base}", str(b)))), "--out",
                              str(o / "s.toml")],
             ["--out", "s.toml", "is a file, not a folder"]),
    out_case("validate_out_is_a_file", lambda b, f, o: ["validate", "--fast", "--out", str(_write(o / "f", "x"))],
             ["--out", "is a file, not a folder"]),
    out_case("validate_json_is_a_folder", lambda b, f, o: ["validate", "--fast", "--json", str(o)],
             ["--json", "is a folder"]),
    out_case("validate_doc_without_figures",
             lambda b, f, o: ["validate", "--fast", "--doc", str(o / "v.md"), "--json", str(o / "v.json")],
             ["--doc", "give --out"]),
    out_case("accuracy_json_is_a_folder", lambda b, f, o: ["accuracy", "--fast", "--json", str(o)],
             ["--json", "is a folder"]),
    out_case("bench_json_is_a_folder", lambda b, f, o: ["bench", "--quick", "--json", str(o)], ["--json", "is a folder"]),
    out_case("evaluate_estimator_out_is_a_file",
             lambda b, f, o: ["evaluate-estimator", "--runs", "1", "--out", str(_write(o / "f", "x"))],
             ["--out", "is a file, not a folder"]),
]), *kind("values: ranges, Booleans, spans, duplicates, CLI numbers", [
    cli_case("set_integer_above_range", ["--set", "sensors.seed=3000000000"],
             ["--set sensors.seed", "'3000000000'", "FMI Integer range", "2147483647"]),
    cli_case("set_integer_1e30", ["--set", "sensors.seed=1e30"], ["--set sensors.seed", "'1e30'", "FMI Integer range"]),
    cli_case("set_integer_below_range", ["--set", "sensors.seed=-2147483649"], ["'-2147483649'", "FMI Integer range"]),
    cli_case("set_integer_inf", ["--set", "sensors.seed=inf"], ["--set sensors.seed", "'inf'", "not a finite number"]),
    cli_case("set_boolean_yes", ["--set", "terrain.patch1.enabled=yes"],
             ["--set terrain.patch1.enabled", "'yes' is not a Boolean", "true, false, 1 or 0"]),
    cli_case("set_boolean_two", ["--set", "terrain.patch1.enabled=2"], ["'2' is not a Boolean"]),
    cli_case("set_real_given_true", ["--set", "terrain.soil.phi=true"], ["--set terrain.soil.phi", "'true' is not a number"]),
    cli_case("stop_shorter_than_one_step", ["--stop-time", "1e-12"], ["1e-12 s is shorter than one step", "0.01"]),
    cli_case("step_subnormal", ["--step", "5e-324"], ["step size 5e-324"]),
    cli_case("stop_time_nan", ["--stop-time", "nan"], ["--stop-time", "'nan'"]),
    cli_case("tolerance_negative", ["--tolerance", "-1"], ["--tolerance", "'-1'"]),
    Case("record_duplicate", lambda b, f, o: ["run", str(b), "--quiet", "--stop-time", "0.02", "--out",
                                               str(o / "record_duplicate.csv"), "--record", "vehicle.x",
                                               "vehicle.v", "vehicle.x"],
         (), exit=0, prefix="", check=_check_record_merged),
    Case("evaluate_estimator_negative_distance", lambda b, f, o: ["evaluate-estimator", "--distance", "-5"],
         ("--distance", "must be a finite number > 0", "'-5'")),
    Case("evaluate_estimator_zero_runs", lambda b, f, o: ["evaluate-estimator", "--runs", "0"],
         ("--runs", "whole number >= 1", "'0'")),
    Case("evaluate_estimator_seed_base_not_whole", lambda b, f, o: ["evaluate-estimator", "--seed-base", "1.5"],
         ("--seed-base", "'1.5'", "not a whole number")),
    Case("sweep_workers_negative", lambda b, f, o: ["sweep", "x.toml", "--workers", "-1"], ("--workers", "'-1'")),
    Case("sweep_step_timeout_zero", lambda b, f, o: ["sweep", "x.toml", "--step-timeout", "0"], ("--step-timeout",)),
]), *kind("sweep SPEC", [
    _spec_case("spec_summary_a_string", _SPEC_OK.replace('summary = ["distance_m"]', 'summary = "distance_m"'),
               ["outputs.summary must be a list of names", "'distance_m'"]),
    _spec_case("spec_columns_not_strings", _SPEC_OK + "columns = [1, 2]\n", ["outputs.columns must be a list"]),
    _spec_case("spec_seed_negative", _SPEC_OK.replace('values = [3000.0, 3500.0]',
                                                      'distribution = "uniform"\nlow = 3000.0\nhigh = 3500.0')
               .replace('step = 0.01\n', 'step = 0.01\nsamples = 2\nseed = -1\n'),
               ["sweep.seed must be a whole number >= 0", "-1"]),
    _spec_case("spec_grid_too_many_runs", _SPEC_OK.replace('values = [3000.0, 3500.0]',
                                                           'grid = {start = 3000.0, stop = 3500.0, num = 20000}')
               + '[parameters."vehicle.m"]\ngrid = {start = 300.0, stop = 350.0, num = 20000}\n',
               ["makes 400000000 runs", "20000 x 20000", "HEACTV_SWEEP_MAX_RUNS"]),
    _spec_case("spec_grid_num_huge", _SPEC_OK.replace('values = [3000.0, 3500.0]',
                                                      'grid = {start = 3000.0, stop = 3500.0, num = 2000000000}'),
               ["grid.num = 2000000000", "HEACTV_SWEEP_MAX_RUNS"]),
    _spec_case("spec_samples_huge", _SPEC_OK.replace('values = [3000.0, 3500.0]',
                                                     'distribution = "uniform"\nlow = 3000.0\nhigh = 3500.0')
               .replace('step = 0.01\n', 'step = 0.01\nsamples = 2000000000\nseed = 1\n'),
               ["makes 2000000000 runs", "HEACTV_SWEEP_MAX_RUNS"]),
    _spec_case("spec_samples_float", _SPEC_OK.replace('values = [3000.0, 3500.0]',
                                                      'distribution = "uniform"\nlow = 3000.0\nhigh = 3500.0')
               .replace('step = 0.01\n', 'step = 0.01\nsamples = 2e9\nseed = 1\n'),
               ["sweep.samples", "whole number"]),
    _spec_case("spec_step_not_dividing", _SPEC_OK.replace("stop_time = 0.05", "stop_time = 0.25")
               .replace("step = 0.01", "step = 0.1"), ["not a whole multiple of the step 0.1"]),
    _spec_case("spec_stop_shorter_than_step", _SPEC_OK.replace("stop_time = 0.05", "stop_time = 0.001"),
               ["shorter than one step"]),
    _spec_case("spec_integer_out_of_range", _SPEC_OK + '[fixed]\n"sensors.seed" = 3000000000\n',
               ["sensors.seed", "3000000000", "FMI Integer range"]),
    _spec_case("spec_boolean_word", _SPEC_OK + '[fixed]\n"terrain.patch1.enabled" = "yes"\n',
               ["terrain.patch1.enabled", "'yes' is not a Boolean"]),
    _spec_case("spec_stop_condition_unknown", _SPEC_OK.replace('stop_condition = "none"',
                                                               'stop_condition = "vehicle.nope >= 1"'),
               ["stop condition", "vehicle.nope"]),
    _spec_case("spec_not_text", None, ["invalid TOML"]),
]), *kind("FMU door: --replace and --isolate", [
    replace_case("door_missing_variable", dict(md=_rename_variable("F_lift", "F_lift_renamed")),
                 ["--replace plenum=", "no variable 'F_lift'"]),
    replace_case("door_wrong_type", dict(md=_retype_variable("F_lift")),
                 ["--replace plenum=", "'F_lift' is Integer", "connects a Real"]),
    replace_case("door_no_platform_binary", dict(drop=lambda n: n.startswith("binaries/linux64/")),
                 ["--replace plenum=", "component 'plenum'", "no binary for platform linux64"]),
    replace_case("door_broken_binary", dict(binary=b"this is not a shared library\n"),
                 ["component 'plenum'", "cannot load the FMU's binary"]),
    replace_case("door_broken_binary_isolated", dict(binary=b"this is not a shared library\n"),
                 ["component 'plenum'", "isolated", "cannot load the FMU's binary"], extra=("--isolate", "plenum")),
    replace_case("door_not_an_fmu", dict(drop=lambda n: True), ["--replace plenum=", "not an FMU"]),
]), *kind("faults: an FMU failing at instantiation", [
    replace_case("fault_constructor_raises", dict(script=_constructor_raises),
                 ["plenum", "fmi2Instantiate failed"], exit=1, prefix="heactv: simulation failed:",
                 check=_check_failed_constructor, child=True),
])]


def counts() -> dict[str, int]:
    """Cases per class (the table of docs/reliability.md)."""
    out: dict[str, int] = {}
    for c in CASES:
        out[c.kind] = out.get(c.kind, 0) + 1
    return out


def child_command(argv: list[str]) -> list[str]:
    """The command line of the ``heactv`` console script running ``argv`` in a child process."""
    return [sys.executable, "-c", _PYTHON, *argv]
