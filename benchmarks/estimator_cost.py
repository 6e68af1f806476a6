"""Cost per sample of the estimator, and the reference trajectory of tests/test_estimator_speed.py.

    python -m benchmarks.estimator_cost bench [--n 4000] [--repeats 5] [--impl FILE ...]
    python -m benchmarks.estimator_cost record FILE.npz [--n 4000] [--impl FILE]
    python -m benchmarks.estimator_cost compare FILE.npz [--impl FILE]
    python -m benchmarks.estimator_cost reference [--n 220] [--out FILE] [--force]

The input sequence (:func:`scenario`) is a realistic record of the estimator's 11 inputs at the
10 ms communication step: the truth (speed ramp at 0.5 m/s2 to 2.78 m/s, 2 % slip rising to 6 %,
65 mm sinkage with a 40 mm step in 0.4 s, the fan command 0 -> 250 -> 280 rad/s with one
non-finite sample, the cushion pressure and plate compression of the project's Plenum with the
plate springs, H0 = 0.05 m) through the seeded Sensors with a dropout of every sensor (GNSS,
ultrasonic, pressure, IMU, encoder), so every valid/invalid branch is taken.  The events sit at
fixed fractions of the record's duration, so a short record has all of them.

Every configuration (:data:`CONFIGS`: both filters and every sinkage model, and variants: the
linearised flow update under Jacobi timing, the prior initialisation, a 30 ms step that passes
several estimator instants per call) is driven through the Subsystem API exactly as the FMU
does it (fmus/_slave.py do_step): ``x = initial_state()``, then per step ``x = advance(t_k, h,
x, u_k)`` and ``outputs_of(t_k + h, x, u_k)``.

* ``bench``: microseconds per sample (per 10 ms communication step, i.e. one estimator instant
  plus the nine idle 1 ms sub-steps of ``advance``; and per ``update_discrete`` call at the
  instants only, as ``heactv bench``'s ``estimator_step_us`` measures it), the median of
  ``--repeats`` runs over the ``--n`` samples, for EKF sinkage_model 3 (the default system's),
  EKF sinkage_model 2 (the component's default) and UKF sinkage_model 3.  The time is the
  process's CPU time (= the wall time on an idle machine; a shared machine's other processes do
  not count, though they still slow it down through the shared cores and caches).
* ``record``: every configuration's per-sample states (the outputs are their first 19) and the
  final covariance, with the inputs, to an .npz (for a before/after comparison of a rewrite).
* ``compare``: the current code against such a record (max abs and relative deviation).
* ``reference``: ``record`` of a short sequence into the repository: the reference of
  tests/test_estimator_speed.py.  tests/reference/estimator_reference.npz was written with
  ``--n 220`` by the estimator before its speed rewrite (git c42825a, filterpy's EKF/UKF objects
  and IMMEstimator), the reference the rewrite must reproduce to 1e-12; an existing file is only
  overwritten with ``--force``.

``--impl FILE`` runs another copy of components/estimator.py (e.g. the version before a change,
saved to /tmp) in place of the installed one; for ``bench``, besides it, the repeats interleaved.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = ROOT / "tests" / "reference" / "estimator_reference.npz"
T = 0.01  # communication step and estimator period [s]
H0 = 0.05  # the default system's plate height [m]

#: name -> (EstimatorParams overrides, communication step [s]); every run has the default system's
#: plate height and the encoder gated below 0.3 m/s
CONFIGS = {
    **{f"{f}_m{sm}": ({"filter_type": ft, "sinkage_model": sm}, T)
       for ft, f in ((0, "ekf"), (1, "ukf")) for sm in (0, 1, 2, 3)},
    "ekf_m3_linear_jacobi": ({"filter_type": 0, "sinkage_model": 3, "flow_update": 0, "fan_cmd_lag": 2,
                              "input_delay": T}, T),
    "ekf_m2_prior_30ms": ({"filter_type": 0, "sinkage_model": 2, "z_init": 0}, 3 * T),
}
BASE = {"vehicle_H0": H0, "v_min_encoder": 0.3}
#: the benchmarked configurations
BENCH = {"EKF sinkage_model 3": "ekf_m3", "EKF sinkage_model 2": "ekf_m2", "UKF sinkage_model 3": "ukf_m3"}


def load_estimator(impl: str | None = None, tag: str = "impl"):
    """The Estimator class: the installed one, or the module at ``impl`` (same package context)."""
    if impl is None:
        from heactv.components.estimator import Estimator
        return Estimator
    spec = importlib.util.spec_from_file_location(f"heactv.components._estimator_{tag}", impl)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod.Estimator


def scenario(n: int, seed: int = 7) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``n`` samples of the estimator's inputs at the step T: ``(t, U, input names)``."""
    from heactv.components.plenum import Plenum, PlenumParams
    from heactv.components.sensors import SensorParams, Sensors
    from heactv.components.vehicle import VehicleParams

    t = np.arange(n) * T
    D = n * T
    # truth: speed ramp, slip, sinkage step (a soft patch), fan command
    v = np.minimum(0.5 * t, 2.78)
    a = np.where(0.5 * t < 2.78, 0.5, 0.0)
    ramp = np.clip((t - 0.6 * D) / 0.4, 0.0, 1.0)
    z = 0.065 + 0.040 * ramp
    slip = 0.02 + 0.04 * ramp
    r = 0.1
    cmd = np.where(t < 0.2, 0.0, np.where(t < 0.55 * D, 250.0, 280.0))
    # the plant's cushion pressure and plate compression: Plenum + plate springs 4 (k_s s + c_s s') = A_C p,
    # explicit at 1 ms (plate time constant 50 ms)
    vp, pp = VehicleParams(H0=H0), PlenumParams()
    pl = Plenum(pp)
    xp = pl.initial_state()
    s = vp.s0
    pres = np.empty(n)
    sub = 10
    dt = T / sub
    for k in range(n):
        pres[k] = xp[0]
        zr = (z[min(k + 1, n - 1)] - z[k]) / T
        for j in range(sub):
            zj = z[k] + zr * j * dt
            s_dot = (pp.A_C * xp[0] - 4.0 * vp.k_s * s) / (4.0 * vp.c_s)
            xp = pl.advance(t[k] + j * dt, dt, xp, np.array([cmd[k], H0 - zj + s, s_dot - zr]))
            s += dt * s_dot
    # the sensors, seeded, with a dropout of each
    drops = {"v": (0.25, 0.40), "z": (0.45, 0.50), "p_cushion": (0.70, 0.75), "a_x": (0.80, 0.82),
             "omega_sprocket": (0.90, 0.93)}
    sp = SensorParams(seed=seed, **{f"{nm}_dropout_{e}": f * D for nm, (f0, f1) in drops.items()
                                    for e, f in (("start", f0), ("end", f1))})
    S = Sensors(sp)
    truth = {"omega_sprocket": v / (r * (1.0 - slip)), "v": v, "a_x": a, "z": z, "p_cushion": pres,
             "v_bus": np.full(n, 12.0), "i_batt": np.zeros(n)}
    Us = np.column_stack([truth[s.name] for s in Sensors.inputs])
    # the sensors driven like the estimator (outputs at t_k of the state at t_k, then the step to t_k+1)
    xs = S.initial_state()
    Y = np.empty((n, len(Sensors.outputs)))
    for k in range(n):
        Y[k] = S.outputs_of(t[k], xs, Us[k])
        if k + 1 < n:
            xs = S.advance(t[k], t[k + 1] - t[k], xs, Us[k])
    so = Sensors.index("outputs")
    from heactv.components.estimator import Estimator
    names = [s.name for s in Estimator.inputs]
    U = np.zeros((n, len(names)))
    for i, nm in enumerate(names):
        if nm == "fan_speed_cmd":
            U[:, i] = cmd
        else:
            U[:, i] = Y[:, so[nm]]
    # one lost command (non-finite): the estimator keeps the previous one
    U[int(0.3 * n), names.index("fan_speed_cmd")] = math.nan
    return t, U, names


def params_of(name: str) -> dict:
    over, _ = CONFIGS[name]
    from heactv.components.estimator import EstimatorParams
    return EstimatorParams(**{**BASE, **over}).flatten()


def run(Estimator, params: dict, h: float, t: np.ndarray, U: np.ndarray):
    """Drive the estimator like the FMU: per row k, ``advance(k h, h, x, U[k])``; returns
    ``(states, final P)``, row 0 the initial state, row k+1 the state at ``(k + 1) h``."""
    est = Estimator(Estimator.params_class(**params))
    x = est.initial_state()
    X = np.empty((len(t) + 1, len(Estimator.states)))
    X[0] = x
    for k in range(len(t)):
        x = est.advance(k * h, h, x, U[k])
        X[k + 1] = x
    return X, est.P


def record(path: Path, n: int, impl: str | None = None) -> None:
    Estimator = load_estimator(impl)
    t, U, names = scenario(n)
    out = {"t": t, "U": U, "inputs": np.array(names), "states": np.array([s.name for s in Estimator.states]),
           "configs": np.array(list(CONFIGS))}
    for name, (_, h) in CONFIGS.items():
        params = params_of(name)
        X, P = run(Estimator, params, h, t, U)
        out[f"{name}/params"] = np.array(json.dumps(params))
        out[f"{name}/h"] = np.array(h)
        out[f"{name}/x"] = X
        out[f"{name}/P"] = P
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **out)
    print(f"{path}: {len(CONFIGS)} configurations x {n} samples, {path.stat().st_size / 1024:.0f} kB")


def deviation(got: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """Max abs deviation, and max deviation relative to each column's largest |value|."""
    d = np.abs(got - ref)
    scale = np.max(np.abs(ref), axis=0)
    rel = np.where(scale > 0, d / np.where(scale > 0, scale, 1.0), d)
    return float(np.max(d)), float(np.max(rel))


def compare(path: Path, impl: str | None = None) -> float:
    Estimator = load_estimator(impl)
    ref = np.load(path)
    t, U = ref["t"], ref["U"]
    worst = 0.0
    for name in ref["configs"]:
        params = json.loads(str(ref[f"{name}/params"]))
        X, P = run(Estimator, params, float(ref[f"{name}/h"]), t, U)
        dx, rx = deviation(X, ref[f"{name}/x"])
        dp, rp = deviation(P, ref[f"{name}/P"])
        worst = max(worst, rx, rp)
        print(f"{name:24s} states: max abs {dx:.2e}, rel {rx:.2e};  final P: abs {dp:.2e}, rel {rp:.2e}")
    print(f"worst relative deviation {worst:.2e}")
    return worst


def bench(n: int, repeats: int, impls: list[str | None]) -> dict[str, dict[str, dict[str, float]]]:
    """Microseconds per sample of each implementation (None: the installed one), the repeats of all of
    them interleaved (a shared machine's load then affects them alike)."""
    classes = {impl or "installed": load_estimator(impl, f"bench{i}") for i, impl in enumerate(impls)}
    t, U, _ = scenario(n)
    res: dict[str, dict[str, dict[str, float]]] = {}
    for label, name in BENCH.items():
        params = params_of(name)
        times = {impl: {"advance_us": [], "update_discrete_us": []} for impl in classes}
        for _ in range(repeats):
            for impl, Estimator in classes.items():
                est = Estimator(Estimator.params_class(**params))
                x = est.initial_state()
                t0 = time.process_time()
                for k in range(n):
                    x = est.advance(k * T, T, x, U[k])
                times[impl]["advance_us"].append((time.process_time() - t0) / n * 1e6)
                # one update_discrete per instant, at the instant (no idle sub-steps)
                est = Estimator(Estimator.params_class(**params))
                x = est.initial_state()
                t0 = time.process_time()
                for k in range(n):
                    x = est.update_discrete((k + 1) * T, x, U[k])
                times[impl]["update_discrete_us"].append((time.process_time() - t0) / n * 1e6)
        res[label] = {impl: {k: statistics.median(v) for k, v in tv.items()} for impl, tv in times.items()}
        for impl, r in res[label].items():
            print(f"{label:20s} {impl:28s} {r['advance_us']:7.1f} us per 10 ms step (advance), "
                  f"{r['update_discrete_us']:7.1f} us per instant (update_discrete); median of {repeats} x {n}")
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("bench")
    b.add_argument("--n", type=int, default=4000)
    b.add_argument("--repeats", type=int, default=5)
    b.add_argument("--impl", action="append", help="another copy of estimator.py to time as well (repeatable)")
    b.add_argument("--json")
    r = sub.add_parser("record")
    r.add_argument("file", type=Path)
    r.add_argument("--n", type=int, default=4000)
    r.add_argument("--impl")
    c = sub.add_parser("compare")
    c.add_argument("file", type=Path)
    c.add_argument("--impl")
    f = sub.add_parser("reference")
    f.add_argument("--n", type=int, default=220)
    f.add_argument("--out", type=Path, default=REFERENCE)
    f.add_argument("--impl")
    f.add_argument("--force", action="store_true", help="overwrite an existing reference")
    a = ap.parse_args(argv)
    if a.cmd == "bench":
        res = bench(a.n, a.repeats, [None] + (a.impl or []))
        if a.json:
            Path(a.json).write_text(json.dumps(res, indent=2) + "\n")
    elif a.cmd == "record":
        record(a.file, a.n, a.impl)
    elif a.cmd == "compare":
        compare(a.file, a.impl)
    else:
        if a.out.exists() and not a.force:
            # the committed reference is the code before the speed rewrite: keep it unless asked
            print(f"{a.out} exists (the reference of tests/test_estimator_speed.py); --force overwrites it",
                  file=sys.stderr)
            return 1
        record(a.out, a.n, a.impl)
    return 0


if __name__ == "__main__":
    sys.exit(main())
