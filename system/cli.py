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
from .errors import ParameterValueError, SimulationError, SystemDescriptionError, UsageError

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


def _parse_assignments(items: Sequence[str] | None, what: str) -> list[tuple[str, str]]:
    out = []
    for it in items or []:
        key, eq, val = it.partition("=")
        if not eq or not key.strip() or not val.strip():
            raise UsageError(f"{what} {it!r} is not of the form NAME=VALUE")
        out.append((key.strip(), val.strip()))
    return out


def _load_system(path: str | None, build_dir: str | None = None):
    """An SSP file/folder, or the default scenario when ``path`` is None/"default"."""
    if path in (None, "default"):
        from .default_system import default_system
        return default_system(build_dir)
    from .ssp import read_ssp
    p = Path(path)
    if not p.exists():
        raise UsageError(f"system file not found: {p}")
    return read_ssp(p)


def _apply_sets(system, sets: list[tuple[str, str]]) -> None:
    from .description import split_name
    from .fmu import load_fmu
    from .master import _convert
    for key, raw in sets:
        comp, var = split_name(key, "--set name")
        try:
            c = system.component(comp)
        except UsageError as exc:
            raise UsageError(f"--set {key}: {exc}") from None
        fmu = load_fmu(c.fmu)
        v = fmu.variables.get(var)
        if v is None:
            raise UsageError(f"--set {key}: component {comp!r} ({fmu.path.name}) has no variable {var!r}")
        if v.causality not in ("parameter", "input"):
            raise UsageError(f"--set {key}: {key} has causality {v.causality!r}; only parameters and "
                             f"inputs can be set")
        value = _parse_value(raw, f"--set {key}")
        try:
            value = _convert(value, v.type, f"--set {key}")
        except SystemDescriptionError as exc:
            raise UsageError(str(exc)) from None
        if v.causality == "parameter":
            c.parameters[var] = value
        else:
            c.start_values[var] = value


def check_replacement(system, comp: str, new_fmu: str | Path) -> None:
    """The new FMU must offer every connected variable of ``comp`` with the same type and
    causality (and unit when both declare one), and every parameter the system sets."""
    from .fmu import load_fmu
    try:
        c = system.component(comp)
    except UsageError as exc:
        raise UsageError(f"--replace {comp}={new_fmu}: {exc}") from None
    p = Path(new_fmu)
    if not p.is_file():
        raise UsageError(f"--replace {comp}: FMU file not found: {p}")
    old, new = load_fmu(c.fmu), load_fmu(p)
    names = []
    for conn in system.connections:
        if conn.src_component == comp:
            names.append(conn.src_variable)
        if conn.dst_component == comp:
            names.append(conn.dst_variable)
    for var in dict.fromkeys(names):
        a, b = old.variables.get(var), new.variables.get(var)
        if b is None:
            raise UsageError(f"--replace {comp}={p}: the new FMU has no variable {var!r} "
                             f"(connected in the system)")
        if a is not None:
            if a.type != b.type:
                raise UsageError(f"--replace {comp}={p}: variable {var!r} is {b.type}, the system "
                                 f"connects a {a.type}")
            if a.causality != b.causality:
                raise UsageError(f"--replace {comp}={p}: variable {var!r} has causality {b.causality!r}, "
                                 f"expected {a.causality!r}")
            if a.unit and b.unit and a.unit != b.unit:
                raise UsageError(f"--replace {comp}={p}: variable {var!r} has unit {b.unit!r}, "
                                 f"expected {a.unit!r}")
    for pname in c.parameters:
        if pname not in new.variables:
            raise UsageError(f"--replace {comp}={p}: the new FMU has no parameter {pname!r} "
                             f"(set by the system)")
    c.fmu = p


def _apply_replaces(system, reps: list[tuple[str, str]]) -> None:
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
        from .fmu import load_fmu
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
    print(f"system {system.name!r} from {p}: start {system.start_time:g} s, stop {system.stop_time:g} s"
          + (f", step {system.step:g} s" if system.step else ""))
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
    from .master import Master
    step = args.step if args.step is not None else system.step
    if step is None:
        raise UsageError("no step size: give --step (the system does not define one)")
    stop = args.stop_time
    algorithm = args.algorithm or system.metadata.get("algorithm", "jacobi")
    from .default_system import align_estimator_timing
    # the adaptive master exchanges Jacobi-style
    align_estimator_timing(system, "jacobi" if algorithm == "adaptive" else algorithm, step)
    iterate = bool(getattr(args, "iterate_loops", False) or system.metadata.get("iterate_loops", False))
    if algorithm == "adaptive":  # error-controlled step (heactv.system.adaptive)
        from .adaptive import AdaptiveMaster
        if args.tolerance is None:
            raise UsageError("--algorithm adaptive needs --tolerance TOL")
        return AdaptiveMaster(system, tolerance=args.tolerance, h0=step,
                              h_min=args.h_min if args.h_min is not None else min(step, 2e-4),
                              h_max=args.h_max if args.h_max is not None else max(step, 0.1),
                              stop_time=stop, out=out, record=record,
                              stop_condition=system.metadata.get("stop_condition"),
                              iterate_loops=iterate,
                              progress=_Progress() if progress else None)
    m = Master(system, step=step, stop_time=stop, algorithm=algorithm, out=out,
               record=record, stop_condition=system.metadata.get("stop_condition"),
               iterate_loops=iterate, progress=_Progress() if progress else None)
    return m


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
    from .default_system import summarize
    cols = {c: res.column(c) for c in res.columns} if res.memory is not None else {}
    s = summarize(cols, res.status, res.steps)
    s["wall_time_s"] = res.wall_time_s
    return s


def cmd_run(args) -> int:
    system = _load_system(args.system)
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
    from .ssp import export_ssp
    system = _load_system(args.system)
    _apply_sets(system, _parse_assignments(args.set, "--set"))
    p = export_ssp(system, Path(args.out), osp=args.osp)
    print(p)
    if args.osp:
        print(p.with_name("OspSystemStructure.xml"))
    return EXIT_OK


def fmu_env() -> dict[str, Any]:
    """What a non-Python host needs to load our (pythonfmu) FMUs on this machine."""
    import site
    import sysconfig
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    ldlib = sysconfig.get_config_var("LDLIBRARY") or ""
    instsoname = sysconfig.get_config_var("INSTSONAME") or ldlib
    lib = Path(libdir, instsoname)
    if not lib.exists():
        lib = Path(libdir, ldlib)
    paths = []
    for p in [*site.getsitepackages(), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]:
        if p not in paths and Path(p).is_dir():
            paths.append(p)
    return {
        "python_version": sys.version.split()[0],
        "python_executable": sys.executable,
        "libpython": str(lib),
        "libpython_exists": lib.exists(),
        "LD_PRELOAD": str(lib),
        "PYTHONPATH": os.pathsep.join(paths),
        "PYTHONHOME": sys.base_prefix,
        "note": ("pythonfmu FMUs embed no interpreter: the host must preload libpython (else "
                 "'undefined symbol: _Py_NoneStruct') and the embedded interpreter sees the base "
                 "site-packages, not a venv's, unless PYTHONPATH names them (numpy, scipy needed)."),
    }


def cmd_fmu_env(args) -> int:
    env = fmu_env()
    if args.json:
        print(json.dumps(env, indent=2))
        return EXIT_OK
    print(f"# Python {env['python_version']} ({env['python_executable']})")
    if not env["libpython_exists"]:
        print(f"# WARNING: {env['libpython']} not found: this Python may be built without a shared libpython")
    print(f"export LD_PRELOAD={env['LD_PRELOAD']}")
    print(f"export PYTHONPATH={env['PYTHONPATH']}")
    print(f"# {env['note']}")
    return EXIT_OK


PLOT_GROUPS: list[tuple[str, str, list[str]]] = [
    ("speed", "m/s", ["vehicle.v", "controller.v_ref", "vehicle.v_track"]),
    ("slip", "1", ["vehicle.slip", "controller.slip_ref"]),
    ("sinkage", "m", ["vehicle.z"]),
    ("cushion pressure", "Pa", ["plenum.p_cushion"]),
    ("load ratio", "1", ["vehicle.load_ratio"]),
    ("power", "W", ["electrical.P_track_electric", "plenum.P_fan_electric", "propeller.P_electric",
                    "electrical.P_battery"]),
    ("state of charge", "1", ["electrical.soc"]),
]


def plot_results(datasets: dict[str, dict[str, Any]], out_dir: Path, prefix: str = "") -> list[Path]:
    """PNG plots (time, and distance when vehicle.x exists) of the groups whose columns exist.
    ``datasets``: ``{label: {column: array}}`` (several labels overlay)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out_dir.mkdir(parents=True, exist_ok=True)
    first = next(iter(datasets.values()))
    groups = [(t, u, [c for c in cols if c in first]) for t, u, cols in PLOT_GROUPS]
    groups = [g for g in groups if g[2]]
    if not groups:  # not the vehicle: plot up to 8 columns
        cols = [c for c in first if c != "time"][:8]
        groups = [(c, "", [c]) for c in cols]
    written = []
    axes_kinds = [("time", "time [s]")]
    if "vehicle.x" in first:
        axes_kinds.append(("vehicle.x", "distance [m]"))
    for xkey, xlabel in axes_kinds:
        fig, axs = plt.subplots(len(groups), 1, figsize=(9, 2.2 * len(groups)), sharex=True, squeeze=False)
        for ax, (title, unit, cols) in zip(axs[:, 0], groups):
            for label, data in datasets.items():
                for c in cols:
                    if c in data and xkey in data:
                        name = c if len(datasets) == 1 else f"{c} ({label})"
                        ax.plot(data[xkey], data[c], label=name, lw=1)
            ax.set_ylabel(f"{title} [{unit}]" if unit else title)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, loc="best")
        axs[-1, 0].set_xlabel(xlabel)
        fig.tight_layout()
        p = out_dir / f"{prefix}{'time' if xkey == 'time' else 'distance'}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written


def cmd_plot(args) -> int:
    from .results import read_csv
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
    from .results import read_csv
    reps = _parse_assignments(args.replace, "--replace")
    if not reps:
        raise UsageError("compare needs at least one --replace component=PATH.fmu")
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    base = _load_system(args.system)
    swapped = _load_system(args.system)
    _apply_replaces(swapped, reps)
    summaries, datasets = {}, {}
    code = EXIT_OK
    for label, system in (("baseline", base), ("swapped", swapped)):
        csv_path = out_dir / f"{label}.csv"
        m = _run_system(system, args, csv_path, progress=sys.stderr.isatty())
        res, err = _execute(m)
        summaries[label] = _summary_of(res)
        if err:
            print(f"heactv: {label} run failed: {err}", file=sys.stderr)
            code = EXIT_FAILED
        datasets[label] = read_csv(csv_path)
    keys = list(summaries["baseline"])
    print(f"{'quantity':<30} {'baseline':>14} {'swapped':>14} {'difference':>14}")
    diff = {}
    for k in keys:
        a, b = summaries["baseline"].get(k), summaries["swapped"].get(k)
        d = (b - a) if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool) else None
        diff[k] = d
        print(f"{k:<30} {_fmt_val(a):>14} {_fmt_val(b):>14} {_fmt_val(d):>14}")
    (out_dir / "compare.json").write_text(json.dumps({"summaries": summaries, "difference": diff}, indent=2))
    for f in plot_results(datasets, out_dir, prefix="compare_"):
        print(f)
    return code


# ----------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="heactv", description="heactv co-simulation (FMI 2.0 / SSP 1.0)")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    b = sub.add_parser("build-fmus", help="build the subsystem FMUs")
    b.add_argument("names", nargs="*", help="FMUs to build (default: all)")
    b.add_argument("--out", help="output folder (default fmus/build/)")

    i = sub.add_parser("inspect", help="show an FMU's variables or an SSP system")
    i.add_argument("file")

    def run_opts(r, with_out=True):
        r.add_argument("--stop-time", type=float, dest="stop_time")
        r.add_argument("--step", type=float)
        r.add_argument("--algorithm", choices=["jacobi", "gauss-seidel", "adaptive"], default=None,
                       help="default: the system's own (the default scenario: gauss-seidel), else jacobi")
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
    r.add_argument("--set", action="append", metavar="COMPONENT.PARAMETER=VALUE")
    r.add_argument("--replace", action="append", metavar="COMPONENT=PATH.fmu")
    r.add_argument("--summary-json", metavar="FILE|-")
    r.add_argument("--record", nargs="+", metavar="VAR")
    r.add_argument("--quiet", action="store_true")

    e = sub.add_parser("export-ssp", help="write the default system (or SYSTEM) as SSP 1.0")
    e.add_argument("system", nargs="?")
    e.add_argument("--out", default="heactv.ssp")
    e.add_argument("--osp", action="store_true", help="also write OspSystemStructure.xml")
    e.add_argument("--set", action="append", metavar="COMPONENT.PARAMETER=VALUE")

    f = sub.add_parser("fmu-env", help="environment a non-Python host needs for our FMUs")
    f.add_argument("--json", action="store_true")

    c = sub.add_parser("compare", help="baseline vs a swapped FMU")
    c.add_argument("system", nargs="?", help="SYSTEM.ssp or 'default'")
    c.add_argument("--replace", action="append", metavar="COMPONENT=PATH.fmu")
    run_opts(c, with_out=False)
    c.add_argument("--out", default="compare", help="output folder")

    pl = sub.add_parser("plot", help="plot a result CSV")
    pl.add_argument("results")
    pl.add_argument("--out", help="output folder (default: beside the CSV)")

    for module in _extension_modules():
        COMMANDS.update(module.register(sub))
    return p


#: sub-command modules of heactv.system; each has ``register(subparsers) -> {name: func}``
EXTENSIONS = ("estimation", "validation", "sweep", "bench")


def _extension_modules():
    import importlib
    for name in EXTENSIONS:
        full = f"heactv.system.{name}"
        try:
            yield importlib.import_module(full)
        except ModuleNotFoundError as exc:
            if exc.name != full:
                raise  # a real missing dependency inside the module


COMMANDS = {"build-fmus": cmd_build_fmus, "inspect": cmd_inspect, "run": cmd_run,
            "export-ssp": cmd_export_ssp, "fmu-env": cmd_fmu_env, "compare": cmd_compare,
            "plot": cmd_plot}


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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
