"""Every bad input of tests/corpus/cases.py gives exit status 2 and ONE line naming the
file/element/variable and the value, without a traceback."""
from __future__ import annotations

import zipfile

import pytest

from heactv.system.cli import main
from heactv.system.vehicle.scenario import default_system
from heactv.system.engine.ssp import export_ssp

from corpus.cases import CASES


@pytest.fixture(scope="session")
def corpus_base(tmp_path_factory):
    """The default system's exported .ssp (stored, not deflated: faster to re-read) and
    one of its FMUs."""
    out = tmp_path_factory.mktemp("corpus")
    deflated = export_ssp(default_system(), out / "default_deflated.ssp")
    base = out / "default.ssp"
    with zipfile.ZipFile(deflated) as zi, zipfile.ZipFile(base, "w", zipfile.ZIP_STORED) as zo:
        for n in zi.namelist():
            zo.writestr(n, zi.read(n))
    fmu = out / "plenum.fmu"
    fmu.write_bytes(zipfile.ZipFile(base).read("resources/plenum.fmu"))
    return base, fmu, out


def test_corpus_size():
    assert len(CASES) >= 40


def test_base_is_valid(corpus_base, capsys):
    base, fmu, out = corpus_base
    assert main(["inspect", str(base)]) == 0
    assert main(["inspect", str(fmu)]) == 0
    capsys.readouterr()


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_case(case, corpus_base, capsys):
    base, fmu, out = corpus_base
    d = out / case.name
    d.mkdir(exist_ok=True)
    argv = case.make(base, fmu, d)
    code = main(argv)
    stdout, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == case.exit, f"{case.name}: exit {code}\nstderr: {err}\nstdout: {stdout}"
    assert "Traceback" not in err, err
    assert len(lines) == 1, f"{case.name}: expected one line, got:\n{err}"
    assert lines[0].startswith("heactv: error:"), lines[0]
    for n in case.needles:
        assert n in lines[0], f"{case.name}: {n!r} not in message:\n{lines[0]}"


def test_debug_shows_traceback(corpus_base, capsys):
    base, fmu, out = corpus_base
    with pytest.raises(Exception, match="unknown component 'nocomp'"):
        main(["--debug", "run", str(base), "--set", "nocomp.x=1"])
