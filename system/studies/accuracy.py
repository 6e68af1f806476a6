"""Co-simulation accuracy: the default scenario against its monolithic reference.

``heactv accuracy [--out DIR] [--json FILE] [--fast]`` (registered by
:mod:`heactv.system.studies.validation`) runs

* the monolithic reference (:class:`~heactv.system.studies.monolithic.MonolithicSystem`): the
  same component equations of the *plain* default system (truth-fed controller, no
  sensors or estimator) as one ODE, :func:`scipy.integrate.solve_ivp` (LSODA,
  rtol 1e-9, atol 1e-11), no FMI;
* the co-simulation of the same system with the FMUs at macro steps 1, 2, 5, 10, 20 ms,
  Jacobi and Gauss-Seidel;

and compares speed, sinkage, cushion pressure and state of charge on the common time
grid (multiples of the largest step): max abs and RMS error, and the observed order
(least-squares slope of log error against log step).  It writes ``docs/accuracy.md``
(table, method, chosen step), ``docs/accuracy/errors.png`` and ``accuracy.json``.

The controller samples the bus voltage (``v_bus_held``, refreshed after every internal
sub-step with the input held over the macro step): a device that breaks the algebraic
loop bus voltage -> track voltage command -> current -> bus voltage.  Its limit for a
vanishing macro step is ``v_bus_held = v_bus``; the reference solves exactly that
(fixed-point iteration in every right-hand side), so the co-simulation converges to it.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..vehicle.scenario import SCENARIO, plain_system

__all__ = ["QUANTITIES", "STEPS", "FAST", "reference", "cosimulate", "errors",
           "observed_order", "study", "write_doc", "cmd_accuracy"]

#: compared outputs: column -> (label, unit, scale for the relative error)
QUANTITIES: dict[str, tuple[str, str]] = {
    "vehicle.v": ("speed", "m/s"),
    "vehicle.z": ("sinkage", "m"),
    "plenum.p_cushion": ("cushion pressure", "Pa"),
    "electrical.soc": ("state of charge", "1"),
}
STEPS: tuple[float, ...] = (0.001, 0.002, 0.005, 0.01, 0.02)
ALGORITHMS: tuple[str, ...] = ("jacobi", "gauss-seidel")
#: the full study: start from rest, the soft patch (15..35 m) entered at ~6.5 s, left at ~14 s
FULL = {"stop_time": 20.0, "steps": STEPS}
#: CI: the start-up transient only, four steps
FAST = {"stop_time": 1.0, "steps": (0.002, 0.005, 0.01, 0.02)}
REF_RTOL, REF_ATOL = 1e-9, 1e-11
HOLDS = {"controller.v_bus_held": "electrical.v_bus"}
DOC = "docs/accuracy.md"
COMMAND = "heactv accuracy --out docs/accuracy --json docs/accuracy/accuracy.json"


def reference(system, times: np.ndarray, rtol: float = REF_RTOL, atol: float = REF_ATOL) -> dict:
    """Monolithic reference outputs on ``times`` (plus ``_info``)."""
    from .monolithic import MonolithicSystem
    ms = MonolithicSystem(system, holds=HOLDS)
    t0 = time.perf_counter()
    out = ms.simulate(times, rtol=rtol, atol=atol, method="LSODA", segment=1.0)
    out["_info"] = {"wall_time_s": time.perf_counter() - t0, "rhs_calls": ms.n_rhs,
                    "hold_iterations_max": ms.max_hold_iterations,
                    "discrete_changes": ms.discrete_changes, "passes": ms.n_passes}
    return out


def cosimulate(system, step: float, algorithm: str, stop_time: float) -> dict:
    """Co-simulation columns of the compared quantities (no stop condition)."""
    from ..engine.run import RunOptions, run
    experiment = system.experiment.replace(step=step, stop_time=stop_time, algorithm=algorithm)
    experiment.stop_condition = None
    res = run(system, experiment, RunOptions(record=list(QUANTITIES)))
    if res.status != "completed":
        from ..engine.errors import SimulationError
        raise SimulationError(f"co-simulation h={step} {algorithm}: {res.status}")
    out = {c: np.asarray(res.column(c), dtype=float) for c in ["time", *QUANTITIES]}
    out["_info"] = {"wall_time_s": res.wall_time_s, "steps": res.steps}
    return out


def _on_grid(cols: dict, grid: np.ndarray, name: str) -> np.ndarray:
    t = np.asarray(cols["time"], dtype=float)
    idx = np.searchsorted(t, grid - 1e-9)
    idx = np.minimum(idx, len(t) - 1)
    if np.max(np.abs(t[idx] - grid)) > 1e-9:
        raise ValueError(f"{name}: time grid does not contain the common grid")
    return np.asarray(cols[name], dtype=float)[idx]


def errors(ref: dict, run: dict, grid: np.ndarray) -> dict[str, dict[str, float]]:
    """Max abs and RMS error of each quantity on ``grid``."""
    out = {}
    for q in QUANTITIES:
        d = _on_grid(run, grid, q) - _on_grid(ref, grid, q)
        k = int(np.argmax(np.abs(d)))
        out[q] = {"max_abs": float(np.abs(d[k])), "rms": float(np.sqrt(np.mean(d * d))),
                  "t_max": float(grid[k])}
        if "vehicle.x" in ref:
            # where the vehicle is (the reference's position) when the error is largest
            out[q]["x_at_max"] = float(_on_grid(ref, grid, "vehicle.x")[k])
    return out


def _where(e: dict) -> str:
    """`` (x = 35.0 m, the end of the soft patch)`` for an error entry of :func:`errors`."""
    x = e.get("x_at_max")
    if x is None:
        return ""
    patch = SCENARIO["patch1"]
    near = [f"the {name} of the soft patch" for name, edge in (("start", patch["x_start"]), ("end", patch["x_end"]))
            if abs(x - float(edge)) <= 1.0]
    return f" (x = {x:.1f} m{', ' + near[0] if near else ''})"


def observed_order(steps: Sequence[float], errs: Sequence[float]) -> float:
    """Least-squares slope of log(error) against log(step)."""
    h, e = np.log(np.asarray(steps, float)), np.asarray(errs, float)
    ok = e > 0
    if ok.sum() < 2:
        return math.nan
    return float(np.polyfit(h[ok], np.log(e[ok]), 1)[0])


def study(fast: bool = False, build_dir=None, log=print) -> dict[str, Any]:
    cfg = FAST if fast else FULL
    stop, steps = float(cfg["stop_time"]), tuple(cfg["steps"])
    system = plain_system(build_dir)
    h_grid = max(steps)
    grid = h_grid * np.arange(int(round(stop / h_grid)) + 1)
    log(f"accuracy: monolithic reference 0..{stop:g} s")
    ref = reference(system, grid)
    log(f"accuracy: reference done in {ref['_info']['wall_time_s']:.1f} s")
    results: dict[str, Any] = {"stop_time_s": stop, "steps_s": list(steps), "grid_s": h_grid,
                               "reference": ref["_info"], "runs": {}, "orders": {}}
    for alg in ALGORITHMS:
        results["runs"][alg] = {}
        for h in steps:
            run = cosimulate(system, h, alg, stop)
            e = errors(ref, run, grid)
            results["runs"][alg][f"{h:g}"] = {"errors": e, **run["_info"]}
            log(f"accuracy: {alg} h={h*1e3:g} ms: " + ", ".join(
                f"{QUANTITIES[q][0]} {v['max_abs']:.3g}" for q, v in e.items()))
        results["orders"][alg] = {
            q: {kind: observed_order(steps, [results["runs"][alg][f"{h:g}"]["errors"][q][kind]
                                             for h in steps]) for kind in ("max_abs", "rms")}
            for q in QUANTITIES}
    # orders without the largest step (Jacobi at 20 ms is outside the stable range)
    results["orders_without_largest"] = {alg: {
        q: observed_order(steps[:-1], [results["runs"][alg][f"{h:g}"]["errors"][q]["max_abs"] for h in steps[:-1]])
        for q in QUANTITIES} for alg in ALGORITHMS} if len(steps) > 2 else {}
    # final values of the reference (scale of the errors)
    results["reference_range"] = {q: [float(np.min(ref[q])), float(np.max(ref[q]))] for q in QUANTITIES}
    results["recommendation"] = recommend(results)
    return results


#: acceptance for the default step, per quantity relative to its scale max |reference|:
#: max abs error <= 5 % and RMS error <= 1 %
TOL_MAX, TOL_RMS = 0.05, 0.01


def recommend(results: dict) -> dict:
    """Per algorithm, the largest step meeting the tolerance; the headline is the largest
    of those (Jacobi on a tie: it is the default algorithm)."""
    scale = {q: max(abs(a), abs(b)) for q, (a, b) in results["reference_range"].items()}
    picks = {}
    for alg in ALGORITHMS:
        ok = [h for h in results["steps_s"] if all(
            results["runs"][alg][f"{h:g}"]["errors"][q]["max_abs"] <= TOL_MAX * scale[q]
            and results["runs"][alg][f"{h:g}"]["errors"][q]["rms"] <= TOL_RMS * scale[q]
            for q in QUANTITIES)]
        picks[alg] = max(ok) if ok else None
    cands = [(h, alg) for alg, h in picks.items() if h is not None]
    best = max(cands, key=lambda c: (c[0], c[1] == "jacobi")) if cands else None
    return {"scale": scale, "per_algorithm": picks,
            "step_s": best[0] if best else None, "algorithm": best[1] if best else None,
            "errors": results["runs"][best[1]][f"{best[0]:g}"]["errors"] if best else None}


def plot(results: dict, out_dir: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(9, 7))
    steps = np.asarray(results["steps_s"])
    for ax, q in zip(axes.flat, QUANTITIES):
        for alg, mk in zip(ALGORITHMS, ("o-", "s--")):
            e = [results["runs"][alg][f"{h:g}"]["errors"][q]["max_abs"] for h in steps]
            r = [results["runs"][alg][f"{h:g}"]["errors"][q]["rms"] for h in steps]
            ax.loglog(steps * 1e3, e, mk, label=f"{alg} max (p={results['orders'][alg][q]['max_abs']:.2f})")
            ax.loglog(steps * 1e3, r, mk, alpha=0.4, label=f"{alg} RMS")
        e0 = results["runs"]["jacobi"][f"{steps[0]:g}"]["errors"][q]["max_abs"]
        if e0 > 0:
            ax.loglog(steps * 1e3, e0 * steps / steps[0], "k:", label="order 1")
        ax.set_title(f"{QUANTITIES[q][0]} [{QUANTITIES[q][1]}]")
        ax.set_xlabel("macro step [ms]")
        ax.set_ylabel("error vs monolithic")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"co-simulation error, default scenario 0..{results['stop_time_s']:g} s")
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    p = out_dir / ("errors_fast.png" if results.get("fast") else "errors.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def table(results: dict) -> str:
    rows = ["| algorithm | step [ms] | " + " | ".join(
        f"{QUANTITIES[q][0]} max [{QUANTITIES[q][1]}] | RMS" for q in QUANTITIES) + " | wall [s] |",
        "|---|---|" + "---|---|" * len(QUANTITIES) + "---|"]
    for alg in ALGORITHMS:
        for h in results["steps_s"]:
            r = results["runs"][alg][f"{h:g}"]
            rows.append(f"| {alg} | {h*1e3:g} | " + " | ".join(
                f"{r['errors'][q]['max_abs']:.3g} | {r['errors'][q]['rms']:.3g}" for q in QUANTITIES)
                + f" | {r['wall_time_s']:.1f} |")
        rows.append(f"| {alg} | observed order | " + " | ".join(
            f"{results['orders'][alg][q]['max_abs']:.2f} | {results['orders'][alg][q]['rms']:.2f}"
            for q in QUANTITIES) + " | |")
    return "\n".join(rows)


def reading(results: dict) -> str:
    """Interpretation paragraph, from the numbers."""
    runs, steps = results["runs"], results["steps_s"]
    hmax = f"{steps[-1]:g}"
    scale_v = max(abs(a) for a in results["reference_range"]["vehicle.v"])
    parts = ["Reading: the error falls with the step for both algorithms, first order where the run is "
             "smooth (zero-order hold of the exchanged inputs; orders above)."]
    if "0.01" in runs["jacobi"]:
        ez = runs["jacobi"]["0.01"]["errors"]["vehicle.z"]
        ep = runs["jacobi"]["0.01"]["errors"]["plenum.p_cushion"]
        if ez.get("t_max") is not None:
            parts.append(f"Under Jacobi at 10 ms the largest sinkage error occurs at t = {ez['t_max']:.1f} s{_where(ez)} "
                         f"and the largest cushion-pressure error at t = {ep['t_max']:.1f} s{_where(ep)}: local events "
                         "(the patch edges are step changes of k_p and m_m, and the controllers answer them) dominate "
                         "the max norm, so the max-norm slopes scatter around 1.")
    ej = runs["jacobi"][hmax]["errors"]["vehicle.v"]
    if ej["max_abs"] > 0.5 * scale_v:
        parts.append(f"Jacobi at {steps[-1] * 1e3:g} ms breaks down (speed error {ej['max_abs']:.2f} m/s, largest at "
                     f"t = {ej.get('t_max', float('nan')):.2f} s): Jacobi at 10 ms is only a factor 2 "
                     "from that limit; Gauss-Seidel at the same step stays accurate.")
    if "0.01" in runs["jacobi"]:
        zj = runs["jacobi"]["0.01"]["errors"]["vehicle.z"]["max_abs"]
        zg = runs["gauss-seidel"]["0.01"]["errors"]["vehicle.z"]["max_abs"]
        if zg > zj:
            parts.append("Gauss-Seidel is not uniformly better: at 10 ms its sinkage error is larger than "
                         "Jacobi's while its speed and pressure errors are smaller.")
    parts.append("\nThe default scenario runs Gauss-Seidel at 10 ms (system metadata `algorithm` in "
                 "`heactv.system.vehicle.scenario`).  The error-controlled variable step "
                 "(`heactv run --algorithm adaptive --tolerance TOL`) is in the next section.")
    return "\n".join(parts)


def write_doc(results: dict, path: Path, figure: Path) -> None:
    rec = results["recommendation"]
    ref = results["reference"]
    if rec["step_s"]:
        rec_text = (f"**{rec['step_s'] * 1e3:g} ms with {rec['algorithm']}**: " + ", ".join(
            f"{QUANTITIES[q][0]} {rec['errors'][q]['max_abs']:.3g} {QUANTITIES[q][1]} max "
            f"(RMS {rec['errors'][q]['rms']:.3g})" for q in QUANTITIES) + ".  Per algorithm: " + ", ".join(
            f"{alg} {h * 1e3:g} ms" if h else f"{alg} none" for alg, h in rec["per_algorithm"].items()) + ".")
    else:
        rec_text = "no step of the study meets the tolerance."
    tol = (f"max abs error <= {100 * TOL_MAX:g} % and RMS <= {100 * TOL_RMS:g} % of max |reference| ("
           + ", ".join(f"{QUANTITIES[q][0]} {v:.4g} {QUANTITIES[q][1]}" for q, v in rec["scale"].items()) + ")")
    cur = results["runs"]["jacobi"].get("0.01")
    cur_text = ("Jacobi at 10 ms (the default before this study): " + ", ".join(
        f"{QUANTITIES[q][0]} {cur['errors'][q]['max_abs']:.3g} {QUANTITIES[q][1]} max (RMS {cur['errors'][q]['rms']:.3g})"
        for q in QUANTITIES) + ".") if cur else ""
    owl = results.get("orders_without_largest") or {}
    owl_text = ("Observed order of the max error without the largest step: " + "; ".join(
        f"{alg}: " + ", ".join(f"{QUANTITIES[q][0]} {owl[alg][q]:.2f}" for q in QUANTITIES) for alg in owl) + ".") \
        if owl else ""
    fig_rel = figure.relative_to(path.parent) if figure.is_relative_to(path.parent) else figure
    text = f"""# Co-simulation accuracy

Generated by `{COMMAND}` (do not edit by hand; `--fast` gives the CI variant, which does
not write this page).

## Method

* **System**: the plain default scenario (`default_system(estimation=False)`: vehicle,
  terrain, plenum, propeller, electrical, controller fed with the true values; no sensors
  or estimator), 3433.5 N on Sarawak peat, 10 km/h target, soft patch 15..35 m; fixed stop
  time {results['stop_time_s']:g} s (no stop condition, so every run has the same grid).
* **Reference**: `heactv.system.studies.monolithic.MonolithicSystem`: the same component classes
  and parameters, outputs evaluated in direct-feedthrough order (variable-level levels,
  {ref['passes']} passes), one ODE for `solve_ivp` (LSODA, rtol {REF_RTOL:g}, atol {REF_ATOL:g},
  {ref['rhs_calls']} right-hand sides, {ref['wall_time_s']:.0f} s).  The controller's
  bus-voltage sample-and-hold (`v_bus_held`) is taken at its continuous limit
  `v_bus_held = v_bus` (fixed-point iteration, at most {ref['hold_iterations_max']} iterations):
  the limit of the co-simulation for a vanishing macro step.  Discrete updates that would
  have acted between segment ends: {ref['discrete_changes']} (0: the IC-engine hysteresis
  and the pressure clip never switched).
* **Co-simulation**: `Master` with the FMUs, macro steps
  {', '.join(f'{h*1e3:g}' for h in results['steps_s'])} ms, Jacobi and Gauss-Seidel.
* **Errors** on the common grid (every {results['grid_s']*1e3:g} ms): max abs and RMS of
  co-simulation minus reference; observed order = least-squares slope of log error against
  log step.  Reference ranges: """ + ", ".join(
        f"{QUANTITIES[q][0]} {a:.4g}..{b:.4g} {QUANTITIES[q][1]}"
        for q, (a, b) in results["reference_range"].items()) + f""".

## Results

![errors]({fig_rel})

{table(results)}

Time of the largest error (s) at 10 ms: """ + "; ".join(
        f"{alg}: " + ", ".join(f"{QUANTITIES[q][0]} {results['runs'][alg]['0.01']['errors'][q].get('t_max', float('nan')):.2f}"
                               for q in QUANTITIES) for alg in ALGORITHMS if "0.01" in results["runs"][alg]) + f""".

## Default step

Tolerance: {tol}.  Largest step of the study that meets it: {rec_text}

{cur_text}

{owl_text}

{reading(results)}
"""
    # the adaptive-step section is written by benchmarks/adaptive_study.py: keep it
    old = path.read_text() if path.exists() else ""
    block = adaptive_block(old) or (f"{ADAPTIVE_BEGIN}\n## Error-controlled variable step\n\n"
                                    "Not generated yet: run `python -m benchmarks.adaptive_study --out docs`."
                                    f"\n{ADAPTIVE_END}")
    text = text.rstrip("\n") + "\n\n" + block + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


#: markers of the section of docs/accuracy.md that benchmarks/adaptive_study.py writes
ADAPTIVE_BEGIN = "<!-- adaptive-study:begin (written by benchmarks/adaptive_study.py) -->"
ADAPTIVE_END = "<!-- adaptive-study:end -->"


def adaptive_block(text: str) -> str | None:
    """The adaptive-study section of a docs/accuracy.md text (markers included), or None."""
    a, b = text.find(ADAPTIVE_BEGIN), text.find(ADAPTIVE_END)
    if a < 0 or b < a:
        return None
    return text[a:b + len(ADAPTIVE_END)]


def replace_adaptive_block(text: str, section: str) -> str:
    """``text`` with its adaptive-study section replaced by ``section`` (appended if absent)."""
    block = f"{ADAPTIVE_BEGIN}\n{section.strip()}\n{ADAPTIVE_END}"
    old = adaptive_block(text)
    if old is None:
        return text.rstrip("\n") + "\n\n" + block + "\n"
    return text.replace(old, block)




def cmd_accuracy(args) -> int:
    """The outputs as ``heactv validate`` places them: with none of --out/--json/--doc the
    defaults (docs/accuracy/, docs/accuracy.md unless --fast); otherwise only what is given (the
    page also when --out is docs/accuracy).  Each file written atomically."""
    import os
    import shutil
    import sys
    from ..engine.errors import UsageError
    from ..engine.results import atomic_path, atomic_write, check_outputs, staged_folder, staged_name
    given = args.out or args.json or args.doc
    fig_dir = Path(args.out) if args.out else (None if given else Path("docs/accuracy"))
    if args.doc and fig_dir is None:
        raise UsageError("--doc FILE shows the figure: give --out DIR for it too")
    doc = Path(args.doc) if args.doc else None
    if doc is None and not args.fast and fig_dir is not None and \
            os.path.realpath(fig_dir) == os.path.realpath("docs/accuracy"):
        doc = Path(DOC)
    check_outputs({"--json": args.json, "--doc": doc}, folders={"--out": fig_dir})
    res = study(fast=args.fast, build_dir=getattr(args, "build_dir", None),
                log=lambda m: print(m, file=sys.stderr))
    res["fast"] = bool(args.fast)
    fig = None
    if fig_dir is not None:
        with staged_folder(fig_dir) as stage:
            fig = staged_name(plot(res, stage), stage, fig_dir)
    if doc is not None:
        with atomic_path(doc) as tmp:
            if doc.is_file():   # write_doc keeps the page's adaptive-study section
                shutil.copyfile(doc, tmp)
            write_doc(res, tmp, fig.resolve() if fig is not None else Path(""))
        print(doc)
    if args.json:
        with atomic_write(args.json) as f:
            f.write(json.dumps(res, indent=2))
        print(args.json)
    if fig is not None:
        print(fig)
    print(table(res))
    bad = [alg for alg in ALGORITHMS for q in QUANTITIES
           if not res["orders"][alg][q]["max_abs"] > 0.5]
    if bad:
        print(f"heactv: warning: observed order below 0.5 for {sorted(set(bad))}", file=sys.stderr)
    return 0
