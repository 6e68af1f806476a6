"""A C host (tests/chost/host.c, no Python in its process) runs every heactv FMU, and the C
test FMUs, and gets the numbers fmpy gets.

The host dlopens the FMU's binary, instantiates it with the percent-encoded file:// URI of
its resources (the FMUs are extracted below a folder whose name has a space), steps
100 x 10 ms with fixed inputs, saves and serializes the FMU state at step 50, rolls back
and deserializes, and prints every output with %.17g.  Its environment is exactly the
``export`` lines of the heactv FMU environment (see :data:`FMU_ENV_FROM_CLI`) plus a PATH
without this virtual environment, whose ``python3`` (here /usr/bin/python3) may belong to
another installation.

The same call sequence through fmpy's FMU2Slave in this process is the reference (1e-12);
a rollback must reproduce the straight run bit for bit.
"""
from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from cfmu.build import build_all as build_c_fmus
from cfmu.build import compile_executable, unsupported_reason

from heactv.fmus.host_env import host_environment, shell_lines

REASON = unsupported_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=REASON or "")

HOST_SOURCE = Path(__file__).resolve().parent / "chost" / "host.c"
N_STEPS, H, SAVE_AT = 100, 0.01, 50  # as in host.c
#: a PATH without this virtual environment (and without heactv's python)
BARE_PATH = "/usr/bin:/bin"
#: True: the environment comes from the output of ``heactv fmu-env``; False: from
#: heactv.fmus.host_env directly (until the CLI prints host_env.shell_lines)
FMU_ENV_FROM_CLI = True

OUR_FMUS = ("vehicle", "terrain", "plenum", "plenum_qs", "propeller", "electrical", "controller",
            "sensors", "estimator")

#: fixed inputs: the default scenario's operating point at t = 5 s (vehicle.x = 6.15 m,
#: v = 2.51 m/s, z = 65 mm), rounded, with issue 16's plate-contact inputs (the plate 12 mm
#: below the undisturbed surface, on Sarawak); parameters stay at their defaults
INPUTS: dict[str, dict[str, float]] = {
    "vehicle": {"F_traction": 550.7, "R_motion": 481.9, "T_prop": 103.7, "F_support": 2466.1,
                "F_lift": 967.1, "omega_sprocket": 25.28, "F_plate_soil": 120.0},
    "terrain": {"x": 6.15, "z": 0.065, "z_dot": -0.0014, "slip": 0.0079, "v": 2.508,
                "F_cushion": 967.1, "v_track": 2.528, "plate_clearance": -0.012},
    "plenum": {"fan_speed_cmd": 231.3, "plate_gap": -0.0029, "plate_gap_rate": 0.0022,
               "ground_k_p": 59650.0, "ground_m_m": 7420.0},
    "plenum_qs": {"fan_speed_cmd": 231.3, "plate_gap": -0.0029, "plate_gap_rate": 0.0022,
                  "ground_k_p": 59650.0, "ground_m_m": 7420.0},
    "propeller": {"voltage_cmd": 12.48, "v_air": 2.508},
    "electrical": {"track_voltage_cmd": 11.55, "F_traction": 550.7, "P_fan_electric": 1022.5,
                   "P_prop_electric": 1312.4},
    "controller": {"v": 2.5, "slip": 0.011, "z": 0.0665, "p_cushion": 1768.9, "v_bus": 12.38},
    "sensors": {"omega_sprocket": 25.28, "v": 2.508, "a_x": 0.493, "z": 0.065, "p_cushion": 1777.7,
                "v_bus": 12.44, "i_batt": 344.3},
    "estimator": {"omega_sprocket_meas": 25.27, "omega_sprocket_valid": 1.0, "v_meas": 2.4997,
                  "v_valid": 1.0, "a_x_meas": 0.478, "a_x_valid": 1.0, "z_meas": 0.048, "z_valid": 1.0,
                  "p_cushion_meas": 1768.9, "p_cushion_valid": 1.0, "fan_speed_cmd": 231.3},
    # the C test FMUs
    "first_order": {"u": 1.5},
    "propeller_c": {"voltage_cmd": 12.48, "v_air": 2.508},
}


def heactv_command() -> list[str]:
    exe = shutil.which("heactv") or str(Path(sys.executable).with_name("heactv"))
    return [exe]


def parse_export_lines(text: str) -> dict[str, str]:
    """``{NAME: value}`` from ``export NAME=value`` lines (shell-quoted); comments and blank
    lines are skipped, anything else is an error."""
    env = {}
    for line in text.splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        words = shlex.split(line)
        assert len(words) == 2 and words[0] == "export" and "=" in words[1], f"not an export line: {line!r}"
        name, _, value = words[1].partition("=")
        env[name] = value
    return env


def fmu_env_text() -> str:
    if FMU_ENV_FROM_CLI:
        proc = subprocess.run([*heactv_command(), "fmu-env"], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0, proc.stderr
        return proc.stdout
    return "\n".join(shell_lines(host_environment())) + "\n"


# -- fixtures ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("c host")  # a space: the resource URI must be encoded


@pytest.fixture(scope="module")
def host(work) -> Path:
    return compile_executable([HOST_SOURCE], work / "host")


@pytest.fixture(scope="module")
def child_env() -> dict[str, str]:
    return {"PATH": BARE_PATH, **parse_export_lines(fmu_env_text())}


@pytest.fixture(scope="module")
def fmu_files(work) -> dict[str, Path]:
    out = work / "fmus"
    proc = subprocess.run([*heactv_command(), "build-fmus", "--out", str(out), *OUR_FMUS],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    files = {n: out / f"{n}.fmu" for n in OUR_FMUS}
    files.update(build_c_fmus(work / "c fmus"))
    return files


class Case:
    """One FMU: extracted for the host, its model description, inputs and outputs."""

    def __init__(self, name: str, fmu: Path, root: Path):
        self.name = name
        self.fmu = fmu
        self.md = read_model_description(str(fmu))
        self.unzipdir = root / f"{name} extracted"
        with zipfile.ZipFile(fmu) as z:
            z.extractall(self.unzipdir)
        by_name = {v.name: v for v in self.md.modelVariables}
        self.inputs = [(by_name[n].valueReference, float(v)) for n, v in INPUTS[name].items()]
        assert {v.name for v in self.md.modelVariables if v.causality == "input"} == set(INPUTS[name])
        self.outputs = [v for v in self.md.modelVariables if v.causality == "output"]
        self.out_vr = [v.valueReference for v in self.outputs]

    def host_args(self, host: Path) -> list[str]:
        inputs = ",".join(f"{vr}={v!r}" for vr, v in self.inputs) or "-"
        return [str(host), str(self.unzipdir), self.md.coSimulation.modelIdentifier, self.md.guid,
                inputs, ",".join(map(str, self.out_vr))]


@pytest.fixture(scope="module")
def cases(fmu_files, work) -> dict[str, Case]:
    root = work / "extracted"
    return {n: Case(n, p, root) for n, p in fmu_files.items()}


@pytest.fixture(scope="module")
def host_runs(cases, host, child_env) -> dict[str, subprocess.CompletedProcess]:
    """Every FMU through the C host, all children at once."""
    procs = {n: subprocess.Popen(c.host_args(host), env=child_env, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True) for n, c in cases.items()}
    done = {}
    for n, p in procs.items():
        out, err = p.communicate(timeout=120)
        done[n] = subprocess.CompletedProcess(p.args, p.returncode, out, err)
    return done


def host_table(proc: subprocess.CompletedProcess, n_out: int) -> dict[str, np.ndarray]:
    """{phase: rows [step, time, outputs...]} from the host's CSV."""
    assert proc.returncode == 0, f"host exit {proc.returncode}: {proc.stderr}"
    lines = proc.stdout.splitlines()
    assert len(lines[0].split(",")) == 3 + n_out
    rows: dict[str, list[list[float]]] = {}
    for line in lines[1:]:
        phase, *values = line.split(",")
        rows.setdefault(phase, []).append([float(v) for v in values])
    return {p: np.array(r) for p, r in rows.items()}


def fmpy_table(case: Case, unzipdir: Path) -> dict[str, np.ndarray]:
    """host.c's call sequence through fmpy: {phase: rows [step, time, outputs...]}."""
    slave = FMU2Slave(guid=case.md.guid, unzipDirectory=extract(str(case.fmu), unzipdir=str(unzipdir)),
                      modelIdentifier=case.md.coSimulation.modelIdentifier, instanceName="host")
    in_vr = [vr for vr, _ in case.inputs]
    in_val = [v for _, v in case.inputs]
    rows: dict[str, list[list[float]]] = {"run": [], "rollback": [], "deserialized": []}

    def row(phase: str, k: int) -> None:
        rows[phase].append([k, k * H, *slave.getReal(case.out_vr)])

    def step(phase: str, k: int) -> None:
        if in_vr:
            slave.setReal(in_vr, in_val)
        slave.doStep(currentCommunicationPoint=k * H, communicationStepSize=H,
                     noSetFMUStatePriorToCurrentPoint=False)
        row(phase, k + 1)

    slave.instantiate(visible=False, loggingOn=False)
    try:
        slave.setupExperiment(tolerance=None, startTime=0.0, stopTime=N_STEPS * H)
        slave.enterInitializationMode()
        if in_vr:
            slave.setReal(in_vr, in_val)
        slave.exitInitializationMode()
        row("run", 0)
        for k in range(N_STEPS):
            if k == SAVE_AT:
                state = slave.getFMUstate()
                blob = slave.serializeFMUstate(state)
            step("run", k)
        slave.setFMUstate(state)
        row("rollback", SAVE_AT)
        for k in range(SAVE_AT, N_STEPS):
            step("rollback", k)
        restored = slave.deSerializeFMUstate(blob)
        slave.setFMUstate(restored)
        row("deserialized", SAVE_AT)
        for k in range(SAVE_AT, N_STEPS):
            step("deserialized", k)
        slave.freeFMUstate(state)
        slave.freeFMUstate(restored)
        slave.terminate()
    finally:
        slave.fmi2FreeInstance(slave.component)  # never dlclose a pythonfmu binary
    return {p: np.array(r) for p, r in rows.items()}


# -- tests ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", [*OUR_FMUS, "first_order", "propeller_c"])
def test_c_host_matches_fmpy_and_rolls_back_exactly(name, cases, host_runs, work):
    case = cases[name]
    proc = host_runs[name]
    got = host_table(proc, len(case.out_vr))
    assert proc.stderr == "", proc.stderr
    run = got["run"]
    assert run.shape == (N_STEPS + 1, 2 + len(case.out_vr))
    assert np.all(np.isfinite(run)), f"{name}: non-finite outputs"
    # a test that cannot see a wrong step is no test: some output must move
    assert np.any(run[-1, 2:] != run[0, 2:]), f"{name}: no output changed over {N_STEPS} steps"
    # the rollback and the deserialized state reproduce the straight run bit for bit
    np.testing.assert_array_equal(got["rollback"], run[SAVE_AT:])
    np.testing.assert_array_equal(got["deserialized"], run[SAVE_AT:])
    # the same sequence through fmpy in this process
    ref = fmpy_table(case, work / "fmpy" / name)
    for phase in ("run", "rollback", "deserialized"):
        assert got[phase].shape == ref[phase].shape
        np.testing.assert_array_equal(got[phase][:, :2], ref[phase][:, :2])  # step, time
        np.testing.assert_allclose(got[phase][:, 2:], ref[phase][:, 2:], rtol=1e-12, atol=1e-12,
                                   err_msg=f"{name}, {phase}")


def test_first_order_in_the_c_host_is_the_closed_form(cases, host_runs):
    """y(t) = K u + (x0 - K u) exp(-t/tau) with the defaults K = 2, tau = 0.5 s, x0 = 1."""
    got = host_table(host_runs["first_order"], 1)["run"]
    t = got[:, 1]
    K, tau, x0, u = 2.0, 0.5, 1.0, INPUTS["first_order"]["u"]
    np.testing.assert_allclose(got[:, 2], K * u + (x0 - K * u) * np.exp(-t / tau), rtol=1e-13, atol=1e-13)


def test_c_propeller_matches_ours_in_the_c_host(cases, host_runs):
    """Same physics, same RK4 sub-steps, IEEE arithmetic in the same order: the C propeller and
    the Python one agree to rounding on every output (the value references are the same)."""
    assert cases["propeller_c"].out_vr == cases["propeller"].out_vr
    n = len(cases["propeller"].out_vr)
    ours = host_table(host_runs["propeller"], n)["run"]
    theirs = host_table(host_runs["propeller_c"], n)["run"]
    np.testing.assert_allclose(theirs, ours, rtol=1e-12, atol=1e-12)


def _bare_python3_is_another_installation() -> bool:
    found = shutil.which("python3", path=BARE_PATH)
    return found is not None and not Path(found).resolve().is_relative_to(Path(sys.base_prefix).resolve())


def _base_python_imports(module: str) -> bool:
    base = Path(sys.base_prefix) / "bin" / f"python{sys.version_info.major}.{sys.version_info.minor}"
    proc = subprocess.run([str(base), "-s", "-c", f"import {module}"], capture_output=True,
                          env={"PATH": BARE_PATH}, timeout=60)
    return proc.returncode == 0


@pytest.mark.parametrize("variable, fmu", [("LD_PRELOAD", "propeller"), ("PYTHONHOME", "propeller"),
                                           ("PYTHONPATH", "estimator")])
def test_each_environment_variable_is_needed(variable, fmu, cases, host, child_env):
    """Without LD_PRELOAD the binary does not load; without PYTHONHOME the embedded
    interpreter takes the standard library of the python3 on PATH (another installation
    here); without PYTHONPATH it sees only the base site-packages (no filterpy for the
    estimator)."""
    if variable == "PYTHONHOME" and not _bare_python3_is_another_installation():
        pytest.skip(f"python3 on {BARE_PATH} is this installation or absent: PYTHONHOME is not needed here")
    if variable == "PYTHONPATH" and _base_python_imports("filterpy"):
        pytest.skip("the base installation has filterpy: the estimator loads without PYTHONPATH here")
    env = {k: v for k, v in child_env.items() if k != variable}
    proc = subprocess.run(cases[fmu].host_args(host), env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0, f"{fmu} ran without {variable}"
    if variable == "LD_PRELOAD":
        assert "undefined symbol: _Py_NoneStruct" in proc.stderr
    else:
        assert "fmi2Instantiate failed" in proc.stderr


def test_fmu_env_cli_prints_the_host_env_lines():
    """``heactv fmu-env`` prints exactly heactv.fmus.host_env's export lines (comments aside)."""
    proc = subprocess.run([*heactv_command(), "fmu-env"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    exports = [ln for ln in proc.stdout.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    assert exports == shell_lines(host_environment())
    assert parse_export_lines(proc.stdout) == host_environment()


# -- heactv.fmus.host_env itself ---------------------------------------------------------------
def test_host_environment_values():
    import filterpy
    import numpy
    import scipy
    env = host_environment()
    assert list(env)[:2] == ["LD_PRELOAD", "PYTHONHOME"]
    lib = Path(env["LD_PRELOAD"])
    assert lib.is_file() and lib.name.startswith("libpython") and ".so" in lib.name
    assert env["PYTHONHOME"] == sys.base_prefix
    # what the FMUs import is either on PYTHONPATH or in the base installation (PYTHONHOME)
    paths = {Path(p).resolve() for p in env.get("PYTHONPATH", "").split(os.pathsep) if p}
    base = Path(sys.base_prefix).resolve()
    for module in (numpy, scipy, filterpy):
        where = Path(module.__file__).resolve().parents[1]
        assert where in paths or where.is_relative_to(base), f"{module.__name__} at {where}"


def test_shell_lines_quote_and_round_trip():
    env = {"A": "plain", "B": "with space and 'quote' and $dollar", "C": ""}
    lines = shell_lines(env)
    assert lines[0] == "export A=plain"
    assert parse_export_lines("\n".join(lines)) == env
    # what a POSIX shell makes of them
    sh = shutil.which("sh")
    if sh:
        script = "\n".join(lines) + '\nprintf "%s|%s|%s" "$A" "$B" "$C"\n'
        out = subprocess.run([sh, "-c", script], capture_output=True, text=True, env={}, timeout=30).stdout
        assert out == "|".join(env.values())
    with pytest.raises(ValueError, match="not a shell variable name"):
        shell_lines({"1BAD": "x"})
