"""Outputs: written under a temporary name and renamed into place (heactv.system.engine.results),
nothing torn by a failure or by two writers, every output where the command line says and only
there, memory bounded by what a run records, warnings printed once."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import zipfile
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

from heactv.system.cli import main
from heactv.system.engine import results as R
from heactv.system.engine.run import run
from heactv.system.engine.ssp import read_ssp

from corpus.base import make_base, spawn


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    return make_base(tmp_path_factory.mktemp("inputs"))


def _temps(folder: Path) -> list[str]:
    return sorted(p.name for p in Path(folder).rglob("*") if ".heactv-tmp-" in p.name)


# ----------------------------------------------------------------------------------------
# the helpers
# ----------------------------------------------------------------------------------------
def test_atomic_write_and_path(tmp_path):
    p = tmp_path / "a.json"
    p.write_text("earlier")
    with pytest.raises(RuntimeError):
        with R.atomic_write(p) as f:
            f.write("half")
            raise RuntimeError("fails while writing")
    assert p.read_text() == "earlier" and not _temps(tmp_path)
    with R.atomic_write(p) as f:
        f.write("new")
        assert p.read_text() == "earlier"   # nothing visible before the block ends
    assert p.read_text() == "new" and not _temps(tmp_path)
    with R.atomic_path(tmp_path / "sub" / "fig.png") as tmp:
        assert tmp.suffix == ".png" and tmp.parent == tmp_path / "sub" and tmp.name.startswith(".fig.png")
        tmp.write_bytes(b"png")
    assert (tmp_path / "sub" / "fig.png").read_bytes() == b"png"
    with R.atomic_write(os.devnull) as f:   # a device is written directly, never replaced
        f.write("x")
    assert Path(os.devnull).is_char_device()


def test_staged_folder(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("earlier")
    with R.staged_folder(out) as stage:
        (stage / "a.png").write_text("a")
        (stage / "sub").mkdir()
        (stage / "sub" / "b.csv").write_text("b")
        assert not (out / "a.png").exists()
    assert (out / "a.png").read_text() == "a" and (out / "sub" / "b.csv").read_text() == "b"
    assert (out / "keep.txt").read_text() == "earlier" and not _temps(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        with R.staged_folder(out, keep_on_error=lambda f: f.suffix == ".csv") as stage:
            (stage / "run.csv").write_text("rows")
            (stage / "report.json").write_text("{")
            raise KeyboardInterrupt
    assert (out / "run.csv").read_text() == "rows" and not (out / "report.json").exists() and not _temps(tmp_path)


def test_stale_temporary_files_of_dead_processes_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    with R.atomic_path(tmp_path / "x") as tmp:
        host = re.match(r"^\..*\.heactv-tmp-([0-9a-f]{6})-", tmp.name).group(1)
        tmp.write_text("x")
    names = {"dead": f".r.csv.heactv-tmp-{host}-{dead}-0123abcd.csv",
             "alive": f".r.csv.heactv-tmp-{host}-{os.getppid()}-0123abcd.csv",
             "other_host": f".r.csv.heactv-tmp-{'0' * 6 if host != '0' * 6 else '1' * 6}-{dead}-0123abcd.csv"}
    for n in names.values():
        (tmp_path / n).write_text("partial")
    with R.atomic_write(tmp_path / "r.csv") as f:
        f.write("x")
    left = set(p.name for p in tmp_path.iterdir())
    assert names["dead"] not in left and names["alive"] in left and names["other_host"] in left


def test_streamed_csv_publishes_rows_and_keeps_an_earlier_file_until_its_first_row(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("earlier\n")
    w = R.CsvObserver(p, ["a"])
    assert p.read_text() == "earlier\n"          # no row yet: the earlier result stays
    w.close()
    assert p.read_text() == "earlier\n" and not _temps(tmp_path)   # closed without a row
    w = R.CsvObserver(p, ["a"])
    w.write(0.0, [1.0])
    assert p.read_text() == "time,a\n0.0,1.0\n"  # readable from the first row (SIGKILL keeps it)
    w.write(0.1, [2.0])
    w.close()
    assert p.read_text() == "time,a\n0.0,1.0\n0.1,2.0\n" and not _temps(tmp_path)


def test_two_writers_of_one_path_leave_a_whole_file_of_one(tmp_path):
    p = tmp_path / "r.csv"
    a, b = R.CsvObserver(p, ["a"]), R.CsvObserver(p, ["b"])
    a.write(0.0, [1.0])
    b.write(0.0, [2.0])
    a.write(0.1, [1.5])
    a.close()
    assert p.read_text() == "time,a\n0.0,1.0\n0.1,1.5\n"
    b.write(0.1, [2.5])
    b.close()
    assert p.read_text() == "time,b\n0.0,2.0\n0.1,2.5\n" and not _temps(tmp_path)


def test_two_runs_writing_one_out(inputs, tmp_path):
    """Two ``heactv run`` at once with the same --out: a whole result of one of them."""
    base, _, _ = inputs
    out = tmp_path / "r.csv"
    procs = [spawn(["run", base, "--stop-time", t, "--out", out, "--quiet"]) for t in ("0.05", "0.1")]
    for p in procs:
        p.communicate(timeout=120)
        assert p.returncode == 0
    data = R.read_csv(out)
    assert len(data["time"]) in (6, 11)
    np.testing.assert_allclose(data["time"], 0.01 * np.arange(len(data["time"])), atol=1e-12)
    assert not _temps(tmp_path)


# ----------------------------------------------------------------------------------------
# memory
# ----------------------------------------------------------------------------------------
def test_memory_keeps_only_what_the_summary_needs(inputs):
    """The CLI keeps in memory only the columns the summary reads, and the summary is the same
    as from every column."""
    from heactv.system import cli
    from heactv.system.vehicle.summary import summarize
    base, _, _ = inputs
    system = read_ssp(base)
    full = run(system.copy(), system.experiment.replace(stop_time=0.05))
    cols = cli.summary_columns()
    # a small part of the ~110 columns (14 with issue 16's energy split)
    assert {"time", "vehicle.x", "electrical.soc"} <= cols and len(cols) <= len(full.columns) / 5
    small = run(system.copy(), system.experiment.replace(stop_time=0.05), memory_columns=sorted(cols))
    assert set(small.kept_columns()) == cols & set(small.columns)
    assert len(small.columns) > 3 * len(small.kept_columns())
    a = summarize({c: full.column(c) for c in full.kept_columns()}, full.status, full.steps)
    b = summarize({c: small.column(c) for c in small.kept_columns()}, small.status, small.steps)
    assert a == b
    m = small.memory
    assert m.nbytes == 8 * len(m) * len(m.kept)   # 8 bytes a value
    with pytest.raises(KeyError, match="not kept in memory"):
        small.column("vehicle.a_x")


def test_memory_observer_values():
    m = R.MemoryObserver(["a", "b", "c"], keep=["c", "a"])
    m.write(0.0, [1, 2.5, True])
    m.write(0.1, [3, 4.5, False])
    assert m.kept == ["time", "a", "c"] and len(m) == 2
    np.testing.assert_array_equal(m.column("a"), [1.0, 3.0])
    np.testing.assert_array_equal(m.column("c"), [1.0, 0.0])
    m.write(0.2, [5, 6.0, "text"])   # not a number: kept as it is from here on
    assert m.rows[-1] == [5, "text"] and len(m) == 3
    np.testing.assert_array_equal(m.column("time"), [0.0, 0.1, 0.2])


# ----------------------------------------------------------------------------------------
# the commands' outputs
# ----------------------------------------------------------------------------------------
def test_warnings_printed_once(inputs, tmp_path, capsys):
    base, _, _ = inputs
    p = tmp_path / "loose.ssp"
    with zipfile.ZipFile(base) as zi, zipfile.ZipFile(p, "w") as zo:
        for n in zi.namelist():
            d = zi.read(n)
            if n == "SystemStructure.ssd":
                d = re.sub(rb'<ssd:Connection startElement="vehicle" startConnector="x" endElement="terrain" '
                           rb'endConnector="x"/>', b"", d, count=1)
            zo.writestr(n, d)
    assert main(["run", str(p), "--stop-time", "0.02", "--out", str(tmp_path / "r.csv"), "--quiet"]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "terrain.x is not connected" in ln]
    assert len(lines) == 1 and lines[0].startswith("heactv: warning: input terrain.x"), err


def test_compare_writes_in_its_folder(inputs, tmp_path, capsys):
    base, _, fmu = inputs
    out = tmp_path / "cmp"
    code = main(["compare", str(base), "--replace", f"plenum={fmu}", "--stop-time", "0.05", "--out", str(out)])
    stdout, err = capsys.readouterr()
    assert code == 0, err
    names = sorted(p.name for p in out.iterdir())
    assert {"baseline.csv", "swapped.csv", "compare.json"} <= set(names) and any(n.endswith(".png") for n in names)
    assert ".heactv-tmp-" not in stdout + err and not _temps(tmp_path)
    assert str(out / "compare.json") in stdout


def test_plot_and_export_in_place(inputs, tmp_path, capsys):
    base, _, _ = inputs
    assert main(["run", str(base), "--stop-time", "0.05", "--out", str(tmp_path / "r.csv"), "--quiet"]) == 0
    assert main(["plot", str(tmp_path / "r.csv"), "--out", str(tmp_path / "plots")]) == 0
    assert (tmp_path / "plots" / "r_time.png").stat().st_size > 1000
    (tmp_path / "x.ssp").write_text("earlier")
    assert main(["export-ssp", str(base), "--out", str(tmp_path / "x.ssp"), "--osp"]) == 0
    assert zipfile.is_zipfile(tmp_path / "x.ssp") and (tmp_path / "OspSystemStructure.xml").is_file()
    osp = (tmp_path / "OspSystemStructure.xml").read_text()
    assert 'source="' in osp and ".heactv-tmp-" not in osp
    capsys.readouterr()
    assert not _temps(tmp_path)


def _stub_validation(monkeypatch):
    from heactv.system.studies import validation as V

    def figures(sl, ds, dsar, st, out, suffix=""):
        Path(out).mkdir(parents=True, exist_ok=True)
        paths = []
        for n in ("a", "b"):
            p = Path(out) / f"{n}{suffix}.png"
            p.write_bytes(b"png")
            paths.append(p)
        return paths

    def render_doc(res, figs, doc):
        return "".join(f"![]({f.relative_to(doc.parent) if f.is_relative_to(doc.parent) else f})\n" for f in figs)

    monkeypatch.setattr(V, "validate", lambda **kw: {"slip_sweep": 0, "delta_sweep": 0, "delta_sweep_sarawak": 0,
                                                     "steady": 0, "claims": [],
                                                     "counts": {"reproduced": 0, "trend only": 0,
                                                                "not reproducible": 0}})
    monkeypatch.setattr(V, "figures", figures)
    monkeypatch.setattr(V, "render_doc", render_doc)
    monkeypatch.setattr(V, "json_payload", lambda res: {"claims": []})
    return V


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


def test_validate_writes_only_where_told(tmp_path, monkeypatch, capsys):
    V = _stub_validation(monkeypatch)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "validation.md").write_text("the checkout's page")

    def validate(**kw):
        a = Namespace(out=None, json=None, doc=None, fast=False, build_dir=None)
        a.__dict__.update(kw)
        assert V.cmd_validate(a) == 0

    validate(out="figs", json="v.json")   # only there: the checkout's page untouched
    assert _files(tmp_path) == {"docs/validation.md", "figs/a.png", "figs/b.png", "v.json"}
    assert (tmp_path / "docs" / "validation.md").read_text() == "the checkout's page"
    validate(json="only.json", fast=True)
    assert _files(tmp_path) == {"docs/validation.md", "figs/a.png", "figs/b.png", "v.json", "only.json"}
    validate(out="docs/validation", json="docs/validation/validation.json")   # the documented command
    assert (tmp_path / "docs" / "validation.md").read_text() == "![](validation/a.png)\n![](validation/b.png)\n"
    validate(out="f2", doc="pages/v.md")
    assert (tmp_path / "pages" / "v.md").read_text().count("f2/a.png") == 1
    capsys.readouterr()
    assert not _temps(tmp_path)


def test_accuracy_writes_only_where_told(tmp_path, monkeypatch, capsys):
    from heactv.system.studies import accuracy as A

    def plot(res, out):
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "errors.png").write_bytes(b"png")
        return Path(out) / "errors.png"

    def write_doc(res, path, fig):   # keeps what the page held (its adaptive-study section)
        old = path.read_text() if path.exists() else ""
        path.write_text(old + f"![]({fig.name})\n")

    monkeypatch.setattr(A, "study", lambda **kw: {"orders": {}, "x": 1})
    monkeypatch.setattr(A, "plot", plot)
    monkeypatch.setattr(A, "write_doc", write_doc)
    monkeypatch.setattr(A, "table", lambda res: "")
    monkeypatch.setattr(A, "ALGORITHMS", ())
    monkeypatch.chdir(tmp_path)
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "accuracy.md").write_text("adaptive section\n")

    def accuracy(**kw):
        a = Namespace(out=None, json=None, doc=None, fast=False, build_dir=None)
        a.__dict__.update(kw)
        assert A.cmd_accuracy(a) == 0

    accuracy(out="figs", json="a.json")
    assert _files(tmp_path) == {"docs/accuracy.md", "figs/errors.png", "a.json"}
    assert (tmp_path / "docs" / "accuracy.md").read_text() == "adaptive section\n"
    accuracy()   # no output option: the defaults, the page's own section kept
    assert (tmp_path / "docs" / "accuracy.md").read_text() == "adaptive section\n![](errors.png)\n"
    assert (tmp_path / "docs" / "accuracy" / "errors.png").is_file()
    capsys.readouterr()
    assert not _temps(tmp_path)
