"""SSP 1.0 reading (with validation) and writing."""
from __future__ import annotations

import zipfile

import numpy as np
import pytest
from lxml import etree

from heactv.system.engine.errors import SystemDescriptionError
from heactv.system.engine.master import simulate
from heactv.system.engine.ssp import NS, SSD_NAME, export_ssp, read_ssp

from oscillator.fixtures import oscillator_system, test_fmus  # noqa: F401


@pytest.fixture
def ssp(test_fmus, tmp_path):
    s = oscillator_system(test_fmus, stop=1.0, step=0.01)
    s.experiment.stop_condition = "m1.x <= 0.5"
    return export_ssp(s, tmp_path / "osc.ssp")


def _rewrite(src, dst, edit):
    """Copy an .ssp with the SSD (or another member) edited by ``edit(name, bytes) -> bytes``."""
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w") as zo:
        for n in zi.namelist():
            data = edit(n, zi.read(n))
            if data is not None:
                zo.writestr(n, data)
    return dst


def test_roundtrip(ssp, test_fmus):
    s = read_ssp(ssp)
    assert list(s.components) == ["m1", "m2"]
    assert s.components["m1"].parameters == {"m": 1.0, "k": 1.0, "kc": 0.8, "x0": 1.0}
    assert [str(c) for c in s.connections] == ["m1.x -> m2.x_other", "m2.x -> m1.x_other"]
    assert (s.experiment.start_time, s.experiment.stop_time, s.experiment.step) == (0.0, 1.0, 0.01)
    assert s.experiment.stop_condition == "m1.x <= 0.5"
    a = simulate(s, step=0.01)
    b = simulate(oscillator_system(test_fmus, stop=1.0), step=0.01)
    assert np.array_equal(a.column("m2.x"), b.column("m2.x"))


def test_dialect(ssp):
    with zipfile.ZipFile(ssp) as z:
        names = z.namelist()
        root = etree.fromstring(z.read(SSD_NAME))
    assert "resources/mass.fmu" in names and "resources/m1.ssv" in names
    assert root.get("version") == "1.0" and root.prefix == "ssd"
    comp = root.find(f".//{{{NS['ssd']}}}Component[@name='m1']")
    kinds = {c.get("name"): c.get("kind") for c in comp.iter(f"{{{NS['ssd']}}}Connector")}
    assert kinds["x"] == "output" and kinds["x_other"] == "input" and kinds["m"] == "parameter"
    assert comp.find(f"{{{NS['ssd']}}}ParameterBindings") is not None
    de = root.find(f"{{{NS['ssd']}}}DefaultExperiment")
    assert de.get("stopTime") == "1.0"


def test_unpacked_folder_and_inline(ssp, tmp_path, test_fmus):
    d = tmp_path / "unpacked"
    with zipfile.ZipFile(ssp) as z:
        z.extractall(d)
    assert list(read_ssp(d).components) == ["m1", "m2"]
    p = export_ssp(oscillator_system(test_fmus), tmp_path / "inline.ssp", inline_parameters=True)
    assert read_ssp(p).components["m2"].parameters["x0"] == -0.5


def test_not_a_zip(tmp_path):
    p = tmp_path / "bad.ssp"
    p.write_text("hello")
    with pytest.raises(SystemDescriptionError, match="not a zip"):
        read_ssp(p)


def test_truncated_after_a_stored_fmu(tmp_path):
    """An SSP cut off right after a member FMU stored uncompressed: the last zip directory in the
    file is the FMU's own, which lists no SystemStructure.ssd; the message says truncated."""
    import io
    inner = io.BytesIO()
    with zipfile.ZipFile(inner, "w") as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription/>")
    inner = inner.getvalue()
    p = tmp_path / "cut.ssp"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("resources/a.fmu", inner, compress_type=zipfile.ZIP_STORED)
        z.writestr(SSD_NAME, "<ssd:SystemStructureDescription/>")
    data = p.read_bytes()
    end = data.index(inner) + len(inner)
    p.write_bytes(data[:end])
    with pytest.raises(SystemDescriptionError, match=r"cut.ssp: not an SSP archive: the file is truncated "
                                                     r"or corrupt \(its last zip directory belongs to an "
                                                     r"archive starting at byte \d+"):
        read_ssp(p)


def test_missing_file(tmp_path):
    with pytest.raises(SystemDescriptionError, match="no such file"):
        read_ssp(tmp_path / "nope.ssp")


def test_zip_without_ssd(ssp, tmp_path):
    p = _rewrite(ssp, tmp_path / "x.ssp", lambda n, d: None if n == SSD_NAME else d)
    with pytest.raises(SystemDescriptionError, match="no SystemStructure.ssd"):
        read_ssp(p)


def test_malformed_xml(ssp, tmp_path):
    p = _rewrite(ssp, tmp_path / "x.ssp", lambda n, d: d[:-40] if n == SSD_NAME else d)
    with pytest.raises(SystemDescriptionError, match="malformed XML"):
        read_ssp(p)


def test_schema_failure_with_line(ssp, tmp_path):
    edit = lambda n, d: d.replace(b"<ssd:Elements>", b"<ssd:Elements><ssd:Bogus/>") if n == SSD_NAME else d  # noqa
    p = _rewrite(ssp, tmp_path / "x.ssp", edit)
    with pytest.raises(SystemDescriptionError, match=r"SystemStructure\.ssd:\d+: .*schema"):
        read_ssp(p)


def test_unknown_component_in_connection(ssp, tmp_path):
    edit = lambda n, d: d.replace(b'endElement="m2"', b'endElement="m9"') if n == SSD_NAME else d  # noqa
    with pytest.raises(SystemDescriptionError, match="unknown component 'm9'"):
        read_ssp(_rewrite(ssp, tmp_path / "x.ssp", edit))


def test_unknown_variable_in_connection(ssp, tmp_path):
    edit = lambda n, d: d.replace(b'endConnector="x_other"', b'endConnector="nope"', 1) if n == SSD_NAME else d  # noqa
    with pytest.raises(SystemDescriptionError, match="has no variable 'nope'"):
        read_ssp(_rewrite(ssp, tmp_path / "x.ssp", edit))


def test_zip_slip(ssp, tmp_path):
    edit = lambda n, d: d.replace(b'source="resources/mass.fmu"', b'source="../../mass.fmu"') if n == SSD_NAME else d  # noqa
    with pytest.raises(SystemDescriptionError, match="outside the SSP"):
        read_ssp(_rewrite(ssp, tmp_path / "x.ssp", edit))
    p = tmp_path / "slip.ssp"
    with zipfile.ZipFile(ssp) as zi, zipfile.ZipFile(p, "w") as zo:
        for n in zi.namelist():
            zo.writestr(n, zi.read(n))
        zo.writestr("../evil.txt", "x")
    with pytest.raises(SystemDescriptionError, match="outside the archive"):
        read_ssp(p)


def test_missing_fmu(ssp, tmp_path):
    p = _rewrite(ssp, tmp_path / "x.ssp", lambda n, d: None if n.endswith(".fmu") else d)
    with pytest.raises(SystemDescriptionError, match="not found"):
        read_ssp(p)


def test_duplicate_component(ssp, tmp_path):
    edit = lambda n, d: d.replace(b'name="m2"', b'name="m1"') if n == SSD_NAME else d  # noqa
    with pytest.raises(SystemDescriptionError, match="duplicate component name 'm1'"):
        read_ssp(_rewrite(ssp, tmp_path / "x.ssp", edit))


def test_ssv_wrong_type(ssp, tmp_path):
    edit = lambda n, d: d.replace(b'<ssv:Real value="1.0"/>', b'<ssv:Real value="heavy"/>', 1) \
        if n == "resources/m1.ssv" else d  # noqa
    with pytest.raises(SystemDescriptionError, match=r"osc\.ssp!resources/m1\.ssv:\d+: .*'heavy' is not a valid value"):
        (tmp_path / "b").mkdir()
        read_ssp(_rewrite(ssp, tmp_path / "b" / "osc.ssp", edit))
    edit = lambda n, d: d.replace(b'<ssv:Real value="1.0"/>', b'<ssv:Boolean value="true"/>', 1) \
        if n == "resources/m1.ssv" else d  # noqa
    with pytest.raises(SystemDescriptionError, match="parameter 'm' is Real in the FMU"):
        read_ssp(_rewrite(ssp, tmp_path / "y.ssp", edit))


def test_ssv_unknown_parameter(ssp, tmp_path):
    edit = lambda n, d: d.replace(b'name="kc"', b'name="kz"') if n == "resources/m1.ssv" else d  # noqa
    with pytest.raises(SystemDescriptionError, match="unknown parameter 'kz'"):
        read_ssp(_rewrite(ssp, tmp_path / "x.ssp", edit))


def test_osp_config(test_fmus, tmp_path):
    export_ssp(oscillator_system(test_fmus, step=0.01), tmp_path / "o.ssp", osp=True)
    root = etree.parse(str(tmp_path / "OspSystemStructure.xml")).getroot()
    assert len(root.findall(".//{*}Simulator")) == 2
    assert len(root.findall(".//{*}VariableConnection")) == 2
