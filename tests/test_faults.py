"""Faulty FMUs during a run, signals and SIGKILL: clean stop, every instance freed,
exit status, a valid results CSV holding every completed step, summary status.

Runs go through the CLI in child processes (several at once), so exit statuses and
crashes are observed as a user sees them."""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from heactv.system.engine.description import Experiment, System
from heactv.system.engine.ssp import export_ssp

from faulty.build import build_faulty_fmus

CLI = "import sys; from heactv.system.cli import main; sys.exit(main(sys.argv[1:]))"
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return build_faulty_fmus(tmp_path_factory.mktemp("faulty_fmus"))


def _system(fmu, stop, step=0.1) -> System:
    s = System("faulty", experiment=Experiment(stop_time=stop, step=step))
    s.add("f1", fmu)
    s.add("f2", fmu)
    s.connect("f1.y", "f2.u")
    s.connect("f2.y", "f1.u")
    return s


def _popen(args, tmp, name):
    out, sj = tmp / f"{name}.csv", tmp / f"{name}.json"
    proc = subprocess.Popen([sys.executable, "-c", CLI, "run", *map(str, args), "--out", str(out),
                             "--summary-json", str(sj), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    return proc, out, sj


def _parse_csv(path: Path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    assert header[0] == "time" and all(len(r) == len(header) for r in body), rows[-3:]
    return header, np.array(body, dtype=float).reshape(len(body), len(header))


MODES = {  # fail_mode: substrings of the reason
    1: ["FMU 'f1'", "t=0.5", "Discard", "planned discard"],
    2: ["FMU 'f1'", "t=0.5", "returned Error", "planned error"],
    3: ["FMU 'f1'", "t=0.5", "returned Fatal", "RuntimeError", "planned bug"],
    4: ["FMU 'f1'", "t=0.5", "Discard", "output y is non-finite"],
    5: ["FMU 'f1'", "t=0.5", "Discard", "output y is non-finite"],
}


def test_faulty_fmus(fmus, tmp_path):
    ssp = export_ssp(_system(fmus["faulty"], stop=2.0), tmp_path / "faulty.ssp")
    procs = {m: _popen([ssp, "--set", "f1.fail_time=0.5", "--set", f"f1.fail_mode={m}"], tmp_path, f"m{m}")
             for m in MODES}
    for m, (proc, out, sj) in procs.items():
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 1, (m, proc.returncode, err)
        assert "Traceback" not in err, err
        s = json.loads(sj.read_text())
        assert s["status"] == "failed", s
        for needle in MODES[m]:
            assert needle in s["reason"], (m, needle, s["reason"])
        assert err.startswith("heactv: simulation failed: FMU 'f1'"), err
        header, data = _parse_csv(out)
        np.testing.assert_array_equal(data[:, 0], 0.0 + np.arange(6) * 0.1, err_msg=f"mode {m}")
        assert header == ["time", "f1.y", "f2.y"]


def test_missing_python_dependency(fmus, tmp_path):
    s = _system(fmus["faulty"], stop=1.0)
    s.components["f2"].fmu = fmus["nodeps"]
    ssp = export_ssp(s, tmp_path / "nodeps.ssp")
    proc, out, sj = _popen([ssp], tmp_path, "nodeps")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode in (1, 2), (proc.returncode, err)
    assert "Traceback" not in err
    assert "nodeps.fmu" in err and "heactv_missing_dependency_xyz" in err, err


def _long_run(fmus, tmp_path, name):
    ssp = export_ssp(_system(fmus["faulty"], stop=20000.0, step=0.01), tmp_path / f"{name}.ssp")
    proc, out, sj = _popen([ssp], tmp_path, name)
    deadline = time.time() + 60
    while time.time() < deadline and (not out.exists() or out.stat().st_size < 5000):
        time.sleep(0.05)
    assert out.exists() and out.stat().st_size >= 5000
    return proc, out, sj


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_interrupts(fmus, tmp_path, sig, code):
    proc, out, sj = _long_run(fmus, tmp_path, f"sig{sig}")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert "Traceback" not in err
    s = json.loads(sj.read_text())
    assert s["status"] == "interrupted"
    _, data = _parse_csv(out)
    assert len(data) == s["steps"] + 1
    np.testing.assert_array_equal(data[:, 0], 0.0 + np.arange(len(data)) * 0.01, err_msg="times")
    assert np.all(np.diff(data[:, 0]) > 0)


def test_sigkill_leaves_readable_csv(fmus, tmp_path):
    proc, out, sj = _long_run(fmus, tmp_path, "kill")
    time.sleep(0.3)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    header, data = _parse_csv(out)  # whole rows only: each row is flushed as one write
    assert header == ["time", "f1.y", "f2.y"] and len(data) > 10
    assert np.all(np.isfinite(data))
