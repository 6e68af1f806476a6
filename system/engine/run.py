"""The one run recipe: ``run(system, options) -> RunResult``.

Every command and every study runs a system through here, so that each runs the system's own
experiment (:class:`~.description.Experiment`: algorithm, step, output sampling, stop
condition, loop iteration) unless it says otherwise, and the master is built in one place
(:func:`make_master`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from .description import Experiment, System
from .errors import UsageError
from .results import RunResult

__all__ = ["RunOptions", "make_master", "run", "isolate_option"]


@dataclass(frozen=True)
class RunOptions:
    """What a run records and how it reports, apart from the experiment.

    Attributes
    ----------
    out : path, optional
        Result CSV, written as the run goes.
    record : list of str, optional
        ``component.variable`` names to record (default: every output).
    keep_in_memory : bool
        Keep the recorded rows in memory (``result.column(name)``).
    progress : callable(t, start, stop), optional
        Called at every communication point.
    fmi_log : list of str, optional
        FMI log categories to switch on (``[]``: all an FMU declares; None: only the status
        categories it declares, debug logging off).
    rates : dict, optional
        ``{component: m}``: multi-rate stepping (Jacobi), instead of the components' own rates.
    loop_tolerance, max_iterations
        Fixed-point iteration of algebraic loops (with ``Experiment.iterate_loops``).
    h_min, h_max : float, optional
        The adaptive algorithm's step limits (default ``min(step, 0.2 ms)`` and
        ``max(step, 0.1 s)``).
    check_finite : bool
        Fail the run on a non-finite output.
    isolate : "all" or list of str, optional
        Components whose FMU runs in a child process (crash and hang isolation).
    step_timeout : float, optional
        Bound [s] on every FMI call of an isolated FMU.
    realtime : float, optional
        Pace the communication points to the wall clock (simulated s per wall s; 1: real time).
    memory_columns : list of str, optional
        With ``keep_in_memory``: keep only these recorded columns in memory (``time`` always);
        the CSV still gets every recorded column.
    master_options : dict
        Further keyword arguments of the master class (e.g. the adaptive master's ``variables``).
    """
    out: str | Path | None = None
    record: Sequence[str] | None = None
    keep_in_memory: bool = True
    progress: Callable[[float, float, float], None] | None = None
    fmi_log: Sequence[str] | None = None
    rates: dict[str, int] | None = None
    loop_tolerance: float = 1e-10
    max_iterations: int = 100
    h_min: float | None = None
    h_max: float | None = None
    check_finite: bool = True
    isolate: Sequence[str] | str | None = None
    step_timeout: float | None = None
    realtime: float | None = None
    memory_columns: Sequence[str] | None = None
    flush_every: int = 1
    master_options: dict[str, Any] = field(default_factory=dict)


def isolate_option(text: str) -> str | list[str]:
    """``--isolate``'s value: ``"all"`` or comma-separated component names (argparse type)."""
    import argparse
    if text.strip() == "all":
        return "all"
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of components or 'all'")
    return names


def make_master(system: System, experiment: Experiment | None = None, options: RunOptions | None = None):
    """The master for ``system`` under ``experiment`` (default: the system's own).

    Raises
    ------
    UsageError
        An experiment that cannot run (no step, stop <= start, unknown algorithm, the adaptive
        algorithm without a tolerance).
    """
    from .master import Master
    ex = (experiment or system.experiment).check(system.source or system.name)
    opt = options or RunOptions()
    if ex.step is None:
        raise UsageError("no step size: give --step (the system does not define one)")
    common = dict(stop_time=ex.stop_time, start_time=ex.start_time, record=opt.record, out=opt.out,
                  keep_in_memory=opt.keep_in_memory, stop_condition=ex.stop_condition,
                  progress=opt.progress, iterate_loops=ex.iterate_loops, check_finite=opt.check_finite,
                  fmi_log=opt.fmi_log, isolate=opt.isolate, step_timeout=opt.step_timeout,
                  realtime=opt.realtime, memory_columns=opt.memory_columns,
                  max_iterations=opt.max_iterations, flush_every=opt.flush_every,
                  output_sampling=ex.output_sampling, extrapolation=ex.extrapolation, **opt.master_options)
    if ex.algorithm == "adaptive":
        from .adaptive import AdaptiveMaster
        if ex.tolerance is None:
            raise UsageError("the adaptive algorithm needs a tolerance (--tolerance TOL)")
        if opt.rates:
            raise UsageError("the adaptive algorithm does not do multi-rate stepping (rates)")
        return AdaptiveMaster(system, tolerance=ex.tolerance, h0=ex.step,
                              h_min=opt.h_min if opt.h_min is not None else min(ex.step, 2e-4),
                              h_max=opt.h_max if opt.h_max is not None else max(ex.step, 0.1),
                              loop_tolerance=opt.loop_tolerance, **common)
    return Master(system, step=ex.step, algorithm=ex.algorithm, rates=opt.rates,
                  tolerance=opt.loop_tolerance, **common)


def run(system: System, experiment: Experiment | None = None, options: RunOptions | None = None,
        **option_fields: Any) -> RunResult:
    """Run ``system`` under ``experiment`` (default: its own) and return the :class:`RunResult`.

    ``option_fields`` are :class:`RunOptions` fields, as a shorthand for ``options``.  On an
    FMU failure raises :class:`~.errors.SimulationError` with ``.result`` set (status
    "failed"), after the results so far are written.
    """
    if option_fields:
        from dataclasses import replace
        options = replace(options or RunOptions(), **option_fields)
    return make_master(system, experiment, options).run()
