"""Crash and hang isolation (heactv.system.engine.isolation, docs/isolation.md).

* an isolated run gives results bit-identical to the in-process run (every algorithm path:
  batched exchange, the lean after-step loop, Gauss-Seidel, loop iteration and the adaptive
  master, which roll back through fmi2Get/SetFMUstate in the child);
* an FMU that segfaults, exits, aborts or hangs in fmi2DoStep (tests/cfault, a C FMU) fails
  the run with a SimulationError naming the component, the time and the cause, status
  "failed", the CSV complete up to the last good step, no child process left, in bounded time;
* SIGINT/SIGTERM end a run whose isolated FMU is stuck (no timeout), the child ignoring a
  terminal's SIGINT; a child that cannot start is one FMUFileError line naming the component.
"""
from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np
import psutil
import pytest

from heactv.system.engine import isolation
from heactv.system.engine.description import Experiment, System
from heactv.system.engine.errors import FMUFileError, SimulationError
from heactv.system.engine.fmu import load_fmu
from heactv.system.engine.isolation import IsolatedInstance, isolated_call_us
from heactv.system.engine.run import RunOptions, run

from cfault.build import build_cfault_fmu, compiler
from oscillator.fixtures import oscillator_system, test_fmus  # noqa: F401

ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
MODES = {"segfault": 1, "exit": 2, "hang": 3, "abort": 4, "error": 5}


@pytest.fixture(scope="module")
def cfault(tmp_path_factory):
    if compiler() is None:
        pytest.skip("no C compiler (gcc/cc or $CC): the C fault-injection FMU tests/cfault cannot be built")
    return build_cfault_fmu(tmp_path_factory.mktemp("cfault"))


def _children(exclude: frozenset = frozenset()) -> list[psutil.Process]:
    """Isolation children of this process not in ``exclude``, and new zombies (unreaped)."""
    out = []
    for p in psutil.Process().children(recursive=True):
        if p.pid in exclude:
            continue
        try:
            if p.status() == psutil.STATUS_ZOMBIE or "heactv.system.engine.isolation" in " ".join(p.cmdline()):
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


@pytest.fixture(autouse=True)
def no_children_left():
    before = frozenset(p.pid for p in psutil.Process().children(recursive=True))
    yield
    left = _children(before)
    assert not left, f"isolation child processes left behind: {[(p.pid, p.status()) for p in left]}"
    assert not list(isolation._LIVE)


def _columns(res) -> np.ndarray:
    return np.array([res.column(c) for c in res.columns], dtype=float)


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float).reshape(len(rows) - 1, len(rows[0]))


def _fault_system(fmu, mode: int, fail_time: float = 0.5, stop: float = 2.0) -> System:
    """f1 (to be isolated) fails from its step at ``fail_time`` on; f2 stays in process."""
    s = System("cfault", experiment=Experiment(stop_time=stop, step=0.1))
    s.add("f1", fmu, dict(fail_mode=float(mode), fail_time=fail_time, x0=1.0))
    s.add("f2", fmu, dict(x0=-0.5))
    s.connect("f1.y", "f2.u")
    s.connect("f2.y", "f1.u")
    return s


# ----------------------------------------------------------------------------------------
# same numbers
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("algorithm,sampling,isolate", [
    ("jacobi", "consistent", ["m1"]),      # batched exchange plans
    ("jacobi", "after-step", "all"),       # the lean loop: raw fmi2DoStep/GetReal/SetReal
    ("gauss-seidel", "consistent", ["m2"]),  # one isolated, one in process
])
def test_isolated_run_is_bit_identical(test_fmus, algorithm, sampling, isolate):
    s = oscillator_system(test_fmus, stop=1.0, step=0.01)
    ex = s.experiment.replace(algorithm=algorithm, output_sampling=sampling)
    ref = run(s, ex, RunOptions())
    seen = set()

    def progress(t, start, stop):
        # called after each instantiation too (only the children made so far) and every step
        seen.update(p.pid for p in _children())

    iso = run(s, ex, RunOptions(isolate=isolate, step_timeout=30.0, progress=progress))
    assert len(seen) == (2 if isolate == "all" else 1), "the isolated FMUs must run in child processes"
    assert iso.status == ref.status == "completed" and iso.steps == ref.steps == 100
    assert iso.columns == ref.columns
    a, b = _columns(ref), _columns(iso)
    assert np.ptp(a[ref.columns.index("m1.x")]) > 0.5, "the oscillators must move"
    np.testing.assert_array_equal(b, a)
    assert iso.dosteps == ref.dosteps


def test_loop_iteration_rolls_back_through_the_proxy(test_fmus):
    # a loop through a dynamic FMU: m1.x_other -> m1.F_c (feedthrough) -> g1.u -> g1.y, so the
    # fixed point moves every step and each iteration restores both FMUs' states first
    s = System("mass_gain_loop", experiment=Experiment(stop_time=0.1, step=0.01, iterate_loops=True))
    s.add("m1", test_fmus["mass"], dict(m=1.0, k=1.0, kc=0.8, x0=1.0))
    s.add("g1", test_fmus["gain"], dict(k=0.5, b=0.1))
    s.connect("m1.F_c", "g1.u")
    s.connect("g1.y", "m1.x_other")
    ref = run(s)
    iso = run(s, isolate=["m1"])
    assert iso.status == ref.status == "completed" and iso.steps == 10
    assert iso.loop_iterations == ref.loop_iterations and iso.loop_iterations > 5 * iso.steps
    np.testing.assert_array_equal(_columns(iso), _columns(ref))
    # the loop's equation holds at the end: x_other = 0.5 F_c + 0.1 with F_c = -0.8 (x - x_other)
    f_c, y = iso.column("m1.F_c")[-1], iso.column("g1.y")[-1]
    assert y == pytest.approx(0.5 * f_c + 0.1, abs=1e-9)
    assert f_c == pytest.approx(-0.8 * (iso.column("m1.x")[-1] - y), abs=1e-9)


def test_adaptive_master_through_the_proxy(test_fmus):
    s = oscillator_system(test_fmus, stop=1.0, step=0.01)
    ex = s.experiment.replace(algorithm="adaptive", tolerance=1e-4)
    ref = run(s, ex)
    iso = run(s, ex, isolate=["m1"])
    assert iso.status == ref.status == "completed"
    assert iso.adaptive == ref.adaptive and iso.steps == ref.steps
    np.testing.assert_array_equal(_columns(iso), _columns(ref))


def test_invalid_parameter_is_reported_as_in_process(test_fmus):
    from heactv.system.engine.errors import ParameterValueError
    s = oscillator_system(test_fmus, stop=0.1, step=0.01)
    s.components["m1"].parameters["m"] = -2.0
    errors = []
    for isolate in (None, ["m1"]):
        with pytest.raises(ParameterValueError) as ei:
            run(s, isolate=isolate)
        errors.append(str(ei.value))
    assert errors[1] == errors[0], errors
    assert errors[0] == "component 'm1' (mass.fmu): parameter MassParams.m = -2.0 is invalid; valid range: (0, inf) kg"


def test_state_serialization_through_the_proxy(cfault):
    inst = IsolatedInstance(load_fmu(cfault), "c", timeout=10.0)
    try:
        inst.set("x0", 2.0)
        inst.setup_experiment(0.0)
        inst.enter_initialization_mode()
        inst.exit_initialization_mode()
        inst.set("u", 1.0)
        assert inst.do_step(0.0, 0.25) == 0
        s = inst.get_state()
        data = inst.serialize_state(s)
        assert isinstance(data, bytes) and len(data) > 40
        inst.do_step(0.25, 0.25)
        assert inst.get("y") == 2.0 + 0.5 * 2.0
        s2 = inst.deserialize_state(data)
        inst.set_state(s2)
        assert inst.get("y") == 2.0 + 0.25 * 2.0
        port = inst.port(["y", "u"])
        vals = inst.get_port(port)
        assert list(vals[:2]) == [2.5, 1.0]
        for st in (s, s2):
            inst.free_state(st)
        # the child ignores SIGINT (a terminal's Ctrl-C reaches the whole process group)
        os.kill(inst.component, signal.SIGINT)
        time.sleep(0.2)
        assert inst.do_step(0.25, 0.25) == 0 and inst.get("y") == 2.5 + 0.25 * 2.0
    finally:
        inst.free()
    assert inst._proc.returncode == 0, "the child exits by itself after fmi2FreeInstance"


# ----------------------------------------------------------------------------------------
# crashes and hangs
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode,sampling,timeout,cause", [
    ("segfault", "consistent", None, "child process killed by SIGSEGV during fmi2DoStep at t=0.5 s"),
    ("exit", "after-step", None, "child process exited with status 0 during fmi2DoStep at t=0.5 s"),
    ("abort", "consistent", 30.0, "child process killed by SIGABRT during fmi2DoStep at t=0.5 s"),
    ("hang", "after-step", 1.0, "fmi2DoStep did not return within 1 s at t=0.5 s; child process killed"),
], ids=["segfault", "exit", "abort", "hang"])
def test_crash_and_hang_fail_the_run(cfault, tmp_path, mode, sampling, timeout, cause):
    s = _fault_system(cfault, MODES[mode])
    ex = s.experiment.replace(output_sampling=sampling)
    good = run(_fault_system(cfault, 0), ex)   # the same system without the fault, in process
    out = tmp_path / f"{mode}.csv"
    t0 = time.monotonic()
    with pytest.raises(SimulationError) as ei:
        run(s, ex, RunOptions(out=out, isolate=["f1"], step_timeout=timeout))
    elapsed = time.monotonic() - t0
    exc = ei.value
    msg = str(exc)
    assert msg.startswith("FMU 'f1' (isolated, cfault.fmu): " + cause), msg
    assert "\n" not in msg
    assert exc.component == "f1" and exc.time == 0.5
    assert exc.result.status == "failed" and exc.result.reason == msg
    assert elapsed < (timeout or 0.0) + 15.0, elapsed
    if mode == "hang":
        assert elapsed >= 1.0
    header, data = _read_csv(out)
    assert header == ["time", "f1.y", "f2.y"]
    # every communication point up to the failed step's start, with the fault-free numbers
    np.testing.assert_array_equal(data[:, 0], np.arange(6) * 0.1)
    np.testing.assert_array_equal(data, _columns(good).T[:6])
    assert data[-1, 1] != data[0, 1], "f1 must have stepped before it failed"


def test_fmu_error_and_log_come_through(cfault):
    """fmi2Error with a message logged at status Error: the same error as in process."""
    s = _fault_system(cfault, MODES["error"], fail_time=0.3)
    for sampling in ("consistent", "after-step"):
        ex = s.experiment.replace(output_sampling=sampling)
        errors = []
        for isolate in (None, ["f1"]):
            with pytest.raises(SimulationError) as ei:
                run(s, ex, isolate=isolate, step_timeout=30.0 if isolate else None)
            errors.append(ei.value)
        inproc, iso = errors
        assert str(iso) == str(inproc), (sampling, str(iso), str(inproc))
        assert str(iso).startswith("FMU 'f1': fmi2DoStep(t=0.30000000000000004 s, h=0.1 s) returned Error")
        assert iso.log == inproc.log == ["[Error] cfault: planned error at t=0.3 s"]
        assert (iso.component, iso.time, iso.detail) == (inproc.component, inproc.time, inproc.detail)
        assert iso.result.status == "failed" and iso.result.steps == inproc.result.steps == 3


def test_no_extraction_or_temp_files_in_the_child(cfault, tmp_path, monkeypatch):
    fmu = load_fmu(cfault)   # extracted here, by the parent, before the folders change
    child_tmp, child_cache = tmp_path / "child_tmp", tmp_path / "child_cache"
    child_tmp.mkdir()
    child_cache.mkdir()
    monkeypatch.setenv("TMPDIR", str(child_tmp))
    monkeypatch.setenv("HEACTV_CACHE_DIR", str(child_cache))
    s = _fault_system(cfault, MODES["segfault"])
    with pytest.raises(SimulationError, match="SIGSEGV"):
        run(s, isolate="all", step_timeout=30.0)
    assert list(child_tmp.iterdir()) == [] and list(child_cache.iterdir()) == []
    assert fmu.unzip_dir.is_dir()


# ----------------------------------------------------------------------------------------
# a child that cannot start
# ----------------------------------------------------------------------------------------
def test_child_that_cannot_start(cfault, tmp_path, monkeypatch):
    s = _fault_system(cfault, 0)
    monkeypatch.setattr(isolation, "PYTHON", str(tmp_path / "no_such_python"))
    with pytest.raises(FMUFileError) as ei:
        run(s, isolate=["f2"])
    msg = str(ei.value)
    assert msg.startswith("component 'f2': cannot start the child process for isolation"), msg
    assert "no_such_python" in msg and "No such file" in msg and "\n" not in msg

    monkeypatch.setattr(isolation, "PYTHON", shutil.which("false"))
    with pytest.raises(FMUFileError) as ei:
        run(s, isolate=["f1"])
    msg = str(ei.value)
    assert msg.startswith("component 'f1' (isolated, cfault.fmu): child process exited with status 1 "
                          "during fmi2Instantiate"), msg
    assert "\n" not in msg


def test_binary_missing_in_the_child(cfault, tmp_path, monkeypatch):
    # a copy with other bytes (its own extraction folder, in a cache of this test's), whose
    # binary then disappears: the parent loaded it, the child cannot
    copy = tmp_path / "broken.fmu"
    shutil.copy2(cfault, copy)
    with zipfile.ZipFile(copy, "a") as z:
        z.writestr("documentation/note.txt", "a copy whose binary goes missing\n")
    monkeypatch.setenv("HEACTV_CACHE_DIR", str(tmp_path / "cache"))
    fmu = load_fmu(copy)
    assert tmp_path in fmu.unzip_dir.parents
    sos = list((fmu.unzip_dir / "binaries").rglob("*.so"))
    assert sos
    for so in sos:
        so.unlink()
    s = _fault_system(copy, 0)
    with pytest.raises(FMUFileError) as ei:
        run(s, isolate="all")
    msg = str(ei.value)
    assert msg.startswith("component 'f1' (isolated): "), msg
    assert "broken.fmu: cannot load the FMU's binary" in msg and "\n" not in msg


# ----------------------------------------------------------------------------------------
# signals
# ----------------------------------------------------------------------------------------
RUNNER = textwrap.dedent("""
    import json, sys
    from heactv.system.cli import _execute
    from heactv.system.engine.description import Experiment, System
    from heactv.system.engine.run import RunOptions, make_master
    fmu, out = sys.argv[1], sys.argv[2]
    s = System("hang", experiment=Experiment(stop_time=5.0, step=0.1))
    s.add("f1", fmu, dict(fail_mode=3.0, fail_time=0.5))
    s.add("f2", fmu)
    s.connect("f1.y", "f2.u")
    s.connect("f2.y", "f1.u")
    m = make_master(s, None, RunOptions(out=out, isolate=["f1"]))
    res, err = _execute(m)
    print(json.dumps({"status": res.status, "reason": res.reason, "err": err, "end": res.end_time}))
""")


def test_signal_ends_a_run_stuck_in_an_isolated_fmu(cfault, tmp_path):
    """SIGTERM to the run, and SIGINT to its whole process group as a terminal's Ctrl-C sends
    it (the child ignores it, the parent ends the run); both runs side by side."""
    runs = {}
    for how in ("SIGINT to the process group", "SIGTERM"):
        out = tmp_path / f"{how.split()[0]}.csv"
        runs[how] = (subprocess.Popen([sys.executable, "-c", RUNNER, str(cfault), str(out)],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                                      start_new_session=True), out)
    try:
        for how, (proc, out) in runs.items():
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:   # the run reached its hanging step at t=0.5
                if out.exists() and out.read_text().count("\n") >= 7:
                    break
                time.sleep(0.05)
        time.sleep(0.3)
        results = {}
        for how, (proc, out) in runs.items():
            kids = psutil.Process(proc.pid).children()
            assert len(kids) == 1 and "heactv.system.engine.isolation" in " ".join(kids[0].cmdline()), how
            assert proc.poll() is None, "the run must be stuck (no step timeout)"
            t0 = time.monotonic()
            if how == "SIGTERM":
                proc.send_signal(signal.SIGTERM)
            else:
                os.killpg(proc.pid, signal.SIGINT)
            results[how] = (kids[0], t0)
        for how, (proc, out) in runs.items():
            stdout, stderr = proc.communicate(timeout=30)
            kid, t0 = results[how]
            elapsed = time.monotonic() - t0
            assert proc.returncode == 0, (how, stderr)
            assert "Traceback" not in stderr, stderr
            r = json.loads(stdout)
            assert r["status"] == "interrupted" and r["err"] is None, (how, r)
            assert r["end"] == 0.5
            assert elapsed < isolation.SIGNAL_GRACE + 8.0, (how, elapsed)
            assert not psutil.pid_exists(kid.pid) or kid.status() == psutil.STATUS_ZOMBIE, how
            _, data = _read_csv(out)
            np.testing.assert_array_equal(data[:, 0], np.arange(6) * 0.1)
    finally:
        for proc, _ in runs.values():
            if proc.poll() is None:
                proc.kill()
                proc.communicate()


def test_child_dies_with_a_killed_parent(cfault, tmp_path):
    # the child is stuck in fmi2DoStep (no timeout) when its parent is SIGKILLed: it does not
    # read its pipe then, so only PR_SET_PDEATHSIG can end it
    code = ("import sys; from heactv.system.engine.fmu import load_fmu; "
            "from heactv.system.engine.isolation import IsolatedInstance; "
            "i = IsolatedInstance(load_fmu(sys.argv[1]), 'c'); i.set('fail_mode', 3.0); i.set('fail_time', 0.0); "
            "i.setup_experiment(0.0); i.enter_initialization_mode(); i.exit_initialization_mode(); "
            "print(i.component, flush=True); i.do_step(0.0, 0.1)")
    proc = subprocess.Popen([sys.executable, "-c", code, str(cfault)], stdout=subprocess.PIPE, text=True, env=ENV)
    child = None
    try:
        child = psutil.Process(int(proc.stdout.readline()))
        assert "heactv.system.engine.isolation" in " ".join(child.cmdline())
        time.sleep(0.3)
        assert proc.poll() is None and child.is_running()
        proc.kill()   # SIGKILL: no handler, no atexit
        proc.wait(timeout=30)
        gone, alive = psutil.wait_procs([child], timeout=10)
        assert not alive, "the child must die with its parent (PR_SET_PDEATHSIG)"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if child is not None and child.is_running():   # only after a failure above
            child.kill()


# ----------------------------------------------------------------------------------------
# cost
# ----------------------------------------------------------------------------------------
def test_isolated_call_cost(cfault):
    r = isolated_call_us(cfault, n=300, repeats=3)
    assert r["calls_per_step"] == 3
    assert 0.0 < r["in_process_call_us"] < r["isolated_call_us"]
    assert math.isclose(r["isolation_overhead_us"], r["isolated_call_us"] - r["in_process_call_us"])
    # three round trips: far below the 100 ms poll slice a lost wake-up would cost
    assert r["isolated_call_us"] < 30_000.0, r


# ----------------------------------------------------------------------------------------
# the command line
# ----------------------------------------------------------------------------------------
CLI = "import sys; from heactv.system.cli import main; sys.exit(main(sys.argv[1:]))"


def test_cli_isolate_and_step_timeout(cfault, tmp_path):
    import argparse
    from heactv.system.cli import build_parser
    from heactv.system.engine.ssp import export_ssp
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    if "--step-timeout" not in sub.choices["run"].format_help():
        pytest.skip("heactv run has no --isolate/--step-timeout yet")
    ssp = export_ssp(_fault_system(cfault, 0), tmp_path / "cfault.ssp")
    out, sj = tmp_path / "hang.csv", tmp_path / "hang.json"
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-c", CLI, "run", str(ssp), "--set", "f1.fail_time=0.5", "--set",
         f"f1.fail_mode={MODES['hang']}", "--isolate", "f2,f1", "--step-timeout", "1", "--out", str(out),
         "--summary-json", str(sj), "--quiet"], capture_output=True, text=True, env=ENV, timeout=120)
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    cause = "fmi2DoStep did not return within 1 s at t=0.5 s; child process killed"
    assert proc.stderr == f"heactv: simulation failed: FMU 'f1' (isolated, cfault.fmu): {cause}\n", proc.stderr
    assert time.monotonic() - t0 < 60.0
    summary = json.loads(sj.read_text())
    assert summary["status"] == "failed" and cause in summary["reason"]
    _, data = _read_csv(out)
    np.testing.assert_array_equal(data[:, 0], np.arange(6) * 0.1)
