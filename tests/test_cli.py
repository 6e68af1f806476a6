"""The heactv command line: error handling (exit 2, one line), runs, failure, interrupt."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from heactv.system.cli import main
from heactv.system.engine.results import read_csv
from heactv.system.engine.ssp import export_ssp

from oscillator.fixtures import oscillator_system, test_fmus  # noqa: F401


@pytest.fixture
def ssp(test_fmus, tmp_path):
    return export_ssp(oscillator_system(test_fmus, stop=1.0, step=0.01), tmp_path / "osc.ssp")


def run_cli(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def _bad(capsys, args, *needles):
    code, out, err = run_cli(args, capsys)
    assert code == 2, (code, out, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err


def test_missing_file(capsys, tmp_path):
    _bad(capsys, ["run", tmp_path / "nope.ssp"], "nope.ssp")


def test_not_a_zip(capsys, tmp_path):
    p = tmp_path / "bad.ssp"
    p.write_text("x")
    _bad(capsys, ["run", p], "bad.ssp", "not a zip")


def test_invalid_ssd(capsys, tmp_path, ssp):
    import zipfile
    p = tmp_path / "inv.ssp"
    with zipfile.ZipFile(ssp) as zi, zipfile.ZipFile(p, "w") as zo:
        for n in zi.namelist():
            d = zi.read(n)
            zo.writestr(n, d.replace(b"<ssd:Elements>", b"<ssd:Elements><ssd:Bogus/>") if n.endswith(".ssd") else d)
    _bad(capsys, ["run", p], "inv.ssp", "SystemStructure.ssd", "schema")


def test_unknown_component_and_variable(capsys, ssp):
    _bad(capsys, ["run", ssp, "--set", "m9.k=1"], "m9")
    _bad(capsys, ["run", ssp, "--set", "m1.zz=1"], "zz")
    _bad(capsys, ["run", ssp, "--replace", "m9=/x.fmu"], "m9")


def test_non_numeric(capsys, ssp):
    _bad(capsys, ["run", ssp, "--set", "m1.k=abc"], "m1.k", "abc")


def test_bad_step_and_stop(capsys, ssp):
    _bad(capsys, ["run", ssp, "--step", "0"], "--step")
    _bad(capsys, ["run", ssp, "--step", "-1"], "--step")
    _bad(capsys, ["run", ssp, "--stop-time", "0"], "--stop-time")


def test_replace_incompatible(capsys, ssp, test_fmus):
    _bad(capsys, ["run", ssp, "--replace", f"m1={test_fmus['gain']}"], "m1", "'x'")
    _bad(capsys, ["run", ssp, "--replace", "m1=/nonexistent.fmu"], "nonexistent.fmu")


def test_inspect(capsys, ssp, test_fmus):
    code, out, _ = run_cli(["inspect", test_fmus["mass"]], capsys)
    assert code == 0 and "x_other" in out and "canGetAndSetFMUstate=True" in out and "[m]" in out
    code, out, _ = run_cli(["inspect", ssp], capsys)
    assert code == 0 and "m1.x -> m2.x_other" in out and "x0 = 1.0" in out


def test_run_ok(capsys, ssp, tmp_path):
    out = tmp_path / "r.csv"
    sj = tmp_path / "s.json"
    code, stdout, err = run_cli(["run", ssp, "--out", out, "--summary-json", sj, "--set", "m2.kc=0.8",
                                 "--step", "0.02"], capsys)
    assert code == 0, err
    data = read_csv(out)
    assert len(data["time"]) == 51
    s = json.loads(sj.read_text())
    assert s["status"] == "completed" and s["steps"] == 50


def test_run_failure_exit_1(capsys, ssp, tmp_path):
    out = tmp_path / "f.csv"
    code, stdout, err = run_cli(["run", ssp, "--out", out, "--summary-json", "-", "--quiet",
                                 "--set", "m1.fail_time=0.5", "--set", "m1.fail_mode=1"], capsys)
    assert code == 1
    s = json.loads(stdout)
    assert s["status"] == "failed" and "m1" in s["reason"]
    assert "Traceback" not in err
    assert len(read_csv(out)["time"]) == 51


def test_plot(capsys, ssp, tmp_path):
    out = tmp_path / "r.csv"
    assert run_cli(["run", ssp, "--out", out, "--quiet"], capsys)[0] == 0
    code, stdout, _ = run_cli(["plot", out, "--out", tmp_path / "plots"], capsys)
    assert code == 0 and (tmp_path / "plots" / "r_time.png").stat().st_size > 1000


def test_fmu_env(capsys):
    code, out, _ = run_cli(["fmu-env", "--json"], capsys)
    env = json.loads(out)
    assert code == 0 and "libpython" in env["LD_PRELOAD"] and env["PYTHONPATH"]


def test_sigint_interrupts_cleanly(test_fmus, tmp_path):
    ssp = export_ssp(oscillator_system(test_fmus, stop=2000.0, step=0.01), tmp_path / "long.ssp")
    out = tmp_path / "long.csv"
    sj = tmp_path / "s.json"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from heactv.system.cli import main; "
                             "sys.exit(main(sys.argv[1:]))", "run", str(ssp), "--out", str(out),
                             "--summary-json", str(sj), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.time() + 60
    while time.time() < deadline and (not out.exists() or out.stat().st_size < 2000):
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    s = json.loads(sj.read_text())
    assert s["status"] == "interrupted"
    data = read_csv(out)
    assert len(data["time"]) == s["steps"] + 1
