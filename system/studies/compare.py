"""``heactv compare SYSTEM --replace component=PATH.fmu``: a validation report of an FMU swap.

Runs the system as it is (the *baseline*) and with the swap (the *swapped* system), both
through the caller's run recipe (:func:`swap_report`'s ``run``: for ``heactv compare`` the
CLI's, i.e. the engine's :func:`~heactv.system.engine.run.make_master` with the command
line's experiment changes, progress and signal handling), and reports

* the run summaries and their differences (terminal and ``compare.json``);
* a per-signal difference table of every recorded column common to both result CSVs
  (:func:`signal_differences`): max absolute difference, max relative difference, the
  times of both maxima and the RMS difference, on the common time grid (the overlap of the
  two runs, which may stop at different times), sorted by relative difference: the top
  ``--top`` rows in the terminal, all in ``compare.json``;
* overlay plots (baseline solid, swapped dashed) with a difference panel (swapped -
  baseline) per plot group: ``compare_time.png``, ``compare_distance.png``.

Before anything runs, both systems are checked (:func:`~heactv.system.engine.checks.check_system`)
and searched for algebraic loops (:func:`~heactv.system.engine.graph.find_algebraic_loops`):
a loop stops the command with one line naming it and ``--iterate-loops`` (exit 2), unless
``--iterate-loops`` is given (or the system's experiment iterates loops), in which case the
loop is iterated and stderr says so.  See docs/compare.md.
"""
from __future__ import annotations

import json
import signal
import sys
from ..engine.console import text_table
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

__all__ = ["DEFAULT_TOP", "REL_FLOOR_FRACTION", "add_arguments", "check_loops", "align",
           "signal_differences", "difference_table", "summary_differences", "RunOutcome", "swap_report"]

#: rows of the difference table printed by default
DEFAULT_TOP = 20
#: relative difference = |swapped - baseline| / max(|baseline|, |swapped|, floor) with
#: floor = REL_FLOOR_FRACTION * (the baseline signal's range, max - min, on the overlap)
REL_FLOOR_FRACTION = 0.1


def add_arguments(parser) -> None:
    """The compare-only options (the run options are the CLI's)."""
    parser.add_argument("--top", type=int, default=DEFAULT_TOP, metavar="N",
                        help=f"rows of the difference table to print (default {DEFAULT_TOP}; 0: all; "
                             f"compare.json has all)")


# ----------------------------------------------------------------------------------------
# before running: the system checks and algebraic loops
# ----------------------------------------------------------------------------------------
def check_loops(system, where: str, iterate: bool) -> list[str]:
    """Check ``system`` (connections, parameters) and return its algebraic loops as text.

    Raises
    ------
    UsageError
        One line naming the loop(s) and ``--iterate-loops``, when there is a loop and
        ``iterate`` is false.
    """
    from ..engine.checks import check_system
    from ..engine.errors import UsageError
    from ..engine.fmu import load_system_fmus
    from ..engine.graph import find_algebraic_loops, loop_text
    fmus = load_system_fmus(system)
    check_system(system, fmus, iterate_loops=True, warn=False)  # everything but the loops
    loops = [loop_text(lp) for lp in find_algebraic_loops(system, fmus)]
    if loops and not iterate:
        raise UsageError(f"{where}: algebraic loop of direct feedthrough: {'; '.join(loops)}; "
                         f"give --iterate-loops to iterate it (nothing was run)")
    return loops


# ----------------------------------------------------------------------------------------
# the difference table
# ----------------------------------------------------------------------------------------
def align(baseline: Mapping[str, Any], swapped: Mapping[str, Any]
          ) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray], dict[str, Any]]:
    """Both runs on the common time grid: the baseline's communication points inside the
    overlap ``[max(start), min(end)]`` of the two runs.  The swapped values are taken at the
    same points when its run has them (the same step: the usual case), else linearly
    interpolated onto them (e.g. the adaptive algorithm's own steps).

    Returns ``(grid, baseline_columns, swapped_columns, info)`` over the columns (other than
    ``time``) both record, in the baseline's order; ``info`` says what grid was used.
    """
    ta = np.asarray(baseline.get("time", []), dtype=float)
    tb = np.asarray(swapped.get("time", []), dtype=float)
    columns = [c for c in baseline if c != "time" and c in swapped]
    info: dict[str, Any] = {
        "baseline_span_s": [float(ta[0]), float(ta[-1])] if len(ta) else None,
        "swapped_span_s": [float(tb[0]), float(tb[-1])] if len(tb) else None,
        "overlap_s": None, "points": 0, "interpolated": False,
        "only_baseline": [c for c in baseline if c != "time" and c not in swapped],
        "only_swapped": [c for c in swapped if c != "time" and c not in baseline],
    }
    empty = np.zeros(0)
    if not len(ta) or not len(tb):
        return empty, {c: empty for c in columns}, {c: empty for c in columns}, info
    lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    if hi < lo:
        return empty, {c: empty for c in columns}, {c: empty for c in columns}, info
    ia = (ta >= lo) & (ta <= hi)
    ib = (tb >= lo) & (tb <= hi)
    grid = ta[ia]
    same = bool(np.array_equal(tb[ib], grid))
    a = {c: np.asarray(baseline[c], dtype=float)[ia] for c in columns}
    if same:
        b = {c: np.asarray(swapped[c], dtype=float)[ib] for c in columns}
    else:
        b = {c: np.interp(grid, tb, np.asarray(swapped[c], dtype=float)) for c in columns}
    info.update(overlap_s=[float(lo), float(hi)], points=int(len(grid)), interpolated=not same)
    return grid, a, b, info


def _row(name: str, t: np.ndarray, a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    finite = np.isfinite(a) & np.isfinite(b)
    row: dict[str, Any] = {"signal": name, "max_abs": None, "t_max_abs": None, "max_rel": None,
                           "t_max_rel": None, "rms": None, "baseline_range": None,
                           "points": int(finite.sum()), "nonfinite_points": int((~finite).sum())}
    if not finite.any():
        return row
    t, a, b = t[finite], a[finite], b[finite]
    d = np.abs(b - a)
    span = float(np.max(a) - np.min(a))
    denom = np.maximum(np.maximum(np.abs(a), np.abs(b)), REL_FLOOR_FRACTION * span)
    rel = np.divide(d, denom, out=np.zeros_like(d), where=denom > 0)  # 0/0 (both 0): no difference
    k, j = int(np.argmax(d)), int(np.argmax(rel))
    row.update(max_abs=float(d[k]), t_max_abs=float(t[k]) if d[k] > 0 else None,
               max_rel=float(rel[j]), t_max_rel=float(t[j]) if rel[j] > 0 else None,
               rms=float(np.sqrt(np.mean(d * d))), baseline_range=span)
    return row


def signal_differences(baseline: Mapping[str, Any], swapped: Mapping[str, Any]
                       ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """One row per column common to both runs (:func:`align`), sorted by ``max_rel``
    (largest first; ties by ``max_abs``, then the recorded order; signals without a finite
    point last), and the grid ``info``.

    Each row: ``signal``, ``max_abs`` = max |swapped - baseline| and its time ``t_max_abs``,
    ``max_rel`` = max of |swapped - baseline| / max(|baseline|, |swapped|, floor) and its time
    ``t_max_rel`` (times None when the difference is 0 throughout), ``rms`` = RMS of the
    difference, ``baseline_range`` (max - min of the baseline: floor =
    :data:`REL_FLOOR_FRACTION` times it), ``points`` compared and ``nonfinite_points``
    left out (a non-finite value in either run).
    """
    grid, a, b, info = align(baseline, swapped)
    rows = [_row(c, grid, a[c], b[c]) for c in a]
    order = sorted(range(len(rows)), key=lambda i: (rows[i]["max_rel"] is None,
                                                    -(rows[i]["max_rel"] or 0.0),
                                                    -(rows[i]["max_abs"] or 0.0), i))
    info["rel_floor"] = f"{REL_FLOOR_FRACTION:g} * baseline range (max - min on the overlap)"
    return [rows[i] for i in order], info


def _g(v: Any) -> str:
    return "-" if v is None else f"{v:.4g}"


def difference_table(rows: Sequence[Mapping[str, Any]], top: int | None = DEFAULT_TOP) -> str:
    """The first ``top`` rows (all when ``top`` is None or <= 0) as a text table."""
    shown = list(rows) if not top or top <= 0 else list(rows)[:top]
    table = [("signal", "max rel", "t [s]", "max |diff|", "t [s]", "RMS diff")]
    table += [(r["signal"], _g(r["max_rel"]), _g(r["t_max_rel"]), _g(r["max_abs"]), _g(r["t_max_abs"]),
               _g(r["rms"])) for r in shown]
    return text_table(table, "<>>>>>")


def summary_differences(summaries: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """swapped - baseline of each numeric summary quantity (None for the others)."""
    out = {}
    for k in summaries["baseline"]:
        a, b = summaries["baseline"].get(k), summaries["swapped"].get(k)
        numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in (a, b))
        out[k] = (b - a) if numeric else None
    return out


def _grid_text(info: Mapping[str, Any]) -> str:
    if info["overlap_s"] is None:
        return "no common time span: nothing to compare"
    lo, hi = info["overlap_s"]
    ba, sw = info["baseline_span_s"], info["swapped_span_s"]
    text = f"compared on the overlap t = {lo:g} .. {hi:g} s ({info['points']} points"
    text += ", swapped interpolated onto the baseline's times)" if info["interpolated"] else ")"
    if ba != sw:
        text += f"; the runs differ in span: baseline {ba[0]:g} .. {ba[1]:g} s, swapped {sw[0]:g} .. {sw[1]:g} s"
    return text


# ----------------------------------------------------------------------------------------
# the report
# ----------------------------------------------------------------------------------------
@dataclass
class RunOutcome:
    """What the caller's run recipe returns for one system (see :func:`swap_report`)."""
    result: Any                       # the engine's RunResult
    error: str | None = None          # the failure message of a failed run
    summary: dict[str, Any] = field(default_factory=dict)
    interrupted_by: int | None = None  # the signal that interrupted the run


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def swap_report(systems: Mapping[str, Any], replaces: Sequence[tuple[str, str]], out_dir: Path,
                run: Callable[[Any, Path], RunOutcome], *, experiment_changes: Mapping[str, Any] | None = None,
                top: int | None = DEFAULT_TOP) -> int:
    """Check, run and compare ``systems`` = ``{"baseline": ..., "swapped": ...}``; print the report,
    write ``compare.json`` and the plots in ``out_dir``; return the exit status.

    ``run(system, csv_path)`` runs one system (the caller's run recipe: the CLI's, with its
    experiment changes, progress and signal handling) and returns a :class:`RunOutcome`;
    ``experiment_changes`` are the changes it applies (:meth:`Experiment.replace`), read here for
    ``iterate_loops`` only.  Exit status: 0; 1 a run failed (the comparison is still
    written); 128 + signal number when interrupted (no comparison).

    Raises
    ------
    UsageError
        An algebraic loop without loop iteration, before anything runs (:func:`check_loops`).
    """
    changes = dict(experiment_changes or {})
    swap_text = " ".join(f"--replace {c}={p}" for c, p in replaces)
    loops = {}
    for label, system in systems.items():
        iterate = system.experiment.replace(**changes).iterate_loops
        where = swap_text if label == "swapped" else f"the baseline system {system.source or system.name}"
        loops[label] = check_loops(system, where, iterate)
        if loops[label]:
            why = "--iterate-loops" if changes.get("iterate_loops") else "the system's experiment"
            print(f"heactv: {label}: iterating the algebraic loop {'; '.join(loops[label])} ({why})",
                  file=sys.stderr)
    from ..engine.results import read_csv
    from ..vehicle.plots import plot_results
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summaries, datasets, status = {}, {}, {}
    code = 0
    for label, system in systems.items():
        csv_path = out_dir / f"{label}.csv"
        outcome = run(system, csv_path)
        res = outcome.result
        summaries[label] = dict(outcome.summary)
        status[label] = res.status
        if outcome.error:
            summaries[label]["reason"] = outcome.error
            print(f"heactv: {label} run failed: {outcome.error}", file=sys.stderr)
            code = 1
        if res.status == "interrupted":
            print(f"heactv: {label} run interrupted at t={res.end_time:g} s; results kept in {csv_path}",
                  file=sys.stderr)
            return 128 + int(outcome.interrupted_by or signal.SIGINT)
        datasets[label] = read_csv(csv_path) if csv_path.is_file() else {}

    diff = summary_differences(summaries)
    print(f"{'quantity':<30} {'baseline':>14} {'swapped':>14} {'difference':>14}")
    for k in summaries["baseline"]:
        print(f"{k:<30} {_fmt(summaries['baseline'].get(k)):>14} "
              f"{_fmt(summaries['swapped'].get(k)):>14} {_fmt(diff[k]):>14}")
    rows, info = signal_differences(datasets["baseline"], datasets["swapped"])
    print()
    print(f"signals: {len(rows)} common to both runs, {_grid_text(info)}; relative difference = "
          f"|diff| / max(|baseline|, |swapped|, {REL_FLOOR_FRACTION:g} * baseline range)")
    if rows:
        shown = len(rows) if not top or top <= 0 else min(top, len(rows))
        print(f"the {shown} largest by relative difference (all {len(rows)} in compare.json):")
        print(difference_table(rows, top))
    report = {"replace": dict(replaces), "status": status, "loops": loops,
              "summaries": summaries, "difference": diff, "comparison": info, "signals": rows}
    (out_dir / "compare.json").write_text(json.dumps(report, indent=2) + "\n")
    print(out_dir / "compare.json")
    if datasets["baseline"] and datasets["swapped"]:
        grid, a, b, _ = align(datasets["baseline"], datasets["swapped"])
        delta = {"time": grid, **{c: b[c] - a[c] for c in a}}
        if "vehicle.x" in a:
            delta["vehicle.x"] = a["vehicle.x"]  # the distance axis of the difference panels
        for f in plot_results(datasets, out_dir, prefix="compare_", difference=delta,
                              difference_label="swapped - baseline",
                              fallback=[r["signal"] for r in rows]):
            print(f)
    return code
