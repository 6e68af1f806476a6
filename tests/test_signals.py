"""SIGINT, SIGTERM and SIGHUP at any moment of a command (imports, instantiation, stepping,
writing, between the runs of a sweep): one line, exit 128 + N, status "interrupted", the rows
so far, every output whole; an FMU that installs its own handlers cannot switch ours off.

Each child is the ``heactv`` console script; the signal is sent once the child shows it reached
the phase (an import hook's marker file, rows in the CSV, the CSV committed, a sweep row), never
after a fixed delay.  The children of one test start together."""
from __future__ import annotations

import csv
import json
import os
import signal
import time
from pathlib import Path

import pytest

from heactv.system.cli import main

from corpus.base import ENV, data_lines, import_hook, make_base, spawn, wait_for
from corpus.cases import EARLIER, plenum_variant

pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    return make_base(tmp_path_factory.mktemp("inputs"))


def _finish(proc, timeout=120):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, [ln for ln in err.splitlines() if ln.strip()]


def _temps(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if ".heactv-tmp-" in p.name]


def _rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows and all(len(r) == len(rows[0]) for r in rows), "torn CSV"
    return rows


def test_signal_during_imports(inputs, tmp_path):
    """While the command's modules are imported (the parser's, before any input is read): one
    line, 128 + N, the earlier results untouched (SIGINT, SIGTERM, SIGHUP)."""
    base, _, _ = inputs
    procs = {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        d = tmp_path / sig.name
        d.mkdir()
        (d / "r.csv").write_text(EARLIER)
        marker = d / "importing"
        procs[sig] = (spawn(["run", base, "--out", d / "r.csv", "--summary-json", d / "s.json", "--quiet"],
                            prelude=import_hook("heactv.system.studies.compare", marker, wait_for_signal=False)),
                      d, marker)
    for sig, (proc, d, marker) in procs.items():
        wait_for(marker.exists, proc, what="the import")
        proc.send_signal(sig)
    for sig, (proc, d, _) in procs.items():
        code, _, lines = _finish(proc)
        assert code == 128 + sig, (sig, code, lines)
        assert lines == [f"heactv: interrupted ({sig.name})"], lines
        assert (d / "r.csv").read_text() == EARLIER and not (d / "s.json").exists() and not _temps(d)


def test_signal_while_the_cli_module_loads(inputs, tmp_path):
    """Before main() installs its handlers (while heactv.system.cli and its imports load), the
    console script's first module (heactv.system.entry) notes the signal: one line, 128 + N, no
    traceback, nothing written."""
    base, _, _ = inputs
    procs = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        d = tmp_path / sig.name
        d.mkdir()
        (d / "r.csv").write_text(EARLIER)
        marker = d / "loading"
        hook = f"""
import sys, time
class _Hook:
    hit = False
    def find_spec(self, name, path=None, target=None):
        if _Hook.hit or name != "heactv.system.engine.console":
            return None
        _Hook.hit = True
        assert "heactv.system.cli" in sys.modules and "heactv.system.entry" in sys.modules
        open({str(marker)!r}, "w").close()
        deadline = time.monotonic() + 60
        while not sys.modules["heactv.system.entry"]._EARLY and time.monotonic() < deadline:
            time.sleep(0.01)
        return None
sys.meta_path.insert(0, _Hook())
"""
        procs[sig] = (spawn(["run", base, "--out", d / "r.csv", "--quiet"], prelude=hook), d, marker)
    for sig, (proc, d, marker) in procs.items():
        wait_for(marker.exists, proc, what="the CLI's import")
        proc.send_signal(sig)
    for sig, (proc, d, _) in procs.items():
        code, _, lines = _finish(proc)
        assert code == 128 + sig, (sig, code, lines)
        assert lines == [f"heactv: interrupted ({sig.name})"], lines
        assert (d / "r.csv").read_text() == EARLIER and not _temps(d)


def test_signals_at_instantiation_stepping_and_writing(inputs, tmp_path):
    """Three children at once: SIGINT while an FMU is being instantiated (the run stops at its
    first communication point: one row, status "interrupted"); SIGHUP while stepping with an
    FMU that set SIGINT/SIGTERM/SIGHUP to "ignore" when it was instantiated; SIGTERM while the
    summary is being written (to a pipe that is opened for reading only after the signal): the
    files are finished first, exit 143."""
    base, long, fmu = inputs
    # 1. instantiation
    d1 = tmp_path / "instantiate"
    d1.mkdir()
    marker = d1 / "instantiating"
    p1 = spawn(["run", long, "--stop-time", "1000", "--out", d1 / "r.csv", "--summary-json", d1 / "s.json",
                "--quiet"], prelude=import_hook("plenum_fmu_", marker, wait_for_signal=True))
    # 2. stepping, the FMU ignoring signals
    d2 = tmp_path / "stepping"
    d2.mkdir()
    proof = d2 / "handlers_installed"
    ignoring = plenum_variant(fmu, d2 / "ignoring.fmu", script=lambda t: t + (
        "\n\nimport os as _os, signal as _signal\n"
        "for _s in (_signal.SIGINT, _signal.SIGTERM, _signal.SIGHUP):\n"
        "    _signal.signal(_s, _signal.SIG_IGN)\n"
        "open(_os.environ['HEACTV_TEST_PROOF'], 'w').close()\n"))
    p2 = spawn(["run", long, "--stop-time", "1000", "--replace", f"plenum={ignoring}", "--out", d2 / "r.csv",
                "--summary-json", d2 / "s.json", "--quiet"], env=dict(ENV, HEACTV_TEST_PROOF=str(proof)))
    # 3. writing: the summary goes to a pipe
    d3 = tmp_path / "writing"
    d3.mkdir()
    fifo = d3 / "summary.fifo"
    os.mkfifo(fifo)
    p3 = spawn(["run", base, "--stop-time", "0.05", "--out", d3 / "r.csv", "--summary-json", fifo, "--quiet"])

    wait_for(marker.exists, p1, what="the plenum FMU's instantiation")
    p1.send_signal(signal.SIGINT)
    wait_for(lambda: data_lines(d2 / "r.csv") >= 20, p2, what="20 steps")
    assert proof.exists(), "the FMU did not install its handlers"
    p2.send_signal(signal.SIGHUP)
    wait_for(lambda: (d3 / "r.csv").exists() and not _temps(d3), p3, what="the CSV committed")
    p3.send_signal(signal.SIGTERM)
    fd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
    chunks = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                b = os.read(fd, 65536)
            except BlockingIOError:
                b = None
            if b:
                chunks.append(b)
            elif b == b"" and p3.poll() is not None:
                break
            else:
                time.sleep(0.01)
    finally:
        os.close(fd)

    code, _, lines = _finish(p1)
    assert code == 130 and len(lines) == 1 and lines[0].startswith("heactv: interrupted (SIGINT) at t=0 s"), lines
    s = json.loads((d1 / "s.json").read_text())
    assert s["status"] == "interrupted" and s["steps"] == 0
    assert len(_rows(d1 / "r.csv")) == 2 and not _temps(d1)   # the header and the row at t = 0

    code, _, lines = _finish(p2)
    assert code == 129 and len(lines) == 1 and lines[0].startswith("heactv: interrupted (SIGHUP)"), lines
    s = json.loads((d2 / "s.json").read_text())
    rows = _rows(d2 / "r.csv")
    assert s["status"] == "interrupted" and len(rows) - 1 == s["steps"] + 1 >= 21 and not _temps(d2)

    code, _, lines = _finish(p3)
    assert code == 143 and lines == [f"heactv: interrupted (SIGTERM) after the run; its results are complete in "
                                     f"{d3 / 'r.csv'}"], lines
    s = json.loads(b"".join(chunks))
    assert s["status"] == "completed" and len(_rows(d3 / "r.csv")) - 1 == s["steps"] + 1 == 6


def _spec(path: Path, system: Path, n: int, stop: float) -> Path:
    values = ", ".join(f"{3000.0 + 100 * i!r}" for i in range(n))
    path.write_text(f'[sweep]\nsystem = "{system}"\nstop_time = {stop!r}\nstep = 0.01\nstop_condition = "none"\n'
                    f'[parameters."vehicle.W"]\nvalues = [{values}]\n[outputs]\nsummary = ["distance_m"]\n'
                    f'columns = ["max:vehicle.z"]\n')
    return path


def test_handlers_are_back_right_after_an_fmu_sets_them(inputs, tmp_path):
    """The plenum FMU sets SIGINT/SIGTERM/SIGHUP to "ignore" when it is instantiated; the master's
    hook after each instantiation puts ours back, so SIGINT while a later FMU (the controller)
    is being instantiated still interrupts the run at its first communication point."""
    base, long, fmu = inputs
    d = tmp_path / "later"
    d.mkdir()
    ignoring = plenum_variant(fmu, d / "ignoring.fmu", script=lambda t: t + (
        "\n\nimport signal as _signal\n"
        "for _s in (_signal.SIGINT, _signal.SIGTERM, _signal.SIGHUP):\n"
        "    _signal.signal(_s, _signal.SIG_IGN)\n"))
    marker = d / "instantiating"
    proc = spawn(["run", long, "--stop-time", "1000", "--replace", f"plenum={ignoring}", "--out", d / "r.csv",
                  "--summary-json", d / "s.json", "--quiet"],
                 prelude=import_hook("controller_fmu_", marker, wait_for_signal=True))
    wait_for(marker.exists, proc, what="the controller FMU's instantiation")
    proc.send_signal(signal.SIGINT)
    code, _, lines = _finish(proc)
    assert code == 130, (code, lines)
    assert len(lines) == 1 and lines[0].startswith("heactv: interrupted (SIGINT) at t=0"), lines
    assert json.loads((d / "s.json").read_text())["status"] == "interrupted"
    assert data_lines(d / "r.csv") == 1


def test_sweeps_keep_finished_runs_and_resume(inputs, tmp_path):
    """SIGINT to an in-process sweep, SIGINT to the process group of a sweep with two dask
    workers (a terminal's Ctrl-C), SIGKILL: each keeps every finished run (whole rows, nothing
    of the interrupted one); ``--resume`` makes only the missing runs."""
    _, long, _ = inputs
    spec = _spec(tmp_path / "s.toml", long, 6, 0.5)
    runs = {"serial": (["--workers", "0"], signal.SIGINT, False), "workers": (["--workers", "2"], signal.SIGINT, True),
            "killed": (["--workers", "0"], signal.SIGKILL, False)}
    procs = {k: spawn(["sweep", spec, "--out", tmp_path / k, "--quiet", *a], new_session=g)
             for k, (a, _, g) in runs.items()}
    waiting = dict(runs)
    deadline = time.monotonic() + 240
    while waiting:   # each signalled as soon as its first run is in its table
        for k, (_, sig, group) in list(waiting.items()):
            if data_lines(tmp_path / k / "sweep.csv") >= 1:
                if group:
                    os.killpg(procs[k].pid, sig)
                else:
                    procs[k].send_signal(sig)
                del waiting[k]
            elif procs[k].poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"{k}: no run finished: {procs[k].communicate()}")
        time.sleep(0.01)
    kept = {}
    for k, (_, sig, _) in runs.items():
        code, _, lines = _finish(procs[k], timeout=240)
        rows = _rows(tmp_path / k / "sweep.csv")
        assert 2 <= len(rows) <= 6, (k, rows)   # 1 to 5 finished runs: the signal came while running
        assert all(r[rows[0].index("status")] == "completed" for r in rows[1:]), rows
        if sig == signal.SIGKILL:
            assert code == -signal.SIGKILL
        else:
            assert code == 130, (k, code, lines)
            assert len(lines) == 1 and lines[0].startswith("heactv: interrupted (SIGINT) after"), (k, lines)
            assert "--resume" in lines[0] and not _temps(tmp_path / k)
        kept[k] = rows
    # resume the in-process one here, in this process, and compare with a whole sweep of the others
    assert main(["sweep", str(spec), "--resume", str(tmp_path / "serial"), "--workers", "0", "--quiet"]) == 0
    rows = _rows(tmp_path / "serial" / "sweep.csv")
    assert [r[0] for r in rows[1:]] == [str(i) for i in range(6)]
    before = {r[0]: r for r in kept["serial"][1:]}
    for r in rows[1:]:
        if r[0] in before:
            assert r == before[r[0]], "a finished run was made again"
    assert (tmp_path / "serial" / "sweep.parquet").is_file() and (tmp_path / "serial" / "sweep.png").is_file()
    # every run's values agree between the sweeps, whichever process made them
    col = rows[0].index("distance_m")
    for k in ("workers", "killed"):
        for r in kept[k][1:]:
            assert r[col] == rows[1 + int(r[0])][col], (k, r)
