"""``heactv`` command line: build FMUs, inspect, run, export SSP, compare, plot.

Bad input (missing file, not a zip, invalid SSD, unknown component or variable,
non-numeric value, step <= 0, stop <= start) prints ONE line on stderr naming what and
where and exits with status 2 (a traceback only with ``--debug``).  A failed simulation
exits with 1 (status "failed" in the summary, the results kept); SIGINT/SIGTERM during a
run flushes and closes the results and exits with 130 (status "interrupted").
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from ..components.errors import HeactvError
from .engine.run import isolate_option
from .engine.errors import ParameterValueError, SimulationError, UsageError

__all__ = ["main"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2
        self.exit(EXIT_USAGE, f"heactv: error: {message}\n")


# ----------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------
def _parse_value(text: str, where: str) -> Any:
    s = text.strip()
    if s.lower() in ("true", "false"):
        return s.lower() == "true"
    try:
        v = float(s)
    except ValueError:
        raise UsageError(f"{where}: value {text!r} is not a number") from None
    if not math.isfinite(v):
        raise UsageError(f"{where}: value {text!r} is not a finite number")
    return int(v) if s.lstrip("+-").isdigit() else v


def _positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def _parse_assignments(items: Sequence[str] | None, what: str) -> list[tuple[str, str]]:
    out = []
    for it in items or []:
        key, eq, val = it.partition("=")
        if not eq or not key.strip() or not val.strip():
            raise UsageError(f"{what} {it!r} is not of the form NAME=VALUE")
        out.append((key.strip(), val.strip()))
    return out


def _experiment_overrides(args) -> dict[str, Any]:
    """The experiment fields the command line gives (None: not given)."""
    return {"step": getattr(args, "step", None), "stop_time": getattr(args, "stop_time", None),
            "algorithm": getattr(args, "algorithm", None),
            "output_sampling": getattr(args, "output_sampling", None),
            "tolerance": getattr(args, "tolerance", None),
            "iterate_loops": True if getattr(args, "iterate_loops", False) else None}


def _load_system(path: str | None, args=None):
    """An SSP file/folder, or the default scenario when ``path`` is None/"default" (built for the
    command line's algorithm and step, so that its estimator timing follows them)."""
    if path in (None, "default"):
        from .vehicle.scenario import default_system
        return default_system(algorithm=getattr(args, "algorithm", None), step=getattr(args, "step", None))
    from .engine.ssp import read_ssp
    p = Path(path)
    if not p.exists():
        raise UsageError(f"system file not found: {p}")
    return read_ssp(p)


def _apply_sets(system, sets: list[tuple[str, str]]) -> None:
    from .engine.checks import assign_value
    for key, raw in sets:
        assign_value(system, key, _parse_value(raw, f"--set {key}"), where="--set")


def _apply_replaces(system, reps: list[tuple[str, str]]) -> None:
    from .engine.checks import check_replacement
    for comp, path in reps:
        check_replacement(system, comp, path)


class _Progress:
    """A tiny progress bar on stderr (only on a TTY)."""

    def __init__(self, stream=None, width: int = 30):
        self.stream = stream or sys.stderr
        self.width = width
        self.last = 0.0

    def __call__(self, t: float, start: float, stop: float) -> None:
        now = time.monotonic()
        if now - self.last < 0.1 and t < stop:
            return
        self.last = now
        frac = min(1.0, max(0.0, (t - start) / (stop - start)))
        n = int(frac * self.width)
        self.stream.write(f"\r[{'#' * n}{'.' * (self.width - n)}] {frac * 100:5.1f}%  t={t:9.3f} s")
        self.stream.flush()

    def done(self) -> None:
        self.stream.write("\n")
        self.stream.flush()


def _fmt_val(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _summary_table(summary: dict[str, Any]) -> str:
    w = max(len(k) for k in summary)
    return "\n".join(f"{k:<{w}}  {_fmt_val(v)}" for k, v in summary.items())


# ----------------------------------------------------------------------------------------
# commands
# ----------------------------------------------------------------------------------------
def cmd_build_fmus(args) -> int:
    from heactv.fmus.build import SHIMS, build_fmu, default_build_dir
    out = Path(args.out) if args.out else default_build_dir()
    names = args.names or list(SHIMS)
    for n in names:
        if n not in SHIMS:
            raise UsageError(f"unknown FMU {n!r}; known: {', '.join(SHIMS)}")
    for n in names:
        p = build_fmu(n, out)
        print(p)
    return EXIT_OK


def cmd_inspect(args) -> int:
    p = Path(args.file)
    if not p.exists():
        raise UsageError(f"file not found: {p}")
    if p.suffix.lower() == ".fmu":
        from .engine.fmu import load_fmu
        fmu = load_fmu(p)
        md = fmu.model_description
        print(f"FMU {p}: model {md.modelName!r}, FMI {md.fmiVersion}, generated by {md.generationTool}")
        if md.description:
            print(f"  {md.description}")
        print("capabilities: " + ", ".join(f"{k}={v}" for k, v in fmu.capabilities.items()))
        rows = [("name", "causality", "variability", "type", "start", "unit", "description")]
        for v in fmu.variables.values():
            rows.append((v.name, v.causality, v.variability or "", v.type, "" if v.start is None else str(v.start),
                         v.unit or "", v.description))
        widths = [max(len(r[i]) for r in rows) for i in range(6)]
        for r in rows:
            print("  ".join(f"{c:<{widths[i]}}" for i, c in enumerate(r[:6])) + "  " + r[6])
        deps = {o: d for o, d in fmu.dependencies.items()}
        print("direct feedthrough (output <- inputs):")
        for o, d in deps.items():
            print(f"  {o} <- {'(all inputs: undeclared)' if d is None else (', '.join(d) or '-')}")
        return EXIT_OK
    system = _load_system(str(p))
    ex = system.experiment
    print(f"system {system.name!r} from {p}: start {ex.start_time:g} s, stop {ex.stop_time:g} s"
          + (f", step {ex.step:g} s" if ex.step else "") + f", {ex.algorithm}, outputs {ex.output_sampling}"
          + (f", stop when {ex.stop_condition}" if ex.stop_condition else "")
          + (", loops iterated" if ex.iterate_loops else ""))
    print("components:")
    for c in system.components.values():
        print(f"  {c.name}: {c.fmu.name}")
        for k, v in c.parameters.items():
            print(f"      {k} = {v!r}")
    print("connections:")
    for c in system.connections:
        print(f"  {c}")
    return EXIT_OK


def _run_system(system, args, out: Path | None, progress: bool, record=None):
    """The master for ``system`` under its experiment with the command line's changes."""
    from .engine.run import RunOptions, make_master
    experiment = system.experiment.replace(**_experiment_overrides(args))
    isolate = getattr(args, "isolate", None)
    if isolate not in (None, "all"):
        for name in isolate:
            system.component(name)   # an unknown name: one line naming it
    if getattr(args, "step_timeout", None) is not None and isolate is None:
        raise UsageError("--step-timeout bounds the FMI calls of isolated FMUs: give --isolate too")
    options = RunOptions(out=out, record=record, progress=_Progress() if progress else None,
                         fmi_log=getattr(args, "fmi_log", None), h_min=getattr(args, "h_min", None),
                         h_max=getattr(args, "h_max", None), isolate=isolate,
                         step_timeout=getattr(args, "step_timeout", None))
    return make_master(system, experiment, options)


def _execute(m) -> tuple[Any, str | None]:
    """Run with SIGINT/SIGTERM turned into a clean interrupt."""
    old = {}

    def handler(signum, frame):
        m.interrupted_by = signum
        m.interrupt()

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, handler)
        except (ValueError, OSError):  # not the main thread
            pass
    err = None
    try:
        try:
            res = m.run()
        except ParameterValueError:
            raise  # bad input (exit 2), not a failed run
        except SimulationError as exc:
            res, err = exc.result if hasattr(exc, "result") else m.result, str(exc)
        except KeyboardInterrupt:
            res = m.result
            res.status = "interrupted"
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        if m.progress is not None:
            m.progress.done()
    return res, err


def _summary_of(res) -> dict[str, Any]:
    from .vehicle.summary import summarize
    cols = {c: res.column(c) for c in res.columns} if res.memory is not None else {}
    s = summarize(cols, res.status, res.steps)
    s["wall_time_s"] = res.wall_time_s
    return s


def cmd_run(args) -> int:
    system = _load_system(args.system, args)
    _apply_replaces(system, _parse_assignments(args.replace, "--replace"))
    _apply_sets(system, _parse_assignments(args.set, "--set"))
    out = Path(args.out)
    m = _run_system(system, args, out, progress=sys.stderr.isatty() and not args.quiet,
                    record=args.record or None)
    res, err = _execute(m)
    summary = _summary_of(res)
    if err:
        summary["reason"] = err
    elif res.reason:
        summary["reason"] = res.reason
    if args.summary_json == "-":
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
        if not args.quiet:
            print(_summary_table(summary), file=sys.stderr)
    else:
        if args.summary_json:
            Path(args.summary_json).write_text(json.dumps(summary, indent=2) + "\n")
        if not args.quiet:
            print(_summary_table(summary))
            print(f"results: {out}")
    if err:
        print(f"heactv: simulation failed: {err}", file=sys.stderr)
        return EXIT_FAILED
    if res.status == "interrupted":
        print(f"heactv: interrupted at t={res.end_time:g} s; results kept in {out}", file=sys.stderr)
        return 128 + getattr(m, "interrupted_by", signal.SIGINT)  # 130 SIGINT, 143 SIGTERM
    return EXIT_OK


def cmd_export_ssp(args) -> int:
    from .engine.ssp import export_ssp
    system = _load_system(args.system, args)
    system.experiment = system.experiment.replace(algorithm=args.algorithm, step=args.step).check(
        system.source or system.name)
    _apply_sets(system, _parse_assignments(args.set, "--set"))
    p = export_ssp(system, Path(args.out), osp=args.osp)
    print(p)
    if args.osp:
        print(p.with_name("OspSystemStructure.xml"))
    return EXIT_OK


def cmd_fmu_env(args) -> int:
    """The environment a non-Python host needs for our FMUs (heactv.fmus.host_env): shell
    lines for ``eval "$(heactv fmu-env)"``, or JSON."""
    from ..fmus.host_env import host_environment, shell_lines
    env = host_environment()
    if args.json:
        print(json.dumps(env, indent=2))
        return EXIT_OK
    print(f"# heactv FMUs in a host without Python (Python {sys.version.split()[0]}, {sys.executable}); "
          f"docs/fmus.md, \"Hosts\"")
    for line in shell_lines(env):
        print(line)
    return EXIT_OK


def cmd_plot(args) -> int:
    from .engine.results import read_csv
    from .vehicle.plots import plot_results
    p = Path(args.results)
    if not p.is_file():
        raise UsageError(f"results file not found: {p}")
    try:
        data = read_csv(p)
    except (ValueError, StopIteration) as exc:
        raise UsageError(f"{p}: not a heactv result CSV ({exc})") from None
    for f in plot_results({p.stem: data}, Path(args.out or p.parent), prefix=f"{p.stem}_"):
        print(f)
    return EXIT_OK


def cmd_compare(args) -> int:
    """The validation report of an FMU swap (:mod:`.studies.compare`, docs/compare.md), each
    system run like ``heactv run`` does."""
    from .studies.compare import DEFAULT_TOP, RunOutcome, swap_report
    reps = _parse_assignments(args.replace, "--replace")
    if not reps:
        raise UsageError("compare needs at least one --replace component=PATH.fmu")
    systems = {"baseline": _load_system(args.system, args), "swapped": _load_system(args.system, args)}
    _apply_replaces(systems["swapped"], reps)

    def run(system, csv_path: Path) -> RunOutcome:
        m = _run_system(system, args, csv_path, progress=sys.stderr.isatty())
        res, err = _execute(m)
        return RunOutcome(res, err, _summary_of(res), getattr(m, "interrupted_by", None))

    return swap_report(systems, reps, Path(args.out), run, experiment_changes=_experiment_overrides(args),
                       top=getattr(args, "top", DEFAULT_TOP))


# ----------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="heactv", description="heactv co-simulation (FMI 2.0 / SSP 1.0)")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    b = sub.add_parser("build-fmus", help="build the subsystem FMUs")
    b.add_argument("names", nargs="*", help="FMUs to build (default: all)")
    b.add_argument("--out", help="output folder (default fmus/build/)")

    i = sub.add_parser("inspect", help="show an FMU's variables or an SSP system")
    i.add_argument("file", help="an .fmu, or a system (.ssp archive, its folder, or .ssd)")

    def run_opts(r, with_out=True):
        r.add_argument("--stop-time", type=float, dest="stop_time",
                       help="stop time [s] (default: the system's experiment)")
        r.add_argument("--step", type=float, help="communication step [s] (default: the system's experiment)")
        r.add_argument("--algorithm", choices=["jacobi", "gauss-seidel", "adaptive"], default=None,
                       help="default: the system's own (the default scenario: gauss-seidel; an SSP "
                            "without the heactv annotation: jacobi)")
        r.add_argument("--output-sampling", choices=["consistent", "after-step"], default=None,
                       dest="output_sampling",
                       help="when outputs are read: consistent with the inputs just set (default), or "
                            "right after doStep (libcosim's and ecos' semantics)")
        r.add_argument("--isolate", type=isolate_option, metavar="COMPONENT[,COMPONENT...]|all",
                       help="run these components' FMUs each in a child process (crash and hang isolation; "
                            "docs/isolation.md)")
        r.add_argument("--step-timeout", type=_positive_float, dest="step_timeout", metavar="SECONDS",
                       help="bound on every FMI call of an isolated FMU (needs --isolate)")
        r.add_argument("--fmi-log", nargs="*", metavar="CATEGORY", dest="fmi_log",
                       help="switch on FMI debug logging with these categories (each FMU must declare "
                            "them; none named: all it declares); default: only the status categories")
        r.add_argument("--iterate-loops", action="store_true", dest="iterate_loops",
                       help="iterate algebraic loops (fixed point on FMU state) instead of refusing them")
        r.add_argument("--tolerance", type=float, help="adaptive: rtol = atol of the step-doubling error test")
        r.add_argument("--h-min", type=float, dest="h_min", help="adaptive: smallest step (default min(step, 0.2 ms))")
        r.add_argument("--h-max", type=float, dest="h_max", help="adaptive: largest step (default max(step, 0.1 s))")
        if with_out:
            r.add_argument("--out", default="results.csv", help="result CSV (default results.csv)")

    r = sub.add_parser("run", help="run a system (default: the default scenario)")
    r.add_argument("system", nargs="?", help="SYSTEM.ssp (default: the default scenario)")
    run_opts(r)
    r.add_argument("--set", action="append", metavar="COMPONENT.PARAMETER=VALUE",
                   help="a parameter or input start value (repeatable)")
    r.add_argument("--replace", action="append", metavar="COMPONENT=PATH.fmu",
                   help="swap a component's FMU for another with the same connected variables (repeatable)")
    r.add_argument("--summary-json", metavar="FILE|-", help="write the run's summary as JSON (- for stdout)")
    r.add_argument("--record", nargs="+", metavar="VAR", help="component.variable names to record (default: all outputs)")
    r.add_argument("--quiet", action="store_true", help="no summary table, no progress bar")

    e = sub.add_parser("export-ssp", help="write the default system (or SYSTEM) as SSP 1.0")
    e.add_argument("system", nargs="?", help="SYSTEM.ssp (default: the default scenario)")
    e.add_argument("--out", default="heactv.ssp", help="the .ssp to write (default heactv.ssp)")
    e.add_argument("--osp", action="store_true", help="also write OspSystemStructure.xml")
    e.add_argument("--set", action="append", metavar="COMPONENT.PARAMETER=VALUE",
                   help="a parameter value to export (repeatable)")
    e.add_argument("--algorithm", choices=["jacobi", "gauss-seidel", "adaptive"], default=None,
                   help="the exported experiment's algorithm (default: the system's own)")
    e.add_argument("--step", type=float, help="the exported experiment's step [s] (default: the system's own)")

    f = sub.add_parser("fmu-env", help="environment a non-Python host needs for our FMUs")
    f.add_argument("--json", action="store_true", help="as JSON instead of shell lines")

    c = sub.add_parser("compare", help="baseline vs a swapped FMU")
    c.add_argument("system", nargs="?", help="SYSTEM.ssp or 'default'")
    c.add_argument("--replace", action="append", metavar="COMPONENT=PATH.fmu",
                   help="the swap to validate (repeatable)")
    run_opts(c, with_out=False)
    from .studies.compare import add_arguments as compare_arguments
    compare_arguments(c)
    c.add_argument("--out", default="compare", help="output folder")

    pl = sub.add_parser("plot", help="plot a result CSV")
    pl.add_argument("results", help="a result CSV of heactv run")
    pl.add_argument("--out", help="output folder (default: beside the CSV)")

    ev = sub.add_parser(
        "evaluate-estimator",
        help="Monte Carlo evaluation of the estimator (slip/sinkage RMSE, NEES, NIS)",
        description="N closed-loop co-simulations of the default scenario with sensor seeds "
                    "seed_base..seed_base+N-1 (the tuning seeds 1000-1009 are refused); filter vs raw "
                    "vs moving-average RMSE, NEES/NIS against their 95 %% chi-square bands.")
    ev.add_argument("--runs", type=int, default=20, help="number of Monte Carlo runs (default 20)")
    ev.add_argument("--filter", choices=("ekf", "ukf"), default="ekf", help="the estimator's filter (default ekf)")
    ev.add_argument("--out", metavar="DIR", help="write the figures (PNG) here")
    ev.add_argument("--json", metavar="FILE", help="write the evaluation as JSON")
    ev.add_argument("--distance", type=float, default=None, metavar="M",
                    help="distance of each run [m] (default: the scenario's 50 m)")
    ev.add_argument("--seed-base", type=int, default=0, metavar="K", help="first evaluation seed (default 0)")
    ev.add_argument("--workers", type=int, default=1, help="parallel workers (default 1)")
    ev.add_argument("--tune", action="store_true",
                    help="instead: tune q_slip, q_z, the sinkage IMM and the moving-average windows on the "
                         "tuning seeds")

    va = sub.add_parser("validate", help="regenerate the validation against the papers")
    va.add_argument("--out", help="figure folder (default docs/validation)")
    va.add_argument("--json", help="write the claims (one entry per claim) as JSON")
    va.add_argument("--doc", help="Markdown page to write (default docs/validation.md unless --fast)")
    va.add_argument("--fast", action="store_true", help="short co-simulations, no swap runs (CI)")
    va.add_argument("--build-dir", help="FMU folder (default: the default build folder; built when stale)")

    ac = sub.add_parser("accuracy", help="co-simulation error against the monolithic reference")
    ac.add_argument("--out", help="folder for the figure (default docs/accuracy)")
    ac.add_argument("--json", help="write the results as JSON to this file")
    ac.add_argument("--doc", help="Markdown page to write (default docs/accuracy.md unless --fast)")
    ac.add_argument("--fast", action="store_true", help="short run (1 s, 4 steps) for CI")
    ac.add_argument("--build-dir", help="FMU folder (default: the default build folder; built when stale)")

    sw = sub.add_parser("sweep", help="parameter sweep on a dask.distributed cluster")
    sw.add_argument("spec", help="SPEC.toml (see docs/performance.md, 'Sweeps')")
    g = sw.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, help="LocalCluster worker processes (0: serial in-process; "
                                               "default: the number of cores)")
    g.add_argument("--scheduler", help="address of an existing dask scheduler, tcp://host:port")
    sw.add_argument("--out", default="sweep", help="output folder (default ./sweep)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.add_argument("--isolate", type=isolate_option, metavar="COMPONENT[,COMPONENT...]|all",
                    help="run these components' FMUs each in a child process in every run (docs/isolation.md)")
    sw.add_argument("--step-timeout", type=float, dest="step_timeout", metavar="SECONDS",
                    help="bound on every FMI call of an isolated FMU (needs --isolate)")

    be = sub.add_parser("bench", help="speed ratios: master vs FMI floor, vs libcosim, real time, sweep")
    be.add_argument("--json", metavar="FILE", help="also write the figures to FILE")
    be.add_argument("--quick", action="store_true", help="short runs (a smoke test, not for the record)")
    return p


# the studies' commands: imported when run, so that parsing the command line stays cheap
def cmd_evaluate_estimator(args) -> int:
    from .studies.estimation import cmd_evaluate_estimator as command
    return command(args)


def cmd_validate(args) -> int:
    from .studies.validation import cmd_validate as command
    return command(args)


def cmd_accuracy(args) -> int:
    from .studies.accuracy import cmd_accuracy as command
    return command(args)


def cmd_sweep(args) -> int:
    from .studies.sweep import cmd_sweep as command
    return command(args)


def cmd_bench(args) -> int:
    from .studies.bench import cmd_bench as command
    return command(args)


COMMANDS = {"build-fmus": cmd_build_fmus, "inspect": cmd_inspect, "run": cmd_run,
            "export-ssp": cmd_export_ssp, "fmu-env": cmd_fmu_env, "compare": cmd_compare,
            "plot": cmd_plot, "evaluate-estimator": cmd_evaluate_estimator, "validate": cmd_validate,
            "accuracy": cmd_accuracy, "sweep": cmd_sweep, "bench": cmd_bench}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    if debug:
        argv.remove("--debug")
    import warnings

    def _one_line_warning(message, category, filename, lineno, file=None, line=None):
        print(f"heactv: warning: {' '.join(str(message).split())}", file=sys.stderr)

    warnings.showwarning = _one_line_warning
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if not args.command:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    for name in ("step", "stop_time", "tolerance", "h_min", "h_max"):
        v = getattr(args, name, None)
        if v is not None and not (math.isfinite(v) and v > 0):
            print(f"heactv: error: --{name.replace('_', '-')} must be > 0, got {v!r}", file=sys.stderr)
            return EXIT_USAGE
    try:
        return COMMANDS[args.command](args)
    except ParameterValueError as exc:  # an FMU refused a parameter value: bad input
        if debug:
            raise
        print(f"heactv: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_USAGE
    except SimulationError as exc:
        if debug:
            raise
        print(f"heactv: simulation failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except (HeactvError, OSError) as exc:
        if debug:
            raise
        print(f"heactv: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("heactv: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def console_main() -> None:  # pragma: no cover - the process exit itself
    """The ``heactv`` console script: :func:`main`, then everything flushed and the process ended
    with ``os._exit`` and the run's exit code.

    Every file was written whole and closed by then.  ``os._exit`` skips the interpreter's
    teardown, where pythonfmu 0.7.0 FMUs that import numpy/scipy can corrupt the heap
    (libgfortran's exit handlers after pythonfmu's Python shutdown: ``corrupted double-linked
    list``, exit 134 after complete results; docs/fmus.md, "Teardown").
    """
    code = main()
    from .engine import archive
    archive.cleanup()   # this process's extraction folders (the content-addressed cache stays)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    console_main()
