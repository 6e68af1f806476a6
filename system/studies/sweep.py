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

from ..engine.errors import SystemDescriptionError, UsageError

__all__ = ["run_tasks", "TaskFailure", "SweepSpec", "load_spec", "parse_spec", "expand",
           "run_one", "run_sweep", "write_table", "plot_sweep", "STATS"]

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
    """A one-line progress bar on stderr (only used on a TTY)."""

    def __init__(self, total: int, label: str = "runs"):
        self.total, self.done, self.label, self.t0 = total, 0, label, _time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        self.done = done
        w = 30
        f = done / max(total, 1)
        el = _time.perf_counter() - self.t0
        sys.stderr.write(f"\r[{'#' * int(w * f):<{w}}] {done}/{total} {self.label}  {el:6.1f} s")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _default_progress(n: int, progress: Any) -> Callable[[int, int], None] | None:
    if progress is False or progress is None and not sys.stderr.isatty():
        return None
    if callable(progress):
        return progress
    return _Bar(n)


def run_tasks(fn: Callable[[Any], Any], param_list: Sequence[Any], *, workers: int | None = None,
              scheduler: str | None = None, progress: Any = None) -> list[Any]:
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
            if bar:
                bar(i + 1, n)
        return out
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as exc:  # pragma: no cover
        raise UsageError(f"parallel runs need dask.distributed (pip install 'heactv[sweep]'): {exc}") from None
    cluster = None
    try:
        if scheduler is not None:
            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise UsageError(f"cannot connect to the dask scheduler {scheduler!r}: {exc}") from None
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=40)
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
                done += 1
                if bar:
                    bar(done, n)
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()
    return out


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
    if "stop_condition" in sw:
        if not isinstance(sw["stop_condition"], str):
            raise UsageError(f"{source}: sweep.stop_condition must be a string like 'vehicle.x >= 50' or 'none'")
        spec.stop_condition = sw["stop_condition"]
        if spec.stop_condition.strip().lower() != "none":
            from ..engine.master import StopCondition
            StopCondition.parse(spec.stop_condition)
    spec.algorithm = sw.get("algorithm")
    if spec.algorithm is not None and spec.algorithm not in ("jacobi", "gauss-seidel"):
        raise UsageError(f"{source}: sweep.algorithm must be 'jacobi' or 'gauss-seidel', got {spec.algorithm!r}")
    if "seed" in sw:
        if not isinstance(sw["seed"], int) or isinstance(sw["seed"], bool):
            raise UsageError(f"{source}: sweep.seed must be an integer, got {sw['seed']!r}")
        spec.seed = sw["seed"]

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


def load_spec(path: str | os.PathLike) -> SweepSpec:
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"sweep SPEC not found: {p}")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{p}: invalid TOML: {exc}") from None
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
    from ..engine.run import RunOptions, run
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
        res = run(system, experiment, RunOptions(record=task.get("record"), isolate=task.get("isolate"),
                                                 step_timeout=task.get("step_timeout")))
        cols = {c: res.column(c) for c in res.columns}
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


def _check_values(system, runs, fixed) -> None:
    from ..engine.fmu import load_fmu
    from ..engine.checks import convert_value
    for values in [fixed, *runs]:
        for n, v in values.items():
            comp, _, var = n.partition(".")
            try:
                convert_value(v, load_fmu(system.components[comp].fmu).variables[var].type, n)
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
    _check_values(system, runs, spec.fixed)
    for _, c in spec.columns:
        comp, _, var = c.partition(".")
        from ..engine.fmu import load_fmu
        if comp not in system.components or var not in load_fmu(system.components[comp].fmu).variables:
            raise UsageError(f"{spec.source}: outputs.columns: unknown variable {c!r}")
    record = None
    if spec.columns and not spec.summary:
        record = list(dict.fromkeys(c for _, c in spec.columns))
    tasks = [dict(run_id=i, system=system, params=r, stop_time=spec.stop_time, step=spec.step,
                  stop_condition=spec.stop_condition, algorithm=spec.algorithm, summary=spec.summary,
                  columns=spec.columns, record=record) for i, r in enumerate(runs)]
    return system, tasks


def run_sweep(spec: SweepSpec, *, workers: int | None = None, scheduler: str | None = None,
              progress: Any = None, build_dir: str | Path | None = None,
              isolate: Sequence[str] | str | None = None, step_timeout: float | None = None) -> list[dict[str, Any]]:
    """Run every run of ``spec``; one row (dict) per run, in run-id order.  ``isolate`` and
    ``step_timeout``: crash and hang isolation of those components in every run."""
    system, tasks = build_tasks(spec, build_dir)
    if isolate not in (None, "all"):
        for n in isolate:
            system.component(n)
    for task in tasks:
        task.update(isolate=isolate, step_timeout=step_timeout)
    results = run_tasks(run_one, tasks, workers=workers, scheduler=scheduler, progress=progress)
    rows = []
    for task, r in zip(tasks, results):
        if isinstance(r, TaskFailure):   # the worker died (run_one catches the run's errors)
            r = {"run_id": task["run_id"], **task["params"],
                 **{q: None for q in task["summary"]}, **{f"{s}:{c}": None for s, c in task["columns"]},
                 "status": "failed", "error": r.error.splitlines()[0] if r.error else "worker failed",
                 "wall_time_s": None, "worker_pid": None, "worker_fmu_extractions": None}
        rows.append(r)
    return rows


# ----------------------------------------------------------------------------------------
# results
# ----------------------------------------------------------------------------------------
def write_table(rows: list[dict[str, Any]], out_dir: str | Path, stem: str = "sweep") -> tuple[Path, Path]:
    """``sweep.parquet`` (pyarrow) and ``sweep.csv``, one row per run."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cols = list(dict.fromkeys(k for r in rows for k in r))
    csv_path = out / f"{stem}.csv"
    with open(csv_path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r.get(c) is None else (repr(r[c]) if isinstance(r[c], float) else r[c])
                        for c in cols])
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
    pq.write_table(pa.table(arrays), pq_path)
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
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


# ----------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------
def cmd_sweep(args) -> int:
    spec = load_spec(args.spec)
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers must be >= 0, got {args.workers}")
    if args.step_timeout is not None and args.isolate is None:
        raise UsageError("--step-timeout bounds the FMI calls of isolated FMUs: give --isolate too")
    rows = run_sweep(spec, workers=args.workers, scheduler=args.scheduler,
                     progress=None if not args.quiet else False, isolate=args.isolate,
                     step_timeout=args.step_timeout)
    out = Path(args.out)
    pq_path, csv_path = write_table(rows, out)
    outputs = list(spec.summary) + [f"{s}:{c}" for s, c in spec.columns]
    png = plot_sweep(rows, [p.name for p in spec.parameters], outputs, out / "sweep.png")
    failed = [r for r in rows if r["status"] == "failed"]
    for r in failed:
        ps = ", ".join(f"{p.name}={r[p.name]!r}" for p in spec.parameters)
        print(f"heactv: run {r['run_id']} ({ps}) failed: {r['error']}", file=sys.stderr)
    print(f"sweep: {len(rows)} runs, {len(rows) - len(failed)} ok, {len(failed)} failed; "
          f"results {pq_path}, {csv_path}, figure {png}")
    return 1 if failed else 0
