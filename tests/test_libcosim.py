"""Cross-check: our .ssp in libcosim (libcosimpy) vs our Jacobi master, step by step.

libcosim's fixed-step algorithm is Jacobi: every simulator steps, then the outputs read
right after ``doStep`` are transferred to the inputs, which are set just before the next
``doStep``.  Our master matches it with ``output_sampling="after-step"`` (a direct-feedthrough
output is then reported as computed with the inputs of the step just taken).  libcosim's
last-value observer reports an *input* as the value used in the step just taken, i.e. our
input one row earlier.
"""
from __future__ import annotations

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
