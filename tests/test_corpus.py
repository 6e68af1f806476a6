"""Every bad input of tests/corpus/cases.py gives its exit status (2 for bad input) and ONE line
naming the file/element/variable and the value, without a traceback, and leaves the files as
the case says: an exit-2 case leaves its folder byte for byte as it was (an earlier result at
each output of a run included: nothing half-written, nothing added, no temporary file)."""
from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

import pytest

from heactv.system.cli import main

from corpus.base import ENV, make_base
from corpus.cases import CASES, EARLIER, child_command, counts
#: the options of ``heactv run`` that name an output file: an earlier result is put there first
RUN_OUTPUTS = ("--out", "--summary-json")


@pytest.fixture(scope="session")
def corpus_base(tmp_path_factory):
    """The default system's exported .ssp (stored, not deflated: faster to re-read) and
    one of its FMUs (tests/corpus/base.py)."""
    base, _, fmu = make_base(tmp_path_factory.mktemp("inputs"))
    out = tmp_path_factory.mktemp("corpus")
    return base, fmu, out


def _snapshot(folder: Path) -> dict[str, str]:
    """Every file and folder under ``folder`` (hidden ones too) with its content's hash."""
    snap = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        snap[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return snap


def _earlier_results(argv: list[str], folder: Path) -> None:
    """An earlier result at each output file of a run (that must survive a refused run)."""
    if not argv or argv[0] != "run":
        return
    for i, a in enumerate(argv[:-1]):
        if a in RUN_OUTPUTS:
            p = Path(argv[i + 1])
            if p.parent == folder and not p.exists():
                p.write_text(EARLIER)


def test_corpus_size():
    assert len(CASES) >= 110
    assert len({c.name for c in CASES}) == len(CASES)
    assert all(c.kind for c in CASES)


def test_reliability_table_counts_the_corpus():
    """docs/reliability.md's table gives the number of cases of each class of the corpus."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "reliability.md").read_text()
    for kind, n in counts().items():
        assert f"| {kind} | {n} |" in doc, f"docs/reliability.md: row '| {kind} | {n} |' missing"


def test_base_is_valid(corpus_base, capsys):
    base, fmu, out = corpus_base
    assert main(["inspect", str(base)]) == 0
    assert main(["inspect", str(fmu)]) == 0
    capsys.readouterr()


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_case(case, corpus_base, capsys, monkeypatch):
    base, fmu, out = corpus_base
    d = out / case.name
    d.mkdir(exist_ok=True)
    monkeypatch.chdir(d)   # an output left to its default lands here, under the snapshot
    argv = case.make(base, fmu, d)
    _earlier_results(argv, d)
    before = _snapshot(d)
    if case.child:
        proc = subprocess.run(child_command(argv), capture_output=True, text=True, env=ENV, cwd=d, timeout=300)
        code, stdout, err = proc.returncode, proc.stdout, proc.stderr
    else:
        code = main(argv)
        stdout, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == case.exit, f"{case.name}: exit {code}\nstderr: {err}\nstdout: {stdout}"
    assert "Traceback" not in err, err
    if case.exit == 0:
        assert not lines, err
    else:
        assert len(lines) == 1, f"{case.name}: expected one line, got:\n{err}"
        assert lines[0].startswith(case.prefix), lines[0]
        for n in case.needles:
            assert n in lines[0], f"{case.name}: {n!r} not in message:\n{lines[0]}"
    after = _snapshot(d)
    temps = [k for k in after if ".heactv-tmp-" in k]
    assert not temps, f"{case.name}: temporary files left: {temps}"
    if case.exit == 2:
        assert after == before, (f"{case.name}: the refused command changed its folder: added "
                                 f"{sorted(set(after) - set(before))}, removed {sorted(set(before) - set(after))}, "
                                 f"changed {sorted(k for k in before if k in after and before[k] != after[k])}")
    if case.check is not None:
        case.check(d)


def test_debug_shows_traceback(corpus_base, capsys):
    base, fmu, out = corpus_base
    with pytest.raises(Exception, match="unknown component 'nocomp'"):
        main(["--debug", "run", str(base), "--set", "nocomp.x=1"])
