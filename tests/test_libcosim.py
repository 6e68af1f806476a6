"""Cross-check: our .ssp in libcosim (libcosimpy) vs our Jacobi master, step by step.

libcosim's fixed-step algorithm is Jacobi: every simulator steps, then the outputs read
right after ``doStep`` are transferred to the inputs, which are set just before the next
``doStep``.  Our master matches it with ``output_sampling="after-step"`` (a direct-feedthrough
output is then reported as computed with the inputs of the step just taken).  libcosim's
last-value observer reports an *input* as the value used in the step just taken, i.e. our
input one row earlier.

The full default scenario (``heactv export-ssp``, 25 s at the default 10 ms) runs in libcosim and,
when ecospy is installed, in ecos: our after-step Jacobi run of the same .ssp agrees with both
over the whole run, and the physics (distance, energy, max sinkage) must agree with
``heactv run`` (Gauss-Seidel).  docs/ssp.md, "The default scenario in libcosim and ecos".
"""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from heactv.system.engine.master import simulate
from heactv.system.engine.ssp import export_ssp

from oscillator.fixtures import oscillator_system, test_fmus  # noqa: F401

pytest.importorskip("libcosimpy")
HERE = Path(__file__).resolve().parent
TOL = 1e-9


def run_libcosim(ssp, step, n, names, tmp_path):
    out = tmp_path / "libcosim.npz"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE)] + sys.path)
    proc = subprocess.run([sys.executable, str(HERE / "oscillator" / "libcosim_run.py"), str(ssp),
                           str(round(step * 1e9)), str(n), str(out), *names],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return np.load(out)["data"]


def compare(system, step, n, tmp_path, outputs, inputs=()):
    ssp = export_ssp(system, tmp_path / f"{system.name}.ssp")
    names = list(outputs) + list(inputs)
    lc = run_libcosim(ssp, step, n, names, tmp_path)
    ours = simulate(system, step=step, stop_time=system.experiment.start_time + n * step,
                    output_sampling="after-step", record=names)
    diffs = {}
    for j, name in enumerate(names):
        mine = ours.column(name)
        if name in outputs:
            d = np.abs(mine[1:] - lc[:, j])      # after step k+1
        else:
            d = np.abs(mine[:-1] - lc[:, j])     # input used in step k
        diffs[name] = float(d.max())
    return diffs


def test_oscillators_match_libcosim(test_fmus, tmp_path):
    s = oscillator_system(test_fmus, stop=2.0, step=0.01)
    outputs = ["m1.x", "m1.v", "m1.F_c", "m2.x", "m2.v", "m2.F_c"]
    diffs = compare(s, 0.01, 200, tmp_path, outputs, ["m1.x_other", "m2.x_other"])
    print("max |ours - libcosim|:", diffs)
    assert max(diffs.values()) <= TOL, diffs




def test_vehicle_matches_libcosim(tmp_path):
    """The default vehicle system (1 s at 10 ms) in libcosim and in our plain Jacobi."""
    import warnings
    from heactv.system.vehicle.scenario import default_system
    from heactv.system.engine.fmu import load_fmu
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = default_system()
    s.name = "vehicle"
    outputs = [f"{c}.{v.name}" for c in s.components for v in load_fmu(s.components[c].fmu).outputs]
    h, n = 0.01, 100
    ssp = export_ssp(s, tmp_path / "vehicle.ssp")
    lc = run_libcosim(ssp, h, n, outputs, tmp_path)
    ours = simulate(s, step=h, stop_time=n * h, output_sampling="after-step", record=outputs)
    worst = 0.0
    for j, name in enumerate(outputs):
        mine = ours.column(name)[1:]
        d = np.abs(mine - lc[:, j]) / np.maximum(1.0, np.abs(lc[:, j]))
        worst = max(worst, float(d.max()))
        assert d.max() <= TOL, (name, float(d.max()))
    print(f"vehicle: {len(outputs)} outputs x {n} steps, max relative difference {worst:.3g}")


def test_oscillators_match_ecos(test_fmus, tmp_path):
    """Optional: ecospy 0.7.2 (not a dependency; needs tbb) on the same .ssp."""
    import importlib.util
    if importlib.util.find_spec("ecospy") is None:
        pytest.skip("ecospy not installed (pip install ecospy==0.7.2 tbb)")
    tbb = Path(sys.prefix, "lib", "libtbb.so.12")
    if not tbb.exists():
        pytest.skip("libtbb.so.12 not found in the environment (pip install tbb)")
    s = oscillator_system(test_fmus, stop=2.0, step=0.01)
    ssp = export_ssp(s, tmp_path / "osc.ssp")
    out = tmp_path / "ecos.npy"
    env = dict(os.environ, LD_PRELOAD=str(tbb), PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.run([sys.executable, str(HERE / "oscillator" / "ecos_run.py"), str(ssp), "0.01", "200",
                           str(out), "default"], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    eco = np.load(out)
    names = ["m1.x", "m1.v", "m2.x", "m2.v"]
    ours = simulate(s, step=0.01, output_sampling="after-step", record=names)
    diffs = {n: float(np.abs(ours.column(n)[1:] - eco[:, j]).max()) for j, n in enumerate(names)}
    print("max |ours - ecos|:", diffs)
    assert max(diffs.values()) <= TOL, diffs


# -- the full default scenario in libcosim and ecos ---------------------------------------------
#: the scenario's first 25 s at its 10 ms step
FULL_STOP, FULL_STEP = 25.0, 0.01
#: physics targets against ``heactv run`` (Gauss-Seidel) at its stop (vehicle.x >= 50)
PHYSICS_RTOL, MIN_DISTANCE_25S = 0.02, 49.0

#: the ecos child process (libcosim's is tests/oscillator/libcosim_run.py; pythonfmu processes may
#: abort at interpreter exit after a correct run, so the children save and leave with os._exit)
_ECOS_CHILD = r"""
import os, sys
import numpy as np
from ecospy import EcosSimulation
ssp, step, n, out, pset, *names = sys.argv[1:]
sim = EcosSimulation(ssp_path=ssp, step_size=float(step))
sim.init(parameter_set=pset)
keys = [nm.replace(".", "::", 1) for nm in names]
rows = []
for _ in range(int(n)):
    sim.step(1)
    rows.append([sim.get_real(k) for k in keys])
sim.terminate()
np.save(out, np.array(rows))
sys.stdout.flush()
os._exit(0)
"""


def _run_child(code, args, tmp, env_extra=None):
    script = tmp / "child.py"
    script.write_text(code)
    out = tmp / "out.npy"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), **(env_extra or {}))
    proc = subprocess.run([sys.executable, str(script), *args[:3], str(out), *args[3:]], capture_output=True,
                          text=True, env=env, timeout=900, cwd=tmp)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return np.load(out)


@pytest.fixture(scope="module")
def full_scenario(tmp_path_factory):
    """The exported default system (its own experiment: Gauss-Seidel at 10 ms, as `heactv export-ssp`
    writes it) in libcosim for 25 s; our after-step Jacobi run of the same .ssp; `heactv run`."""
    import warnings
    from heactv.system.engine.run import run
    from heactv.system.engine.ssp import read_ssp
    from heactv.system.vehicle.scenario import default_system
    tmp = tmp_path_factory.mktemp("full_scenario")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        system = default_system()
    ssp = export_ssp(system, tmp / "heactv.ssp")
    exported = read_ssp(ssp)
    connected = sorted({c.src for c in exported.connections})
    names = connected + [n for n in ("electrical.E_drawn_Wh",) if n not in connected]
    n = int(round(FULL_STOP / FULL_STEP))
    (tmp / "libcosim").mkdir()
    lc = run_libcosim(ssp, FULL_STEP, n, names, tmp / "libcosim")
    after = dataclasses.replace(exported.experiment, algorithm="jacobi", output_sampling="after-step",
                                stop_time=FULL_STOP, step=FULL_STEP, stop_condition=None)
    ours = run(exported, after, record=names)
    ref = run(system, record=["vehicle.x", "vehicle.z", "electrical.E_drawn_Wh"])   # heactv run
    return dict(ssp=ssp, system=exported, names=names, connected=connected, n=n, libcosim=lc,
                ours={nm: np.asarray(ours.column(nm))[1:] for nm in names}, ref=ref)


def test_exported_default_system_is_right_for_any_master(full_scenario):
    """What libcosim and ecos run whatever the annotation says: the estimator's timing of the exported
    system is the one for every algorithm (heactv.system.vehicle.timing), and the controller has no
    direct feedthrough (its commands do not depend on when a master reads them)."""
    from heactv.system.engine.fmu import load_fmu
    from heactv.system.vehicle.timing import estimator_timing
    s = full_scenario["system"]
    assert s.experiment.algorithm == "gauss-seidel" and s.experiment.step == FULL_STEP
    est = s.components["estimator"].parameters
    for algorithm in ("gauss-seidel", "jacobi", "adaptive"):
        timing = estimator_timing(algorithm, FULL_STEP)
        assert {k: est[k] for k in timing} == timing
    deps = load_fmu(s.components["controller"].fmu).dependencies
    assert all(not deps[o] for o in ("track_voltage_cmd", "fan_speed_cmd", "prop_voltage_cmd"))


def test_full_scenario_after_step_matches_libcosim(full_scenario):
    """Every connected output of the exported default system, every step of 25 s: our after-step
    Jacobi and libcosim agree to 1e-9 relative."""
    lc, ours = full_scenario["libcosim"], full_scenario["ours"]
    assert lc.shape == (full_scenario["n"], len(full_scenario["names"]))
    worst = {}
    for j, name in enumerate(full_scenario["connected"]):
        a, b = ours[name], lc[:, j]
        assert a.shape == b.shape, name
        worst[name] = float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))
    name = max(worst, key=worst.get)
    print(f"full scenario: {len(worst)} connected outputs x {full_scenario['n']} steps, max relative "
          f"difference {worst[name]:.3g} ({name})")
    assert worst[name] <= TOL, (name, worst[name])


def _physics(col, ref, n):
    """Distance at 25 s and, at the stop of `heactv run`, relative differences of the distance, the
    energy drawn and the max sinkage (``col``: name -> values after each step)."""
    t_ref = np.asarray(ref.column("time"))
    k = int(round((t_ref[-1] - t_ref[0]) / FULL_STEP))        # the stop of heactv run, in steps
    assert 0 < k <= n
    x_ref = float(ref.column("vehicle.x")[-1])
    e = np.asarray(ref.column("electrical.E_drawn_Wh"))
    e_ref = float(e[-1] - e[0])
    z_ref = float(np.max(ref.column("vehicle.z")))
    x, e_lc, z = col("vehicle.x"), col("electrical.E_drawn_Wh"), col("vehicle.z")
    rel = {"distance": x[k - 1] / x_ref - 1.0, "energy": e_lc[k - 1] / e_ref - 1.0,
           "max sinkage": max(float(np.max(z[:k])), 0.0) / z_ref - 1.0}
    return float(x[-1]), rel, t_ref[-1]


def test_full_scenario_physics_in_libcosim(full_scenario):
    """The exported default system in libcosim at 10 ms: >= 49 m by t = 25 s, and distance, energy
    used and max sinkage within 2 % of `heactv run` at its stop (vehicle.x >= 50).

    It needs terrain.v_track from a state output (electrical.v_track = r_sprocket omega_sprocket):
    from vehicle.v_track, a direct-feedthrough copy of the sprocket speed, after-step Jacobi lags
    the track speed the soil shear sees by a step, the sprocket/soil-shear mode (~60 rad/s) grows
    by 1.13 per step at low speed and the tracks spin out at start-up (docs/ssp.md)."""
    lc = full_scenario["libcosim"]
    names = full_scenario["names"]
    x25, rel, t_stop = _physics(lambda nm: lc[:, names.index(nm)], full_scenario["ref"], full_scenario["n"])
    msg = (f"libcosim: x(25 s) = {x25:.2f} m; at t = {t_stop:.2f} s against heactv run: "
           + ", ".join(f"{k} {100 * v:+.2f} %" for k, v in rel.items()))
    print(msg)
    assert x25 >= MIN_DISTANCE_25S and all(abs(v) <= PHYSICS_RTOL for v in rel.values()), msg


def test_full_scenario_matches_ecos(full_scenario, tmp_path):
    """Optional: ecospy 0.7.2 (not a dependency; needs tbb) on the same .ssp for 25 s.  ecos' get_real
    after a step returns a direct-feedthrough output recomputed with the new inputs (its own
    reading, not what it transfers), so the outputs compared are the connected ones without direct
    feedthrough: they agree with our after-step Jacobi to 1e-9 relative over the whole run."""
    import importlib.util
    from heactv.system.engine.fmu import load_fmu
    if importlib.util.find_spec("ecospy") is None:
        pytest.skip("ecospy not installed (pip install ecospy==0.7.2 tbb)")
    tbb = Path(sys.prefix, "lib", "libtbb.so.12")
    if not tbb.exists():
        pytest.skip("libtbb.so.12 not found in the environment (pip install tbb)")
    s = full_scenario["system"]
    fmus = {c: load_fmu(s.components[c].fmu) for c in s.components}
    names = [nm for nm in full_scenario["connected"]
             if not fmus[nm.split(".", 1)[0]].dependencies.get(nm.split(".", 1)[1])]
    assert {"vehicle.x", "vehicle.v", "vehicle.z", "electrical.omega_sprocket", "estimator.slip_hat",
            "controller.track_voltage_cmd"} <= set(names)
    eco = _run_child(_ECOS_CHILD, [str(full_scenario["ssp"]), repr(FULL_STEP), str(full_scenario["n"]),
                                   "default", *names], tmp_path,
                     {"LD_PRELOAD": str(tbb), "TMPDIR": str(tmp_path)})   # ecos unpacks the .ssp into TMPDIR
    assert eco.shape == (full_scenario["n"], len(names))
    worst = {nm: float(np.max(np.abs(full_scenario["ours"][nm] - eco[:, j]) / np.maximum(1.0, np.abs(eco[:, j]))))
             for j, nm in enumerate(names)}
    name = max(worst, key=worst.get)
    print(f"ecos: {len(names)} connected outputs without feedthrough x {full_scenario['n']} steps, max "
          f"relative difference {worst[name]:.3g} ({name}); x(25 s) = {eco[-1, names.index('vehicle.x')]:.2f} m")
    assert worst[name] <= TOL, (name, worst[name])
