"""Adaptive vs fixed communication step on the default scenario (plain system).

    python -m benchmarks.adaptive_study [--out docs] [--tolerances 1e-3,3e-4]

Runs (in parallel, one dask worker process each, via heactv.system.studies.sweep.run_tasks):
the reference (fixed 1 ms), the fixed step of the validation study (10 ms), and the
adaptive master at each tolerance; all to the scenario's stop condition (x >= 50 m).
Writes the section "Error-controlled variable step" of docs/accuracy.md (between markers that
`heactv accuracy` keeps), docs/accuracy_adaptive.json and docs/accuracy_adaptive_step.png (step size over x).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

#: the quantities of the validation study (docs/accuracy.md): the criterion
CRITERION = ["vehicle.v", "vehicle.z", "plenum.p_cushion", "electrical.soc"]
#: also reported
VARS = CRITERION + ["vehicle.x", "vehicle.slip", "vehicle.load_ratio", "electrical.E_drawn"]


def _system():
    from heactv.system.vehicle.scenario import default_system
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return default_system(estimation=False)


def run_case(case: dict) -> dict:
    """One run (a task): fixed step or adaptive; returns times, columns, steps, cost."""
    import warnings
    from heactv.system.engine.adaptive import run_adaptive
    from heactv.system.engine.run import RunOptions, make_master
    s = case["system"]
    cond = s.experiment.stop_condition
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if case["kind"] == "fixed":
            # the system's own experiment (its algorithm: Gauss-Seidel for the default scenario) at step h
            res = make_master(s, s.experiment.replace(step=case["h"]), RunOptions(record=VARS)).run()
            extra = {}
        else:
            res = run_adaptive(s, tolerance=case["tol"], h_min=case["h_min"], h_max=case["h_max"],
                               h0=case["h0"], stop_condition=cond, record=VARS)
            extra = {k: res.adaptive[k] for k in ("accepted", "rejected", "discards", "forced")}
            extra["history"] = [(t, h) for t, h, _ in res.adaptive["history"]]
    return {"case": {k: v for k, v in case.items() if k != "system"}, "status": res.status,
            "steps": res.steps, "wall_s": time.perf_counter() - t0,
            "dosteps": sum(res.dosteps.values()), "cols": {c: np.asarray(res.column(c)) for c in res.columns},
            **extra}


def errors(run: dict, ref: dict, kind: str = "max") -> dict:
    """Max (or time-RMS) of |y - y_ref| over the common time span, the reference linearly
    interpolated at the run's communication points."""
    t, tr = run["cols"]["time"], ref["cols"]["time"]
    m = t <= tr[-1]
    out = {}
    for v in VARS:
        d = np.abs(run["cols"][v][m] - np.interp(t[m], tr, ref["cols"][v]))
        if kind == "max":
            out[v] = float(np.max(d))
        else:
            tm = t[m]
            out[v] = float(np.sqrt(np.trapezoid(d * d, tm) / (tm[-1] - tm[0])))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs")
    ap.add_argument("--tolerances", default="1e-2,3e-3,1e-3")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--h-ref", type=float, default=1e-3)
    ap.add_argument("--h-fixed", type=float, default=1e-2)
    ap.add_argument("--h-max", type=float, default=0.025)
    ap.add_argument("--cache", default=None, help="folder keeping the fixed-step runs between calls")
    a = ap.parse_args(argv)
    from heactv.system.studies.sweep import run_tasks
    s = _system()
    tols = [float(x) for x in a.tolerances.split(",")]
    import pickle
    cache = Path(a.cache) if a.cache else None
    fixed_cases = [dict(kind="fixed", h=a.h_ref, system=s), dict(kind="fixed", h=a.h_fixed, system=s)]
    cached = {}
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        for i, c in enumerate(fixed_cases):
            f = cache / f"fixed_{c['h']:g}.pkl"
            if f.is_file():
                cached[i] = pickle.loads(f.read_bytes())
    cases = [c for i, c in enumerate(fixed_cases) if i not in cached]
    cases += [dict(kind="adaptive", tol=t, h_min=2e-4, h_max=a.h_max, h0=a.h_fixed, system=s) for t in tols]
    t0 = time.perf_counter()
    done = run_tasks(run_case, cases, workers=a.workers, progress=False)
    runs = [cached[i] if i in cached else done.pop(0) for i in range(2)] + done
    if cache is not None:
        for c, r in zip(fixed_cases, runs[:2]):
            if isinstance(r, dict):
                (cache / f"fixed_{c['h']:g}.pkl").write_bytes(pickle.dumps(r))
    for r in runs:
        if not isinstance(r, dict):
            print(r.error, r.traceback, file=sys.stderr)
            return 1
    wall = time.perf_counter() - t0
    ref, fixed, adapt = runs[0], runs[1], runs[2:]
    ef = errors(fixed, ref)
    efr = errors(fixed, ref, "rms")
    rows = []
    for r in adapt:
        ea = errors(r, ref)
        r["rms"] = errors(r, ref, "rms")
        rows.append((r, ea, all(r["rms"][v] <= efr[v] and ea[v] <= ef[v] for v in CRITERION)))
    out = Path(a.out)
    # figure: step size over x, with the soft patch
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for r, ea, ok in rows:
        hist = np.array(r["history"])
        x = np.interp(hist[:, 0], r["cols"]["time"], r["cols"]["vehicle.x"])
        ax.step(x, hist[:, 1] * 1e3, where="post", label=f"adaptive tol {r['case']['tol']:g} ({r['steps']} steps)")
    ax.axhline(a.h_fixed * 1e3, color="k", ls="--", lw=1, label=f"fixed {a.h_fixed * 1e3:g} ms ({fixed['steps']} steps)")
    ax.axvspan(15, 35, color="tab:brown", alpha=0.12, label="soft patch (15-35 m)")
    ax.set_yscale("log")
    ax.set_xlabel("vehicle.x [m]")
    ax.set_ylabel("communication step [ms]")
    ax.legend(fontsize=7, loc="best")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "accuracy_adaptive_step.png", dpi=110)
    # per-region step statistics
    def region_stats(r):
        hist = np.array(r["history"])
        x = np.interp(hist[:, 0], r["cols"]["time"], r["cols"]["vehicle.x"])
        reg = {"before (x < 15 m)": x < 15, "soft patch (15-35 m)": (x >= 15) & (x < 35), "after (x >= 35 m)": x >= 35}
        out = {k: (float(np.median(hist[m, 1])) if m.any() else float("nan"), int(m.sum())) for k, m in reg.items()}
        # the patch edges (a step change of the soil): the smallest accepted step within 1 m
        for k, (a, b) in {"entry edge 14-16 m: smallest": (14.0, 16.0),
                          "exit edge 34-36 m: smallest": (34.0, 36.0)}.items():
            m = (x >= a) & (x < b)
            out[k] = (float(np.min(hist[m, 1])) if m.any() else float("nan"), int(m.sum()))
        return out
    lines = ["# Adaptive (error-controlled) communication step on the default scenario", "",
             "Generated by `python -m benchmarks.adaptive_study "
             f"--tolerances {a.tolerances} --out {a.out}` (all runs in parallel on "
             f"{a.workers} dask worker processes; {wall:.0f} s).", "",
             "System: the plain default system (`default_system(estimation=False)`: truth-fed controller, "
             "6 FMUs), to the stop condition `vehicle.x >= 50`.  Reference: fixed step "
             f"{a.h_ref * 1e3:g} ms and the fixed step of the validation study, {a.h_fixed * 1e3:g} ms, both with the "
             f"system's own algorithm ({s.experiment.algorithm}).  "
             "Adaptive (Jacobi, the only algorithm it has): `heactv.system.engine.adaptive.run_adaptive` (step "
             "doubling on every connected output, "
             f"mixed test |d| <= tol + tol |y|, h_min 0.2 ms, h_max {a.h_max * 1e3:g} ms, h0 = 10 ms).  "
             "Errors: |y - y_ref| over the common time span (the reference linearly interpolated at "
             "the run's communication points): time-RMS (first table) and maximum (second table).  "
             f"Criterion ('as accurate as the fixed step'): max AND RMS error <= the fixed step's on each "
             f"quantity of the validation study ({', '.join(CRITERION)}); the others are shown for "
             "information.", "",
             "| run | macro-steps | doStep calls | wall [s] | " + " | ".join(f"RMS err {v}" for v in VARS) + " | criterion met? |",
             "|---|---|---|---|" + "---|" * len(VARS) + "---|",
             f"| fixed {a.h_fixed * 1e3:g} ms | {fixed['steps']} | {fixed['dosteps']} | {fixed['wall_s']:.1f} | "
             + " | ".join(f"{efr[v]:.3g}" for v in VARS) + " | |"]
    for r, ea, ok in rows:
        lines.append(f"| adaptive tol {r['case']['tol']:g} ({r['rejected']} rejected, {r['forced']} forced) | "
                     f"{r['steps']} | {r['dosteps']} | {r['wall_s']:.1f} | "
                     + " | ".join(f"{r['rms'][v]:.3g}" for v in VARS) + f" | {'yes' if ok else 'no'} |")
    lines += ["", "| run | macro-steps | doStep calls | wall [s] | " + " | ".join(f"max err {v}" for v in VARS)
              + " | criterion met? |",
             "|---|---|---|---|" + "---|" * len(VARS) + "---|",
             f"| reference {a.h_ref * 1e3:g} ms | {ref['steps']} | {ref['dosteps']} | {ref['wall_s']:.1f} | "
             + " | ".join("0" for _ in VARS) + " | |",
             f"| fixed {a.h_fixed * 1e3:g} ms | {fixed['steps']} | {fixed['dosteps']} | {fixed['wall_s']:.1f} | "
             + " | ".join(f"{ef[v]:.3g}" for v in VARS) + " | |"]
    for r, ea, ok in rows:
        lines.append(f"| adaptive tol {r['case']['tol']:g} ({r['rejected']} rejected, {r['forced']} forced) | "
                     f"{r['steps']} | {r['dosteps']} | {r['wall_s']:.1f} | "
                     + " | ".join(f"{ea[v]:.3g}" for v in VARS) + f" | {'yes' if ok else 'no'} |")
    lines += ["", "Median accepted step by region, and the smallest at the soft patch's edges (step count "
              "in brackets):", "",
              "| run | " + " | ".join(region_stats(adapt[0])) + " |",
              "|---|" + "---|" * len(region_stats(adapt[0]))]
    for r, _, _ in rows:
        st = region_stats(r)
        lines.append(f"| tol {r['case']['tol']:g} | " + " | ".join(f"{h * 1e3:.3g} ms ({n})" for h, n in st.values()) + " |")
    good = [(r, ea) for r, ea, ok in rows if ok]
    lines += ["", "![step size over x](accuracy_adaptive_step.png)", ""]
    if good:
        best = min(good, key=lambda p: p[0]["steps"])[0]
        lines.append(f"**Result**: at tolerance {best['case']['tol']:g} the adaptive run is at least as accurate "
                     f"(max and RMS error on {', '.join(CRITERION)}) as the fixed {a.h_fixed * 1e3:g} ms step with {best['steps']} macro-steps "
                     f"instead of {fixed['steps']} ({fixed['steps'] / best['steps']:.2f}x fewer); it makes "
                     f"{best['dosteps']} doStep calls (3 per FMU and accepted step, plus rejections) against "
                     f"{fixed['dosteps']}.")
    else:
        lines.append("**Result**: no tolerance of this study reached the fixed-step error on every variable.")
    # the study is a section of docs/accuracy.md (between markers that `heactv accuracy` keeps)
    from heactv.system.studies.accuracy import replace_adaptive_block
    section = ["## Error-controlled variable step", ""] + lines[2:]
    doc = out / "accuracy.md"
    doc.write_text(replace_adaptive_block(doc.read_text() if doc.exists() else "# Co-simulation accuracy\n",
                                          "\n".join(section)))
    (out / "accuracy_adaptive.json").write_text(json.dumps(
        {"fixed": {"steps": fixed["steps"], "errors": ef},
         "fixed_rms": efr,
        "adaptive": [{"tol": r["case"]["tol"], "steps": r["steps"], "rejected": r["rejected"],
                      "errors": ea, "rms": r["rms"]} for r, ea, _ in rows]}, indent=1))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
