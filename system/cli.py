"""``heactv`` command line: build FMUs, inspect, run, export SSP, compare, plot.

Exit status: 0 done; 1 a failed simulation (status "failed" in the summary, the results so far
kept); 2 bad input: ONE line on stderr naming what and where (missing file, not a zip, invalid
SSD, unknown component or variable, a value that does not convert, step <= 0, stop <= start, an
output path that cannot be written...; a traceback only with ``--debug``); 128 + N after signal N
(130 SIGINT, 143 SIGTERM, 129 SIGHUP) at any moment: one line, status "interrupted", the rows so
far kept.  Every output file is written under a temporary name beside it and renamed into
place when whole (:mod:`heactv.system.engine.results`), and output paths are checked before
any work (docs/reliability.md).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from ..components.errors import HeactvError
from .engine.console import ProgressBar, text_table
from .engine.errors import FMUFileError, FMUInstantiationError, ParameterValueError, SimulationError, UsageError

__all__ = ["main"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2
        self.exit(EXIT_USAGE, f"heactv: error: {' '.join(message.split())}\n")


# ----------------------------------------------------------------------------------------
# signals
# ----------------------------------------------------------------------------------------
#: the signals that end a command cleanly (exit 128 + N)
HANDLED_SIGNALS = tuple(s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None))
                        if s is not None)


class Interrupted(KeyboardInterrupt):
    """A signal ended the command before or between runs (``signum``)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _signal_name(signum: int | None) -> str:
    try:
        return signal.Signals(signum).name
    except (ValueError, TypeError):
        return f"signal {signum}"


class _Signals:
    """SIGINT, SIGTERM and SIGHUP for a whole command; :func:`main` installs it first.

    What a signal does depends on the phase: during a run (a handler pushed with
    :meth:`during`, e.g. the master's ``interrupt``) it asks the run to stop after the current
    step, so the run ends with status "interrupted" and its rows so far; while results are
    written (:meth:`deferred`) it is noted and acted on once the files are whole; otherwise
    (imports, reading the inputs, checks: nothing written yet) it raises :class:`Interrupted`
    at once.  The first signal decides the exit status (128 + its number).  An FMU that installs
    its own handlers cannot switch these off: :meth:`ensure` (called at every communication
    point) puts them back.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._during: list[Callable[[int], bool]] = []
        self._defer = 0
        self._saved: dict[int, Any] = {}

    def handler(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum
        for fn in reversed(self._during):
            if fn(signum):
                return
        if self._defer:
            return
        raise Interrupted(signum)

    def install(self) -> None:
        self.signum = None
        self._during.clear()
        self._defer = 0
        for s in HANDLED_SIGNALS:
            try:
                self._saved[s] = signal.signal(s, self.handler)
            except (ValueError, OSError):  # not the main thread: leave the signals alone
                pass

    def restore(self) -> None:
        for s, h in self._saved.items():
            try:
                signal.signal(s, h if h is not None else signal.SIG_DFL)
            except (ValueError, OSError, TypeError):
                pass
        self._saved.clear()

    def _ours(self, h: Any) -> bool:
        seen = 0
        while h is not None and seen < 8:
            if getattr(h, "__self__", None) is self and getattr(h, "__func__", None) is _Signals.handler:
                return True
            h = getattr(h, "heactv_isolation_prev", None)   # isolation's counting wrapper of ours
            seen += 1
        return False

    def ensure(self) -> None:
        """Our handlers back where something (an FMU) replaced them."""
        if not self._saved:
            return
        for s in self._saved:
            try:
                if not self._ours(signal.getsignal(s)):
                    signal.signal(s, self.handler)
            except (ValueError, OSError):
                pass

    @contextlib.contextmanager
    def installed(self) -> Iterator[None]:
        """Our handlers inside the block (already there under :func:`main`; a caller of
        :func:`_execute` without main gets them for the run)."""
        if self._saved:
            yield
            return
        self.install()
        try:
            yield
        finally:
            self.restore()

    @contextlib.contextmanager
    def during(self, fn: Callable[[int], bool]) -> Iterator[None]:
        """``fn(signum) -> handled`` decides what a signal does inside the block."""
        self._during.append(fn)
        try:
            yield
        finally:
            self._during.remove(fn)

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Signals inside the block are noted (``signum``), not raised: files are being written."""
        self._defer += 1
        try:
            yield
        finally:
            self._defer -= 1

    def hold(self) -> None:
        """From now on every signal is only noted (the command is over, its outputs are whole)."""
        self._during.clear()
        self._defer += 1

    def exit_code(self) -> int | None:
        return None if self.signum is None else 128 + int(self.signum)


_SIGNALS = _Signals()


def received_signal() -> int | None:
    """The first SIGINT/SIGTERM/SIGHUP the current command received (None: none)."""
    return _SIGNALS.signum


class _Warnings:
    """Every warning printed once as ``heactv: warning: ...``, whether it comes through
    ``warnings`` or the ``heactv`` loggers (the engine reports some through both)."""

    def __init__(self) -> None:
        self.seen: set[str] = set()

    def emit(self, message: Any) -> None:
        text = " ".join(str(message).split())
        if text in self.seen:
            return
        self.seen.add(text)
        print(f"heactv: warning: {text}", file=sys.stderr)

    def showwarning(self, message, category, filename, lineno, file=None, line=None) -> None:
        self.emit(message)


def _install_warnings() -> Callable[[], None]:
    import logging
    import warnings
    w = _Warnings()
    old_show = warnings.showwarning
    warnings.showwarning = w.showwarning

    class _Handler(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            try:
                w.emit(record.getMessage())
            except Exception:  # noqa: BLE001 - a log line must never end the command
                pass

    logger = logging.getLogger("heactv")
    handler = _Handler(logging.WARNING)
    logger.addHandler(handler)
    old_propagate = logger.propagate
    logger.propagate = False

    def undo() -> None:
        warnings.showwarning = old_show
        logger.removeHandler(handler)
        logger.propagate = old_propagate
    return undo


# ----------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------
def _parse_value(text: str, where: str) -> Any:
    """A ``--set`` value as given (converted by the variable's type: :func:`convert_value`);
    a number that is not finite is refused here."""
    s = text.strip()
    try:
        v = float(s)
    except ValueError:
        return s
    if not math.isfinite(v):
        raise UsageError(f"{where}: value {text!r} is not a finite number")
    return s


def _number(text: str, *, low: float | None = None, strict: bool = True) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    if low is not None and (v <= low if strict else v < low):
        raise argparse.ArgumentTypeError(f"must be a finite number {'>' if strict else '>='} {low:g}, "
                                         f"got {text!r}")
    return v


def _positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    return _number(text, low=0.0)


def _whole(text: str, low: int) -> int:
    try:
        v = int(text.strip(), 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < low:
        raise argparse.ArgumentTypeError(f"must be a whole number >= {low}, got {text!r}")
    return v


def _positive_int(text: str) -> int:
    """argparse type: a whole number >= 1."""
    return _whole(text, 1)


def _nonnegative_int(text: str) -> int:
    """argparse type: a whole number >= 0."""
    return _whole(text, 0)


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
            "extrapolation": getattr(args, "extrapolation", None),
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


def _follow_plant(system, args, sets: list[tuple[str, str]], reps: list[tuple[str, str]]) -> list[str]:
    """The estimator's copies of plant parameters follow a ``--set`` or ``--replace`` of the plant
    (heactv.system.vehicle.copies); not with ``--estimator-mismatch``.  Returns the notes, which
    :func:`_print_notes` shows once the run has started (a run refused as bad input stays one line)."""
    if getattr(args, "estimator_mismatch", False):
        return []
    from .vehicle.copies import follow_plant
    return follow_plant(system, [k for k, _ in sets], [c for c, _ in reps])


def _print_notes(notes: list[str]) -> None:
    for note in notes:
        print(f"heactv: {note}" if note.startswith("warning:") else f"heactv: note: {note}", file=sys.stderr)


def _apply_replaces(system, reps: list[tuple[str, str]]) -> None:
    """``--replace`` each component's FMU; an FMU that cannot be read (not an FMU, no binary for
    this platform, ...) is one line naming the component."""
    from .engine.checks import check_replacement
    for comp, path in reps:
        try:
            check_replacement(system, comp, path)
        except FMUFileError as exc:
            raise UsageError(f"--replace {comp}={path}: component {comp!r}: {exc}") from None


def _check_outputs(outputs: dict[str, Any], inputs: Sequence[Any] = (), folders: dict[str, Any] | None = None
                   ) -> None:
    from .engine.results import check_outputs
    check_outputs(outputs, inputs, folders=folders)


class _Progress:
    """The run's progress bar on stderr (only on a TTY): simulated time against the run."""

    def __init__(self, stream=None):
        self.bar = ProgressBar(stream)

    def __call__(self, t: float, start: float, stop: float) -> None:
        frac = (t - start) / (stop - start)
        self.bar.show(frac, f"{min(1.0, max(0.0, frac)) * 100:5.1f}%  t={t:9.3f} s", final=t >= stop)

    def done(self) -> None:
        self.bar.done()


class _Watch:
    """The master's progress callback: the progress bar (when there is one), and our signal
    handlers kept installed (an FMU may replace them; checked at every communication point)."""

    def __init__(self, bar: _Progress | None = None):
        self.bar = bar

    def __call__(self, t: float, start: float, stop: float) -> None:
        _SIGNALS.ensure()
        if self.bar is not None:
            self.bar(t, start, stop)

    def done(self) -> None:
        if self.bar is not None:
            self.bar.done()


def _fmt_val(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _summary_table(summary: dict[str, Any]) -> str:
    return text_table([(k, _fmt_val(v)) for k, v in summary.items()])


_SUMMARY_COLUMNS: frozenset[str] | None = None


def summary_columns() -> frozenset[str]:
    """The recorded columns the run summary reads (so a run keeps only these in memory)."""
    global _SUMMARY_COLUMNS
    if _SUMMARY_COLUMNS is None:
        from .engine.results import columns_read_by
        from .vehicle.summary import summarize
        _SUMMARY_COLUMNS = columns_read_by(lambda c: summarize(c, "completed", 2))
    return _SUMMARY_COLUMNS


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
    _check_outputs({}, folders={"--out": out})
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
        print(text_table(rows))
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
    if record is not None:
        record = list(dict.fromkeys(record))   # a name given twice is one column
    isolate = getattr(args, "isolate", None)
    if isolate not in (None, "all"):
        for name in isolate:
            system.component(name)   # an unknown name: one line naming it
    if getattr(args, "step_timeout", None) is not None and isolate is None:
        raise UsageError("--step-timeout bounds the FMI calls of isolated FMUs: give --isolate too")
    options = RunOptions(out=out, record=record, progress=_Watch(_Progress() if progress else None),
                         fmi_log=getattr(args, "fmi_log", None), h_min=getattr(args, "h_min", None),
                         h_max=getattr(args, "h_max", None), isolate=isolate,
                         step_timeout=getattr(args, "step_timeout", None),
                         realtime=getattr(args, "realtime", None),
                         # the rows go to the CSV; in memory only what the summary reads
                         memory_columns=sorted(summary_columns()))
    return make_master(system, experiment, options)


def _instantiation_failure(m, exc: FMUFileError) -> bool:
    """An FMU that failed in fmi2Instantiate (its constructor raised, a child process died while
    instantiating) once the system was read and checked: a failed run, not bad input."""
    return bool(m.result.columns) and isinstance(exc, FMUInstantiationError)


def _naming_component(m, exc: BaseException) -> str:
    """The message of an FMU error with the component it concerns (found by its FMU's path)."""
    msg = " ".join(str(exc).split())
    if "component '" in msg:
        return msg
    names = [n for n, c in m.system.components.items() if str(c.fmu) and str(c.fmu) in msg]
    return f"component {names[0]!r}: {msg}" if len(names) == 1 else msg


def _execute(m) -> tuple[Any, str | None]:
    """Run ``m``: a signal asks it to stop after the current step (status "interrupted"); an
    FMU failure gives status "failed" and its message."""
    def stop(signum: int) -> bool:
        if getattr(m, "interrupted_by", None) is None:
            m.interrupted_by = signum
        m.interrupt()
        return True

    err = None
    with _SIGNALS.installed(), _SIGNALS.during(stop):
        if _SIGNALS.signum is not None:   # noted just before the run: it stops at its first point
            stop(_SIGNALS.signum)
        try:
            res = m.run()
        except ParameterValueError:
            raise  # bad input (exit 2), not a failed run
        except SimulationError as exc:
            res, err = getattr(exc, "result", None) or m.result, " ".join(str(exc).split())
        except FMUFileError as exc:
            if not _instantiation_failure(m, exc):
                raise FMUFileError(_naming_component(m, exc)) from None
            res, err = m.result, _naming_component(m, exc)
            res.status, res.reason = "failed", err
        except KeyboardInterrupt as exc:  # e.g. an isolated FMU's pending call ended by the signal
            res = m.result
            res.status = "interrupted"
            if getattr(m, "interrupted_by", None) is None:
                m.interrupted_by = getattr(exc, "signum", None) or _SIGNALS.signum or signal.SIGINT
        finally:
            if m.progress is not None and hasattr(m.progress, "done"):
                m.progress.done()
    return res, err


def _summary_of(res) -> dict[str, Any]:
    from .vehicle.summary import summarize
    cols = {c: res.column(c) for c in res.kept_columns()}
    s = summarize(cols, res.status, res.steps)
    s["wall_time_s"] = res.wall_time_s
    realtime = res.realtime   # --realtime: the pacing's overruns
    if realtime is not None:
        s["realtime_factor"] = realtime["factor"]
        s["realtime_overruns"] = realtime["overruns"]
        s["realtime_worst_lateness_s"] = realtime["worst_lateness_s"]
    return s


def _rows_of(res) -> int | None:
    return len(res.memory) if res.memory is not None else None


def _write_json(path: Path, data: Any) -> None:
    from .engine.results import atomic_write
    with atomic_write(path) as f:
        f.write(json.dumps(data, indent=2) + "\n")


def _interrupt_code(m, res) -> int:
    return 128 + int(getattr(m, "interrupted_by", None) or _SIGNALS.signum or signal.SIGINT)


def cmd_run(args) -> int:
    reps = _parse_assignments(args.replace, "--replace")
    sets = _parse_assignments(args.set, "--set")
    out = Path(args.out)
    summary_path = None if args.summary_json in (None, "-") else Path(args.summary_json)
    _check_outputs({"--out": out, "--summary-json": summary_path}, [args.system, *(p for _, p in reps)])
    system = _load_system(args.system, args)
    _apply_replaces(system, reps)
    _apply_sets(system, sets)
    notes = _follow_plant(system, args, sets, reps)
    m = _run_system(system, args, out, progress=sys.stderr.isatty() and not args.quiet,
                    record=args.record or None)
    # a signal during the run stops it (its rows kept); from the run's end on it is noted and the
    # results are finished first (no gap between the two)
    with _SIGNALS.deferred():
        res, err = _execute(m)
        _print_notes(notes)
        summary = _summary_of(res)
        if err:
            summary["reason"] = err
        elif res.reason:
            summary["reason"] = res.reason
        rows = _rows_of(res)
        where = str(out) if rows else f"none written ({out} untouched: the run ended before its first step)"
        if args.summary_json == "-":
            json.dump(summary, sys.stdout, indent=2)
            sys.stdout.write("\n")
            if not args.quiet:
                print(_summary_table(summary), file=sys.stderr)
        else:
            if summary_path is not None:
                _write_json(summary_path, summary)
            if not args.quiet:
                print(_summary_table(summary))
                print(f"results: {where}")
        if err:
            print(f"heactv: simulation failed: {err}", file=sys.stderr)
            return EXIT_FAILED
        if res.status == "interrupted":
            print(f"heactv: interrupted ({_signal_name(getattr(m, 'interrupted_by', None))}) at "
                  f"t={res.end_time:g} s; results {'kept in ' + str(out) if rows else where}", file=sys.stderr)
            return _interrupt_code(m, res)
    if _SIGNALS.signum is not None:   # after the run, while writing: the results are whole
        print(f"heactv: interrupted ({_signal_name(_SIGNALS.signum)}) after the run; its results are "
              f"complete in {out}", file=sys.stderr)
        return _SIGNALS.exit_code()
    return EXIT_OK


def cmd_export_ssp(args) -> int:
    from .engine.results import atomic_path
    from .engine.ssp import export_ssp, write_osp_config
    out = Path(args.out)
    osp_path = out.with_name("OspSystemStructure.xml")
    _check_outputs({"--out": out, "--osp": osp_path if args.osp else None}, [args.system])
    system = _load_system(args.system, args)
    system.experiment = system.experiment.replace(algorithm=args.algorithm, step=args.step).check(
        system.source or system.name)
    _apply_sets(system, _parse_assignments(args.set, "--set"))
    with _SIGNALS.deferred():
        with atomic_path(out) as tmp:
            export_ssp(system, tmp)
        print(out)
        if args.osp:   # FMU paths relative to its folder: written there, under a temporary name
            with atomic_path(osp_path) as tmp:
                write_osp_config(system, tmp)
            print(osp_path)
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
    from .engine.results import read_csv, staged_folder, staged_name
    from .vehicle.plots import plot_results
    p = Path(args.results)
    if not p.is_file():
        raise UsageError(f"results file not found: {p}")
    folder = Path(args.out or p.parent)
    _check_outputs({}, [p], folders={"--out": folder})
    try:
        data = read_csv(p)
    except (ValueError, StopIteration) as exc:
        raise UsageError(f"{p}: not a heactv result CSV ({exc})") from None
    with staged_folder(folder) as stage:
        written = [staged_name(f, stage, folder) for f in plot_results({p.stem: data}, stage, prefix=f"{p.stem}_")]
    for f in written:
        print(f)
    return EXIT_OK


class _Rewrite:
    """A text stream that shows the paths of a staging folder as their final ones."""

    def __init__(self, stream, old: str, new: str):
        self._stream, self._old, self._new = stream, old, new

    def write(self, text: str) -> int:
        return self._stream.write(text.replace(self._old, self._new))

    def __getattr__(self, name):
        return getattr(self._stream, name)


def cmd_compare(args) -> int:
    """The validation report of an FMU swap (:mod:`.studies.compare`, docs/compare.md), each
    system run like ``heactv run`` does; the CSVs, compare.json and the plots are written in a
    staging folder and renamed into ``--out`` (a failed or interrupted comparison delivers the
    CSVs of its runs)."""
    from .engine.results import staged_folder
    from .studies.compare import DEFAULT_TOP, RunOutcome, swap_report
    reps = _parse_assignments(args.replace, "--replace")
    if not reps:
        raise UsageError("compare needs at least one --replace component=PATH.fmu")
    folder = Path(args.out)
    _check_outputs({}, [args.system, *(p for _, p in reps)], folders={"--out": folder})
    systems = {"baseline": _load_system(args.system, args), "swapped": _load_system(args.system, args)}
    _apply_replaces(systems["swapped"], reps)
    notes = _follow_plant(systems["swapped"], args, [], reps)

    def run(system, csv_path: Path) -> RunOutcome:
        m = _run_system(system, args, csv_path, progress=sys.stderr.isatty())
        res, err = _execute(m)
        return RunOutcome(res, err, _summary_of(res), getattr(m, "interrupted_by", None))

    with staged_folder(folder, keep_on_error=lambda f: f.suffix == ".csv") as stage:
        old_out, old_err = sys.stdout, sys.stderr
        sys.stdout, sys.stderr = _Rewrite(old_out, str(stage), str(folder)), _Rewrite(old_err, str(stage), str(folder))
        try:
            code = swap_report(systems, reps, stage, run, experiment_changes=_experiment_overrides(args),
                               top=getattr(args, "top", DEFAULT_TOP))
        finally:
            sys.stdout, sys.stderr = old_out, old_err
    _print_notes(notes)
    return code


# ----------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from .engine.run import isolate_option
    p = _Parser(prog="heactv", description="heactv co-simulation (FMI 2.0 / SSP 1.0)")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    b = sub.add_parser("build-fmus", help="build the subsystem FMUs")
    b.add_argument("names", nargs="*", help="FMUs to build (default: all)")
    b.add_argument("--out", help="output folder (default fmus/build/)")

    i = sub.add_parser("inspect", help="show an FMU's variables or an SSP system")
    i.add_argument("file", help="an .fmu, or a system (.ssp archive, its folder, or .ssd)")

    def run_opts(r, with_out=True):
        r.add_argument("--stop-time", type=_positive_float, dest="stop_time",
                       help="stop time [s] (default: the system's experiment)")
        r.add_argument("--step", type=_positive_float,
                       help="communication step [s] (default: the system's experiment)")
        r.add_argument("--algorithm", choices=["jacobi", "gauss-seidel", "adaptive"], default=None,
                       help="default: the system's own (the default scenario: gauss-seidel; an SSP "
                            "without the heactv annotation: jacobi)")
        r.add_argument("--output-sampling", choices=["consistent", "after-step"], default=None,
                       dest="output_sampling",
                       help="when outputs are read: consistent with the inputs just set (default), or "
                            "right after doStep (libcosim's and ecos' semantics)")
        r.add_argument("--extrapolation", choices=["none", "linear", "quadratic"], default=None,
                       help="extrapolate the coupling signals from past communication points (FMUs that "
                            "declare canInterpolateInputs get input derivatives); default: the system's "
                            "own (none: zero-order hold)")
        r.add_argument("--estimator-mismatch", action="store_true", dest="estimator_mismatch",
                       help="keep the estimator's copies of plant parameters as they are when --set or "
                            "--replace changes the plant (a deliberate model mismatch); by default they follow")
        r.add_argument("--realtime", type=_positive_float, nargs="?", const=1.0, default=None, metavar="FACTOR",
                       help="pace the steps to the wall clock (FACTOR simulated seconds per wall second, "
                            "default 1); the summary reports the overruns")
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
        r.add_argument("--tolerance", type=_positive_float, help="adaptive: rtol = atol of the step-doubling error test")
        r.add_argument("--h-min", type=_positive_float, dest="h_min", help="adaptive: smallest step (default min(step, 0.2 ms))")
        r.add_argument("--h-max", type=_positive_float, dest="h_max", help="adaptive: largest step (default max(step, 0.1 s))")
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
    e.add_argument("--step", type=_positive_float, help="the exported experiment's step [s] (default: the system's own)")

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
    ev.add_argument("--runs", type=_positive_int, default=20, help="number of Monte Carlo runs (default 20)")
    ev.add_argument("--filter", choices=("ekf", "ukf"), default="ekf", help="the estimator's filter (default ekf)")
    ev.add_argument("--out", metavar="DIR", help="write the figures (PNG) here")
    ev.add_argument("--json", metavar="FILE", help="write the evaluation as JSON")
    ev.add_argument("--distance", type=_positive_float, default=None, metavar="M",
                    help="distance of each run [m] (default: the scenario's 50 m)")
    ev.add_argument("--seed-base", type=_nonnegative_int, default=0, metavar="K", help="first evaluation seed (default 0)")
    ev.add_argument("--workers", type=_nonnegative_int, default=1, help="parallel workers (default 1)")
    ev.add_argument("--set", action="append", metavar="COMPONENT.PARAMETER=VALUE",
                    help="a parameter of every run's system (repeatable), e.g. vehicle.W=3776.85; the "
                         "estimator's copies of a plant parameter follow it unless --estimator-mismatch")
    ev.add_argument("--estimator-mismatch", action="store_true", dest="estimator_mismatch",
                    help="keep the estimator's copies of plant parameters at the defaults when --set "
                         "changes the plant (the estimator then works with a wrong model)")
    ev.add_argument("--tune", action="store_true",
                    help="instead: tune q_slip, q_z, the sinkage IMM and the moving-average windows on the "
                         "tuning seeds")

    va = sub.add_parser("validate", help="regenerate the validation against the papers")
    va.add_argument("--out", help="figure folder (default docs/validation when no --out, --json or --doc "
                                  "is given)")
    va.add_argument("--json", help="write the claims (one entry per claim) as JSON")
    va.add_argument("--doc", help="Markdown page to write (needs the figures: --out; default "
                                  "docs/validation.md when the figures go to docs/validation, unless --fast)")
    va.add_argument("--fast", action="store_true", help="short co-simulations, no swap runs (CI)")
    va.add_argument("--build-dir", help="FMU folder (default: the default build folder; built when stale)")

    ac = sub.add_parser("accuracy", help="co-simulation error against the monolithic reference")
    ac.add_argument("--out", help="folder for the figure (default docs/accuracy when no --out, --json or "
                                  "--doc is given)")
    ac.add_argument("--json", help="write the results as JSON to this file")
    ac.add_argument("--doc", help="Markdown page to write (needs the figure: --out; default docs/accuracy.md "
                                  "when the figure goes to docs/accuracy, unless --fast)")
    ac.add_argument("--fast", action="store_true", help="short run (1 s, 4 steps) for CI")
    ac.add_argument("--build-dir", help="FMU folder (default: the default build folder; built when stale)")

    sw = sub.add_parser("sweep", help="parameter sweep on a dask.distributed cluster")
    sw.add_argument("spec", help="SPEC.toml (see docs/performance.md, 'Sweeps')")
    g = sw.add_mutually_exclusive_group()
    g.add_argument("--workers", type=_nonnegative_int, help="LocalCluster worker processes (0: serial in-process; "
                                               "default: the number of cores)")
    g.add_argument("--scheduler", help="address of an existing dask scheduler, tcp://host:port")
    sw.add_argument("--out", default=None, help="output folder (default ./sweep; with --resume: its DIR)")
    sw.add_argument("--resume", metavar="DIR", help="run only the runs of SPEC that DIR/sweep.csv does not "
                                                    "hold yet (an interrupted or failed sweep), then write "
                                                    "the whole table")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.add_argument("--isolate", type=isolate_option, metavar="COMPONENT[,COMPONENT...]|all",
                    help="run these components' FMUs each in a child process in every run (docs/isolation.md)")
    sw.add_argument("--step-timeout", type=_positive_float, dest="step_timeout", metavar="SECONDS",
                    help="bound on every FMI call of an isolated FMU (needs --isolate)")

    be = sub.add_parser("bench", help="speed ratios: master vs FMI floor, vs libcosim, real time, sweep")
    be.add_argument("--json", metavar="FILE", help="also write the figures to FILE")
    be.add_argument("--quick", action="store_true", help="short runs (a smoke test, not for the record)")
    return p


# the studies' commands: imported when run, so that parsing the command line stays cheap
def cmd_evaluate_estimator(args) -> int:
    from .studies.estimation import cmd_evaluate_estimator as command
    args.plant_sets = [(k, _parse_value(v, f"--set {k}")) for k, v in _parse_assignments(args.set, "--set")]
    return command(args)


def cmd_validate(args) -> int:
    from .studies.validation import cmd_validate as command
    return command(args)


def cmd_accuracy(args) -> int:
    from .studies.accuracy import cmd_accuracy as command
    return command(args)


def cmd_sweep(args) -> int:
    from .studies import sweep
    # in-process runs (--workers 0) stop at the next step, like `heactv run`; with workers the
    # signal ends the wait for them (sweep.interrupt says which)
    with _SIGNALS.during(sweep.interrupt):
        return sweep.cmd_sweep(args)


def cmd_bench(args) -> int:
    from .studies.bench import cmd_bench as command
    return command(args)


COMMANDS = {"build-fmus": cmd_build_fmus, "inspect": cmd_inspect, "run": cmd_run,
            "export-ssp": cmd_export_ssp, "fmu-env": cmd_fmu_env, "compare": cmd_compare,
            "plot": cmd_plot, "evaluate-estimator": cmd_evaluate_estimator, "validate": cmd_validate,
            "accuracy": cmd_accuracy, "sweep": cmd_sweep, "bench": cmd_bench}


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def main(argv: Sequence[str] | None = None, *, restore_signals: bool = True,
         early_signals: Sequence[int] = ()) -> int:
    """Run one command; returns the exit status (see the module docstring).  SIGINT, SIGTERM and
    SIGHUP are handled from the first line on (:class:`_Signals`); the previous handlers are put
    back at the end (``restore_signals=False``: ours stay, noting any later signal).
    ``early_signals``: signals received before (the console script's :mod:`heactv.system.entry`
    notes them while this module loads); the first ends the command at once."""
    _SIGNALS.install()
    try:
        if early_signals:
            _SIGNALS.signum = int(early_signals[0])
            print(f"heactv: interrupted ({_signal_name(_SIGNALS.signum)})", file=sys.stderr)
            return _SIGNALS.exit_code()
        return _main(argv)
    finally:
        if restore_signals:
            _SIGNALS.restore()
        else:
            _SIGNALS.hold()


def _main(argv: Sequence[str] | None) -> int:
    debug = False
    undo_warnings = None
    try:
        argv = list(sys.argv[1:] if argv is None else argv)
        debug = "--debug" in argv
        if debug:
            argv.remove("--debug")
        undo_warnings = _install_warnings()
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:
            return int(exc.code or 0)
        if not args.command:
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        code = COMMANDS[args.command](args)
        if code == EXIT_OK and _SIGNALS.signum is not None:   # noted while writing: outputs whole
            print(f"heactv: interrupted ({_signal_name(_SIGNALS.signum)}); the outputs written are complete",
                  file=sys.stderr)
            return _SIGNALS.exit_code()
        return code
    except KeyboardInterrupt as exc:   # before or between runs: nothing half-written
        if debug and not isinstance(exc, Interrupted):
            raise
        signum = getattr(exc, "signum", None) or _SIGNALS.signum or signal.SIGINT
        print(f"heactv: interrupted ({_signal_name(signum)})", file=sys.stderr)
        return 128 + int(signum)
    except ParameterValueError as exc:  # an FMU refused a parameter value: bad input
        if debug:
            raise
        print(f"heactv: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except SimulationError as exc:
        if debug:
            raise
        print(f"heactv: simulation failed: {_one_line(exc)}", file=sys.stderr)
        return EXIT_FAILED
    except (HeactvError, OSError) as exc:
        if debug:
            raise
        print(f"heactv: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    finally:
        if undo_warnings is not None:
            undo_warnings()


def console_main(early_signals: Sequence[int] = ()) -> None:  # pragma: no cover - the process exit itself
    """The ``heactv`` console script (through :mod:`heactv.system.entry`, which notes the signals
    received while this module loads: ``early_signals``): :func:`main`, then everything flushed
    and the process ended with ``os._exit`` and the run's exit code.

    Every file was written whole and closed by then.  ``os._exit`` skips the interpreter's
    teardown, where pythonfmu 0.7.0 FMUs that import numpy/scipy can corrupt the heap
    (libgfortran's exit handlers after pythonfmu's Python shutdown: ``corrupted double-linked
    list``, exit 134 after complete results; docs/fmus.md, "Teardown").  A signal after
    :func:`main` (while cleaning up) is ignored: the outputs are complete.
    """
    code = main(restore_signals=False, early_signals=early_signals)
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
