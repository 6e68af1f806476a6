"""Parameter sweeps: many whole co-simulations on a dask.distributed cluster.

``heactv sweep SPEC.toml [--workers N | --scheduler ADDRESS] [--out DIR]`` (see
docs/performance.md, "Sweeps", for the SPEC format).  The reusable part is
:func:`run_tasks`, which ``heactv evaluate-estimator`` and ``heactv validate`` use too::

    from heactv.system.studies.sweep import run_tasks, TaskFailure
    results = run_tasks(fn, [params0, params1, ...], workers=2)   # LocalCluster, 2 processes
    results = run_tasks(fn, params, scheduler="tcp://host:8786")  # an existing cluster
    results = run_tasks(fn, params, workers=0)                    # in-process, serial

``fn`` must be a module-level (picklable) function of one argument.  The results come back
in the order of ``param_list``; a task whose worker raised (or died) gives a
:class:`TaskFailure` in its place, the other tasks complete.

Facts this module relies on (docs/performance.md):

* pythonfmu FMUs hold the GIL: workers are processes with one thread each
  (``LocalCluster(n_workers=N, threads_per_worker=1, processes=True)``);
* the FMUs are built/checked ONCE in the client; the tasks carry the :class:`System`
  (FMU *paths*), and each worker process extracts each FMU once
  (:func:`heactv.system.engine.fmu.load_fmu` caches by path), not once per task;
* never ``freeInstance`` a pythonfmu FMU (the master only calls ``fmi2FreeInstance``).
"""
from __future__ import annotations

import csv
import itertools
import math
import os
import sys
import time as _time
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from ..engine.console import ProgressBar
from ..engine.errors import SystemDescriptionError, UsageError

__all__ = ["run_tasks", "TaskFailure", "SweepSpec", "load_spec", "parse_spec", "expand",
           "run_one", "run_sweep", "write_table", "plot_sweep", "STATS"]

#: the most runs a SPEC may make (the product of the value counts times ``samples``), checked
#: before anything is allocated; ``HEACTV_SWEEP_MAX_RUNS`` raises it
MAX_RUNS = 100_000


def max_runs() -> int:
    """:data:`MAX_RUNS`, or ``$HEACTV_SWEEP_MAX_RUNS`` (a whole number >= 1)."""
    text = os.environ.get("HEACTV_SWEEP_MAX_RUNS", "").strip()
    if not text:
        return MAX_RUNS
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise UsageError(f"HEACTV_SWEEP_MAX_RUNS={text!r} is not a whole number >= 1")
    return n


#: column statistics a SPEC may ask for: ``"max:vehicle.z"`` etc.
STATS = ("final", "mean", "max", "min")
DISTRIBUTIONS = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("mean", "sigma")}


# ----------------------------------------------------------------------------------------
# generic task runner
# ----------------------------------------------------------------------------------------
@dataclass
class TaskFailure:
    """A task whose function raised (or whose worker died): its parameters and the error."""
    params: Any
    error: str
    traceback: str = ""

    def __bool__(self) -> bool:  # lets ``if result:`` skip failures
        return False


class _Bar:
    """The sweep's progress bar on stderr (only used on a TTY): runs done."""

    def __init__(self, total: int, label: str = "runs"):
        self.total, self.label, self.t0 = total, label, _time.perf_counter()
        self.bar = ProgressBar()

    def __call__(self, done: int, total: int) -> None:
        el = _time.perf_counter() - self.t0
        self.bar.show(done / max(total, 1), f"{done}/{total} {self.label}  {el:6.1f} s", final=done >= total)
        if done >= total:
            self.bar.done()


def _default_progress(n: int, progress: Any) -> Callable[[int, int], None] | None:
    if progress is False or progress is None and not sys.stderr.isatty():
        return None
    if callable(progress):
        return progress
    return _Bar(n)


def run_tasks(fn: Callable[[Any], Any], param_list: Sequence[Any], *, workers: int | None = None,
              scheduler: str | None = None, progress: Any = None,
              on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
    """Run ``fn(p)`` for every ``p`` of ``param_list``; results in the same order.

    Parameters
    ----------
    workers : int, optional
        ``0``: serially in this process (no dask).  ``N >= 1``: a dask.distributed
        ``LocalCluster`` of N worker *processes* with one thread each, started and closed
        here.  Default: ``min(os.cpu_count(), len(param_list))``.
    scheduler : str, optional
        Address of an existing scheduler (``tcp://host:port``): used as it is (``Client``);
        ``workers`` must then be None.
    progress : None, False or callable(done, total)
        None: a progress bar on stderr when it is a TTY; False: none.
    on_result : callable(index, result), optional
        Called in this process as each task finishes (in the order they finish), e.g. to write
        its row at once; what it raises ends the wait (the cluster is closed).

    A task that raises gives a :class:`TaskFailure` (parameters, error, traceback) in its
    place; the others run to the end.
    """
    params = list(param_list)
    n = len(params)
    if scheduler is not None and workers is not None:
        raise UsageError("give either workers or scheduler, not both")
    if workers is None and scheduler is None:
        workers = max(1, min(os.cpu_count() or 1, n))
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 0):
        raise UsageError(f"workers must be a whole number >= 0, got {workers!r}")
    bar = _default_progress(n, progress)
    out: list[Any] = [None] * n
    if n == 0:
        return out
    if scheduler is None and workers == 0:
        for i, p in enumerate(params):
            try:
                out[i] = fn(p)
            except Exception as exc:  # noqa: BLE001 - reported per task
                out[i] = TaskFailure(p, f"{type(exc).__name__}: {exc}", traceback.format_exc())
            if on_result is not None:
                on_result(i, out[i])
            if bar:
                bar(i + 1, n)
        return out
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as exc:  # pragma: no cover
        raise UsageError(f"parallel runs need dask.distributed (pip install 'heactv[sweep]'): {exc}") from None
    cluster = None
    interrupted = False
    try:
        if scheduler is not None:
            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise UsageError(f"cannot connect to the dask scheduler {scheduler!r}: {exc}") from None
        else:
            # each worker process imports this module first (dask_setup: SIGINT ignored there, so a
            # terminal's Ctrl-C, sent to the whole process group, is handled by this process only)
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=40, preload=[__name__])
            client = Client(cluster)
        try:
            futures = [client.submit(fn, p, key=f"heactv-task-{i}-{_time.time_ns()}", pure=False)
                       for i, p in enumerate(params)]
            index = {f.key: i for i, f in enumerate(futures)}
            done = 0
            for fut in as_completed(futures):
                i = index[fut.key]
                try:
                    out[i] = fut.result()
                except Exception as exc:  # noqa: BLE001 - the task's error or a dead worker
                    out[i] = TaskFailure(params[i], f"{type(exc).__name__}: {exc}",
                                         "".join(traceback.format_exception(exc)))
                if on_result is not None:
                    on_result(i, out[i])
                done += 1
                if bar:
                    bar(done, n)
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            _quiet_close(client, interrupted)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        if cluster is not None:
            _quiet_close(cluster, interrupted)
    return out


def dask_setup(worker: Any) -> None:  # pragma: no cover - runs in dask's worker processes
    """dask's preload hook, in each LocalCluster worker process: SIGINT ignored (the client
    process decides; a terminal sends Ctrl-C to the whole process group, and a worker would
    print dask's tracebacks)."""
    import signal
    import threading
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _quiet_close(obj: Any, interrupted: bool) -> None:
    """Close a dask client or cluster; while an interrupt unwinds, silently (its shutdown
    messages, tasks cancelled and workers killed, are not the user's concern then)."""
    import logging
    if not interrupted:
        obj.close()
        return
    loggers = [logging.getLogger(n) for n in ("distributed", "tornado", "asyncio")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        obj.close()
    except BaseException:  # noqa: BLE001 - closing after an interrupt: whatever it raises
        pass
    finally:
        for lg, lv in zip(loggers, levels):
            lg.setLevel(lv)


# ----------------------------------------------------------------------------------------
# the SPEC
# ----------------------------------------------------------------------------------------
@dataclass
class Parameter:
    name: str
    kind: str                 # "values" | "grid" | "random"
    values: list[Any] = field(default_factory=list)
    distribution: str | None = None
    args: dict[str, float] = field(default_factory=dict)


@dataclass
class SweepSpec:
    system: str = "default"   # "default" or a path to an .ssp
    stop_time: float | None = None
    step: float | None = None
    stop_condition: str | None = None   # None: the system's; "none": no stop condition
    algorithm: str | None = None   # None: the system's own
    parameters: list[Parameter] = field(default_factory=list)
    samples: int = 0
    seed: int | None = None
    fixed: dict[str, Any] = field(default_factory=dict)
    summary: list[str] = field(default_factory=list)
    columns: list[tuple[str, str]] = field(default_factory=list)   # (stat, column)
    source: str = "SPEC"


def _num(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise UsageError(f"{where}: {v!r} is not a finite number")
    return float(v)


def parse_spec(data: Mapping[str, Any], source: str = "SPEC", base: Path | None = None) -> SweepSpec:
    """Validate a SPEC (the TOML as a dict); errors are UsageError naming the key."""
    known = {"sweep", "parameters", "fixed", "outputs"}
    extra = set(data) - known
    if extra:
        raise UsageError(f"{source}: unknown section(s) {', '.join(sorted(extra))} "
                         f"(known: {', '.join(sorted(known))})")
    sw = data.get("sweep", {})
    if not isinstance(sw, Mapping):
        raise UsageError(f"{source}: [sweep] must be a table")
    okeys = {"system", "stop_time", "step", "stop_condition", "algorithm", "samples", "seed"}
    bad = set(sw) - okeys
    if bad:
        raise UsageError(f"{source}: [sweep]: unknown key(s) {', '.join(sorted(bad))} "
                         f"(known: {', '.join(sorted(okeys))})")
    spec = SweepSpec(source=source)
    system = sw.get("system", "default")
    if not isinstance(system, str) or not system:
        raise UsageError(f"{source}: sweep.system must be 'default' or a path to an .ssp file")
    if system != "default":
        p = Path(system)
        if not p.is_absolute() and base is not None:
            p = base / p
        if not p.exists():
            raise UsageError(f"{source}: sweep.system: file not found: {p}")
        system = str(p)
    spec.system = system
    for k in ("stop_time", "step"):
        if k in sw:
            v = _num(sw[k], f"{source}: sweep.{k}")
            if v <= 0:
                raise UsageError(f"{source}: sweep.{k} must be > 0, got {v!r}")
            setattr(spec, k, v)
    if spec.stop_time is not None and spec.step is not None:
        _check_span(spec.stop_time, spec.step, f"{source}: sweep")
    if "stop_condition" in sw:
        if not isinstance(sw["stop_condition"], str):
            raise UsageError(f"{source}: sweep.stop_condition must be a string like 'vehicle.x >= 50' or 'none'")
        spec.stop_condition = sw["stop_condition"]
        if spec.stop_condition.strip().lower() != "none":
            from ..engine.master import StopCondition
            StopCondition.parse(spec.stop_condition)
    spec.algorithm = sw.get("algorithm")
    if spec.algorithm is not None and (not isinstance(spec.algorithm, str)
                                       or spec.algorithm not in ("jacobi", "gauss-seidel")):
        raise UsageError(f"{source}: sweep.algorithm must be 'jacobi' or 'gauss-seidel', got {spec.algorithm!r}")
    if "seed" in sw:
        if not isinstance(sw["seed"], int) or isinstance(sw["seed"], bool) or sw["seed"] < 0:
            raise UsageError(f"{source}: sweep.seed must be a whole number >= 0, got {sw['seed']!r}")
        spec.seed = sw["seed"]

    limit = max_runs()
    params = data.get("parameters", {})
    if not isinstance(params, Mapping) or not params:
        raise UsageError(f"{source}: [parameters] is missing or empty: name at least one parameter to vary, "
                         f"e.g. [parameters.\"vehicle.W\"] values = [3000.0, 3500.0]")
    for name, d in params.items():
        where = f"{source}: parameters.{name!r}"
        if "." not in name:
            raise UsageError(f"{where}: the name must be component.parameter")
        if not isinstance(d, Mapping):
            raise UsageError(f"{where}: must be a table with values, grid or distribution")
        kinds = [k for k in ("values", "grid", "distribution") if k in d]
        if len(kinds) != 1:
            raise UsageError(f"{where}: give exactly one of values = [...], grid = {{start, stop, num}} "
                             f"or distribution = 'uniform'|'normal'|'lognormal'")
        kind = kinds[0]
        if kind == "values":
            vals = d["values"]
            if not isinstance(vals, list) or not vals:
                raise UsageError(f"{where}: values must be a non-empty list")
            for v in vals:
                if not isinstance(v, (int, float, bool)) or isinstance(v, float) and not math.isfinite(v):
                    raise UsageError(f"{where}: value {v!r} is not a number or boolean")
            spec.parameters.append(Parameter(name, "values", list(vals)))
        elif kind == "grid":
            g = d["grid"]
            if not isinstance(g, Mapping) or set(g) != {"start", "stop", "num"}:
                raise UsageError(f"{where}: grid must be {{start = .., stop = .., num = ..}}")
            num = g["num"]
            if not isinstance(num, int) or isinstance(num, bool) or num < 1:
                raise UsageError(f"{where}: grid.num must be a whole number >= 1, got {num!r}")
            if num > limit:
                raise UsageError(f"{where}: grid.num = {num} is more than the {limit} runs a sweep may make "
                                 f"(HEACTV_SWEEP_MAX_RUNS raises the limit)")
            a, b = _num(g["start"], f"{where}: grid.start"), _num(g["stop"], f"{where}: grid.stop")
            spec.parameters.append(Parameter(name, "grid", [float(v) for v in np.linspace(a, b, num)]))
        else:
            dist = d["distribution"]
            if dist not in DISTRIBUTIONS:
                raise UsageError(f"{where}: unknown distribution {dist!r} (choose "
                                 f"{', '.join(DISTRIBUTIONS)})")
            need = DISTRIBUTIONS[dist]
            missing = [k for k in need if k not in d]
            extra = set(d) - set(need) - {"distribution"}
            if missing or extra:
                raise UsageError(f"{where}: distribution {dist!r} needs exactly {', '.join(need)}"
                                 + (f" (missing {', '.join(missing)})" if missing else "")
                                 + (f" (unknown {', '.join(sorted(extra))})" if extra else ""))
            args = {k: _num(d[k], f"{where}: {k}") for k in need}
            if dist == "uniform" and not args["high"] > args["low"]:
                raise UsageError(f"{where}: uniform needs high > low")
            if dist in ("normal", "lognormal") and not args[need[1]] >= 0:
                raise UsageError(f"{where}: {need[1]} must be >= 0")
            spec.parameters.append(Parameter(name, "random", distribution=dist, args=args))
    has_random = any(p.kind == "random" for p in spec.parameters)
    if has_random:
        if "samples" not in sw or not isinstance(sw["samples"], int) or isinstance(sw["samples"], bool) \
                or sw["samples"] < 1:
            raise UsageError(f"{source}: random parameters need sweep.samples = N (a whole number >= 1)")
        if spec.seed is None:
            raise UsageError(f"{source}: random parameters need sweep.seed = <integer> (reproducible draws)")
        spec.samples = sw["samples"]
    elif "samples" in sw:
        raise UsageError(f"{source}: sweep.samples is given but no parameter has a distribution")
    n_runs = max(spec.samples, 1)
    for p in spec.parameters:
        if p.kind != "random":
            n_runs *= len(p.values)
    if n_runs > limit:
        counts = " x ".join([str(len(p.values)) for p in spec.parameters if p.kind != "random"]
                            + ([f"{spec.samples} samples"] if spec.samples else []))
        raise UsageError(f"{source}: the sweep makes {n_runs} runs ({counts}), more than the limit of {limit} "
                         f"(HEACTV_SWEEP_MAX_RUNS raises it)")

    fixed = data.get("fixed", {})
    if not isinstance(fixed, Mapping):
        raise UsageError(f"{source}: [fixed] must be a table of \"component.parameter\" = value")
    for k, v in fixed.items():
        if "." not in k:
            raise UsageError(f"{source}: fixed.{k!r}: the name must be component.parameter")
        if k in params:
            raise UsageError(f"{source}: {k!r} is both fixed and varied")
        spec.fixed[k] = v

    outs = data.get("outputs", {})
    if not isinstance(outs, Mapping) or not (outs.get("summary") or outs.get("columns")):
        raise UsageError(f"{source}: [outputs] needs summary = [...] and/or columns = [\"max:vehicle.z\", ...]")
    bad = set(outs) - {"summary", "columns"}
    if bad:
        raise UsageError(f"{source}: [outputs]: unknown key(s) {', '.join(sorted(bad))}")
    from ..vehicle.summary import SUMMARY
    for key in ("summary", "columns"):
        v = outs.get(key, [])
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            example = '["distance_m"]' if key == "summary" else '["max:vehicle.z"]'
            raise UsageError(f"{source}: outputs.{key} must be a list of names, e.g. {key} = {example}; "
                             f"got {v!r}")
    for s in outs.get("summary", []):
        if s not in SUMMARY:
            raise UsageError(f"{source}: outputs.summary: unknown quantity {s!r} (known: {', '.join(SUMMARY)})")
        spec.summary.append(s)
    for c in outs.get("columns", []):
        stat, colon, col = str(c).partition(":")
        if not colon or stat not in STATS or "." not in col:
            raise UsageError(f"{source}: outputs.columns: {c!r} must be STAT:component.variable with STAT "
                             f"one of {', '.join(STATS)}")
        spec.columns.append((stat, col))
    return spec


def _check_span(stop_time: float, step: float, where: str, start_time: float = 0.0) -> None:
    """The run length must be a whole number (>= 1) of steps."""
    span = stop_time - start_time
    n = span / step
    if n < 1 - 1e-9:
        raise UsageError(f"{where}: stop - start = {span!r} s is shorter than one step ({step!r} s)")
    if abs(n - round(n)) > 1e-9 * max(1.0, n):
        raise UsageError(f"{where}: stop - start = {span!r} s is not a whole multiple of the step {step!r} s")


def load_spec(path: str | os.PathLike) -> SweepSpec:
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"sweep SPEC not found: {p}")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"{p}: invalid TOML: {' '.join(str(exc).split())}") from None
    return parse_spec(data, str(p), p.parent)


def expand(spec: SweepSpec) -> list[dict[str, Any]]:
    """The runs: the cartesian product of the ``values``/``grid`` parameters times
    ``samples`` joint draws of the random ones (``numpy.random.default_rng(seed)``, the
    parameters drawn in SPEC order, ``samples`` values each)."""
    det = [p for p in spec.parameters if p.kind != "random"]
    rnd = [p for p in spec.parameters if p.kind == "random"]
    draws: list[dict[str, Any]] = [{}]
    if rnd:
        rng = np.random.default_rng(spec.seed)
        cols = {}
        for p in rnd:
            a = p.args
            if p.distribution == "uniform":
                cols[p.name] = rng.uniform(a["low"], a["high"], spec.samples)
            elif p.distribution == "normal":
                cols[p.name] = rng.normal(a["mean"], a["std"], spec.samples)
            else:
                cols[p.name] = rng.lognormal(a["mean"], a["sigma"], spec.samples)
        draws = [{n: float(c[i]) for n, c in cols.items()} for i in range(spec.samples)]
    runs = []
    for combo in itertools.product(*[p.values for p in det]):
        base = {p.name: v for p, v in zip(det, combo)}
        for d in draws:
            runs.append({**base, **d})
    order = [p.name for p in spec.parameters]
    return [{n: r[n] for n in order} for r in runs]


# ----------------------------------------------------------------------------------------
# one run (a task)
# ----------------------------------------------------------------------------------------
def _stat(stat: str, t: np.ndarray, y: np.ndarray) -> float | None:
    if y is None or len(y) == 0:
        return None
    y = np.asarray(y, dtype=float)
    if stat == "final":
        return float(y[-1])
    if stat == "max":
        return float(np.max(y))
    if stat == "min":
        return float(np.min(y))
    if len(t) < 2 or t[-1] <= t[0]:
        return float(y[-1])
    return float(np.trapezoid(y, t) / (t[-1] - t[0]))   # time mean


def run_one(task: Mapping[str, Any]) -> dict[str, Any]:
    """One whole co-simulation (a sweep task; runs in a worker process).

    ``task``: ``run_id``, ``system`` (a System carrying FMU paths), ``params``
    (``{"comp.param": value}``), ``stop_time``, ``step``, ``stop_condition``,
    ``algorithm``, ``summary`` (names) and ``columns`` ([(stat, column)]).  Returns a row:
    run_id, the parameters, the outputs, status, error, wall_time_s, worker_pid.
    An error of the run is caught and reported in the row (status "failed").
    """
    from ..engine.run import RunOptions, make_master
    from ..vehicle.summary import summarize
    row: dict[str, Any] = {"run_id": task["run_id"], **task["params"]}
    names = [f"{s}" for s in task["summary"]] + [f"{st}:{c}" for st, c in task["columns"]]
    for n in names:
        row[n] = None
    row["status"], row["error"] = "failed", None
    t0 = _time.perf_counter()
    try:
        system = task["system"].copy()
        for k, v in task["params"].items():
            system.set(k, v)
        cond = task["stop_condition"]
        if cond is None:
            cond = system.experiment.stop_condition
        elif str(cond).strip().lower() == "none":
            cond = None
        experiment = system.experiment.replace(step=task["step"], stop_time=task["stop_time"],
                                               algorithm=task["algorithm"])
        experiment.stop_condition = cond
        if experiment.step is None:
            raise UsageError("no step size: give sweep.step (the system does not define one)")
        m = make_master(system, experiment, RunOptions(record=task.get("record"), isolate=task.get("isolate"),
                                                       step_timeout=task.get("step_timeout"),
                                                       memory_columns=task.get("keep")))
        _STATE.master = m
        try:
            if _STATE.signum is not None:   # a signal came between two in-process runs
                m.interrupt()
            res = m.run()
        finally:
            _STATE.master = None
        cols = {c: res.column(c) for c in res.kept_columns()}
        if task["summary"]:
            s = summarize(cols, res.status, res.steps)
            for q in task["summary"]:
                row[q] = s.get(q)
        t = np.asarray(cols["time"], dtype=float)
        for st, c in task["columns"]:
            if c not in cols:
                raise UsageError(f"output column {c!r} was not recorded")
            row[f"{st}:{c}"] = _stat(st, t, cols[c])
        row["status"] = res.status
    except Exception as exc:  # noqa: BLE001 - reported in the row
        row["status"] = "failed"
        row["error"] = " ".join(f"{type(exc).__name__}: {exc}".split())
    row["wall_time_s"] = _time.perf_counter() - t0
    row["worker_pid"] = os.getpid()
    from ..engine import archive as _archive
    row["worker_fmu_extractions"] = len(_archive.extraction_folders())  # FMU contents this process loaded so far
    from ..engine.fmu import instance_counts
    # a worker's later runs reset and reuse the instances of its earlier ones (Instance.acquire)
    row["worker_instantiations"] = instance_counts()["instantiated"]
    return row


def _check_names(system, names: Iterable[str], what: str) -> None:
    from ..engine.fmu import load_fmu
    for n in names:
        comp, _, var = n.partition(".")
        if comp not in system.components:
            raise UsageError(f"{what} {n!r}: unknown component {comp!r} (components: "
                             f"{', '.join(system.components)})")
        fmu = load_fmu(system.components[comp].fmu)
        if var not in fmu.variables:
            raise UsageError(f"{what} {n!r}: component {comp!r} has no variable {var!r}")
        if fmu.variables[var].causality not in ("parameter", "input"):
            raise UsageError(f"{what} {n!r}: has causality {fmu.variables[var].causality!r}; only "
                             f"parameters and inputs can be set")


def _check_values(system, runs, fixed, source: str = "SPEC") -> None:
    """Every varied and fixed value converts to its variable's FMI type (the Integer range, the
    Boolean vocabulary), each checked once."""
    from ..engine.fmu import load_fmu
    from ..engine.checks import convert_value
    seen: set[tuple[str, str]] = set()
    for where, values in [("fixed", fixed), *(("parameters", r) for r in runs)]:
        for n, v in values.items():
            key = (n, repr(v))
            if key in seen:
                continue
            seen.add(key)
            comp, _, var = n.partition(".")
            try:
                convert_value(v, load_fmu(system.components[comp].fmu).variables[var].type, f"{source}: {where}.{n}")
            except SystemDescriptionError as exc:
                raise UsageError(str(exc)) from None


def build_tasks(spec: SweepSpec, build_dir: str | Path | None = None) -> tuple[Any, list[dict[str, Any]]]:
    """The system (FMUs built/checked once, here) and one task per run."""
    import warnings
    if spec.system == "default":
        from ..vehicle.scenario import default_system
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # built for the sweep's algorithm and step, so the estimator's timing follows them
            system = default_system(build_dir, algorithm=spec.algorithm, step=spec.step)
    else:
        from ..engine.ssp import read_ssp
        system = read_ssp(spec.system)
    _check_names(system, [p.name for p in spec.parameters], "varied parameter")
    _check_names(system, spec.fixed, "fixed parameter")
    for k, v in spec.fixed.items():
        system.set(k, v)
    runs = expand(spec)
    _check_values(system, runs, spec.fixed, spec.source)
    for _, c in spec.columns:
        comp, _, var = c.partition(".")
        from ..engine.fmu import load_fmu
        if comp not in system.components or var not in load_fmu(system.components[comp].fmu).variables:
            raise UsageError(f"{spec.source}: outputs.columns: unknown variable {c!r}")
    _check_experiment(spec, system)
    record = None
    if spec.columns and not spec.summary:
        record = list(dict.fromkeys(c for _, c in spec.columns))
    keep = None
    if spec.summary:   # what the summary and the statistics read: kept in memory, nothing else
        from ..engine.results import columns_read_by
        from ..vehicle.summary import summarize
        keep = sorted(columns_read_by(lambda c: summarize(c, "completed", 2)) | {c for _, c in spec.columns})
    tasks = [dict(run_id=i, system=system, params=r, stop_time=spec.stop_time, step=spec.step,
                  stop_condition=spec.stop_condition, algorithm=spec.algorithm, summary=spec.summary,
                  columns=spec.columns, record=record, keep=keep) for i, r in enumerate(runs)]
    return system, tasks


def _check_experiment(spec: SweepSpec, system: Any) -> None:
    """The sweep's experiment on ``system`` checked as a run would, before any run: the step
    and stop time (a whole number of steps), the algorithm, the stop condition's variable."""
    from ..engine.fmu import load_fmu
    from ..engine.master import StopCondition
    where = f"{spec.source}: sweep"
    experiment = system.experiment.replace(step=spec.step, stop_time=spec.stop_time, algorithm=spec.algorithm)
    if experiment.step is None:
        raise UsageError(f"{where}: no step size: give sweep.step (the system does not define one)")
    _check_span(experiment.stop_time, experiment.step, where, experiment.start_time)
    cond = spec.stop_condition if spec.stop_condition is not None else experiment.stop_condition
    if isinstance(cond, str) and cond.strip().lower() == "none":
        cond = None
    try:
        experiment.check(where)
    except UsageError as exc:
        raise UsageError(" ".join(str(exc).split())) from None
    n_steps = round((experiment.stop_time - experiment.start_time) / experiment.step)
    for name, comp in system.components.items():
        if n_steps % comp.rate:
            raise UsageError(f"{where}: component {name!r}: its step {comp.rate}*{experiment.step!r} s does not "
                             f"divide the run length {experiment.stop_time - experiment.start_time!r} s")
    if isinstance(cond, str):
        c = StopCondition.parse(cond)
        comp, _, var = c.variable.partition(".")
        if comp not in system.components or var not in load_fmu(system.components[comp].fmu).variables:
            raise UsageError(f"{where}: stop condition {cond!r}: unknown variable {c.variable!r}")


def _failure_row(task: Mapping[str, Any], failure: TaskFailure) -> dict[str, Any]:
    """The row of a run whose worker died (run_one catches the run's own errors)."""
    return {"run_id": task["run_id"], **task["params"],
            **{q: None for q in task["summary"]}, **{f"{s}:{c}": None for s, c in task["columns"]},
            "status": "failed", "error": failure.error.splitlines()[0] if failure.error else "worker failed",
            "wall_time_s": None, "worker_pid": None, "worker_fmu_extractions": None,
            "worker_instantiations": None}


def run_sweep(spec: SweepSpec, *, workers: int | None = None, scheduler: str | None = None,
              progress: Any = None, build_dir: str | Path | None = None,
              isolate: Sequence[str] | str | None = None, step_timeout: float | None = None,
              done: Mapping[int, Mapping[str, Any]] | None = None,
              on_row: Callable[[dict[str, Any]], None] | None = None,
              built: tuple[Any, list[dict[str, Any]]] | None = None) -> list[dict[str, Any]]:
    """Run every run of ``spec``; one row (dict) per run, in run-id order.  ``isolate`` and
    ``step_timeout``: crash and hang isolation of those components in every run.  ``done``:
    rows of runs already made (``{run_id: row}``, e.g. read back by :func:`read_table`), not run
    again; ``on_row(row)`` is called as each run finishes; ``built``: what :func:`build_tasks`
    returned for ``spec``."""
    system, tasks = built if built is not None else build_tasks(spec, build_dir)
    if isolate not in (None, "all"):
        for n in isolate:
            system.component(n)
    done = dict(done or {})
    todo = [t for t in tasks if t["run_id"] not in done]
    for task in todo:
        task.update(isolate=isolate, step_timeout=step_timeout)
    rows: dict[int, dict[str, Any]] = {i: dict(r) for i, r in done.items()}

    def finished(i: int, r: Any) -> None:
        row = _failure_row(todo[i], r) if isinstance(r, TaskFailure) else r
        rows[row["run_id"]] = row
        if on_row is not None:
            on_row(row)

    if todo:
        run_tasks(run_one, todo, workers=workers, scheduler=scheduler, progress=progress, on_result=finished)
    return [rows[t["run_id"]] for t in tasks if t["run_id"] in rows]


# ----------------------------------------------------------------------------------------
# results
# ----------------------------------------------------------------------------------------
#: the columns of a sweep table after the parameters and the outputs
ROW_TAIL = ("status", "error", "wall_time_s", "worker_pid", "worker_fmu_extractions", "worker_instantiations")


def table_columns(spec: SweepSpec) -> list[str]:
    """The columns of the sweep table: run_id, the parameters, the outputs, :data:`ROW_TAIL`."""
    return ["run_id", *(p.name for p in spec.parameters), *spec.summary,
            *(f"{s}:{c}" for s, c in spec.columns), *ROW_TAIL]


def _cell(v: Any) -> Any:
    return "" if v is None else (repr(v) if isinstance(v, float) else v)


def row_cells(row: Mapping[str, Any], cols: Sequence[str]) -> list[Any]:
    """One CSV row of the table (None as an empty cell, floats exactly: repr)."""
    return [_cell(row.get(c)) for c in cols]


def _parse_cell(text: str) -> Any:
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def read_table(path: str | Path, spec: SweepSpec) -> dict[int, dict[str, Any]]:
    """The finished runs of an earlier (interrupted or failed) sweep of ``spec``:
    ``{run_id: row}`` from its ``sweep.csv``.

    Raises
    ------
    UsageError
        A table of another sweep: other columns, a run id ``spec`` does not make, or a run whose
        parameters differ from ``spec``'s.
    """
    p = Path(path)
    cols = table_columns(spec)
    try:
        with open(p, newline="", encoding="utf-8") as f:
            lines = list(csv.reader(f))
    except FileNotFoundError:
        raise UsageError(f"--resume: {p} not found (no sweep was started there)") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UsageError(f"--resume: cannot read {p}: {' '.join(str(exc).split())}") from None
    if not lines or lines[0] != cols:
        raise UsageError(f"--resume: {p} is the table of another sweep (its columns differ from {spec.source}'s)")
    runs = expand(spec)
    names = [q.name for q in spec.parameters]
    done: dict[int, dict[str, Any]] = {}
    for k, cells in enumerate(lines[1:], start=2):
        if not cells:
            continue
        if len(cells) != len(cols):
            continue   # a row cut by a crash: that run is made again
        row = {c: _parse_cell(v) for c, v in zip(cols, cells)}
        i = row["run_id"]
        if not isinstance(i, int) or not 0 <= i < len(runs) or \
                any(_parse_cell(str(_cell(runs[i][n]))) != row[n] for n in names):
            raise UsageError(f"--resume: {p}:{k}: run {row['run_id']!r} is not a run of {spec.source} "
                             f"(another sweep's table, or the SPEC changed)")
        if row["status"] == "interrupted":
            continue
        done[i] = row
    return done


def write_table(rows: list[dict[str, Any]], out_dir: str | Path, stem: str = "sweep",
                columns: Sequence[str] | None = None) -> tuple[Path, Path]:
    """``sweep.parquet`` (pyarrow) and ``sweep.csv``, one row per run, each written under a
    temporary name and renamed into place."""
    from ..engine.results import atomic_path, atomic_write
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cols = list(columns) if columns is not None else list(dict.fromkeys(k for r in rows for k in r))
    csv_path = out / f"{stem}.csv"
    with atomic_write(csv_path, newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow(row_cells(r, cols))
    pq_path = out / f"{stem}.parquet"
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:  # pragma: no cover
        raise UsageError(f"the Parquet table needs pyarrow (pip install 'heactv[sweep]'): {exc}") from None
    arrays = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        kinds = {type(v) for v in vals if v is not None}
        if kinds and kinds <= {int, float} and float in kinds:
            vals = [None if v is None else float(v) for v in vals]
        arrays[c] = pa.array(vals) if kinds else pa.array(vals, type=pa.string())
    with atomic_path(pq_path) as tmp:
        pq.write_table(pa.table(arrays), tmp)
    return pq_path, csv_path


def plot_sweep(rows: list[dict[str, Any]], varied: Sequence[str], outputs: Sequence[str],
               path: str | Path) -> Path:
    """A grid of scatter plots: each collected output (rows) against each varied parameter
    (columns); failed runs are left out (and counted in the title)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ok = [r for r in rows if r.get("status") in ("completed", "stopped")]
    nf = len(rows) - len(ok)
    nr, nc = max(1, len(outputs)), max(1, len(varied))
    fig, axes = plt.subplots(nr, nc, figsize=(3.2 * nc + 0.6, 2.4 * nr + 0.6), squeeze=False)
    for i, o in enumerate(outputs):
        for j, p in enumerate(varied):
            ax = axes[i][j]
            pts = [(r[p], r[o]) for r in ok if r.get(o) is not None and r.get(p) is not None]
            if pts:
                x, y = zip(*pts)
                ax.plot(np.asarray(x, dtype=float), np.asarray(y, dtype=float), "o", ms=4)
            if i == nr - 1:
                ax.set_xlabel(p)
            if j == 0:
                ax.set_ylabel(o, fontsize=8)
            ax.grid(True, alpha=0.3)
    fig.suptitle(f"sweep: {len(ok)} runs" + (f" ({nf} failed, not shown)" if nf else ""))
    fig.tight_layout()
    from ..engine.results import atomic_path
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return Path(path)


# ----------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------
class _SweepState:
    """What a signal during ``heactv sweep`` acts on (:func:`interrupt`, the CLI's hook)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.in_process = False
        self.master: Any = None


_STATE = _SweepState()


def interrupt(signum: int) -> bool:
    """The CLI's signal hook during a sweep.  In-process runs (``--workers 0``): the current run
    stops after its step and no other starts (True: handled, nothing raised).  With workers:
    False the first time (the CLI raises, ending the wait for the workers), True after (a
    second signal while the cluster closes is only noted)."""
    first = _STATE.signum is None
    if first:
        _STATE.signum = signum
    if _STATE.in_process:
        if _STATE.master is not None:
            _STATE.master.interrupt()
        return True
    return not first


def cmd_sweep(args) -> int:
    """``heactv sweep SPEC``: every row written to ``DIR/sweep.csv`` as its run finishes (so an
    interrupted or failed sweep keeps every finished run, and ``--resume DIR`` makes only the
    missing ones), then the whole table (CSV in run order, Parquet) and the figure."""
    from ..engine.results import StreamedCsv, check_outputs
    spec = load_spec(args.spec)
    if args.step_timeout is not None and args.isolate is None:
        raise UsageError("--step-timeout bounds the FMI calls of isolated FMUs: give --isolate too")
    resume = getattr(args, "resume", None)
    if resume and args.out and os.path.realpath(args.out) != os.path.realpath(resume):
        raise UsageError(f"--out {args.out} and --resume {resume}: a resumed sweep writes into its own folder")
    out = Path(resume or args.out or "sweep")
    if resume and not out.is_dir():
        raise UsageError(f"--resume {out}: no such folder")
    csv_path, pq_path, png_path = out / "sweep.csv", out / "sweep.parquet", out / "sweep.png"
    check_outputs({"sweep.csv": csv_path, "sweep.parquet": pq_path, "sweep.png": png_path},
                  [args.spec, spec.system], folders={"--out": out})
    cols = table_columns(spec)
    done = read_table(csv_path, spec) if resume else {}
    n_total = len(expand(spec))
    _STATE.__init__()
    _STATE.in_process = args.workers == 0 and args.scheduler is None
    started = [False]
    writer: list[StreamedCsv] = []

    def on_row(row: dict[str, Any]) -> None:
        if row.get("status") == "interrupted":   # not finished: made again by --resume
            raise KeyboardInterrupt
        writer[0].writerow(row_cells(row, cols))
        if _STATE.signum is not None:
            raise KeyboardInterrupt

    def open_writer() -> None:
        if not started[0]:
            started[0] = True
            writer.append(StreamedCsv(csv_path, cols, keep_empty=bool(done)))
            for i in sorted(done):
                writer[0].writerow(row_cells(done[i], cols))

    try:
        # everything is checked (build_tasks) before the table is opened
        system, tasks = build_tasks(spec)
        open_writer()
        rows = run_sweep(spec, workers=args.workers, scheduler=args.scheduler,
                         progress=None if not args.quiet else False, isolate=args.isolate,
                         step_timeout=args.step_timeout, done=done, on_row=on_row, built=(system, tasks))
    except KeyboardInterrupt as exc:
        for w in writer:
            w.close()
        signum = getattr(exc, "signum", None) or _STATE.signum or 2
        n = writer[0].rows if writer else 0
        if sys.stderr.isatty() and not args.quiet:
            sys.stderr.write("\n")
        print(f"heactv: interrupted ({_signal_name(signum)}) after {n} of {n_total} runs; the finished runs are "
              f"in {csv_path} (heactv sweep {args.spec} --resume {out} makes the others)", file=sys.stderr)
        return 128 + int(signum)
    except BaseException:
        for w in writer:
            w.close()
        if writer and writer[0].rows:
            print(f"heactv: the {writer[0].rows} finished runs are in {csv_path} "
                  f"(heactv sweep {args.spec} --resume {out} makes the others)", file=sys.stderr)
        raise
    finally:
        _STATE.in_process = False
    for w in writer:
        w.close()
    pq_path, csv_path = write_table(rows, out, columns=cols)
    outputs = list(spec.summary) + [f"{s}:{c}" for s, c in spec.columns]
    png = plot_sweep(rows, [p.name for p in spec.parameters], outputs, png_path)
    failed = [r for r in rows if r["status"] == "failed"]
    for r in failed:
        ps = ", ".join(f"{p.name}={r[p.name]!r}" for p in spec.parameters)
        print(f"heactv: run {r['run_id']} ({ps}) failed: {r['error']}", file=sys.stderr)
    resumed = f" ({len(done)} from the earlier sweep)" if done else ""
    print(f"sweep: {len(rows)} runs{resumed}, {len(rows) - len(failed)} ok, {len(failed)} failed; "
          f"results {pq_path}, {csv_path}, figure {png}")
    return 1 if failed else 0


def _signal_name(signum: int) -> str:
    import signal
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"
