"""``heactv bench [--json FILE] [--quick]``: speed as ratios measured in one process run.

Figures (docs/performance.md has the definitions, the targets and the recorded numbers):

* ``master_overhead_ratio``: time per macro-step of our master's stepping loop on the
  plain default system (Jacobi, outputs sampled after doStep: the loop makes exactly these
  calls) divided by that of the minimal bare FMI calls (each FMU's fmi2SetReal of its
  connected inputs, fmi2DoStep, fmi2GetReal of its outputs, with preallocated buffers, in a
  tight loop, same FMU instances, same step).  Target <= 1.25.
  ``*_consistent_jacobi`` and ``*_gauss_seidel``: the same for the default (consistent)
  output sampling, whose step also re-reads the direct-feedthrough outputs after their inputs
  change; ``master_logic_ratio*``: a loop divided by the *same-calls floor*, the FMI calls it
  made, recorded step by step with the values set and replayed raw on freshly initialized FMUs
  (same trajectory, same work inside the FMUs): the cost of the master's own logic.
  ``gs_logic_ratio`` and ``jacobi_logic_ratio`` are those of Gauss-Seidel and consistent Jacobi
  (target <= 1.10 each).
* ``libcosim_speed_ratio``: libcosim's stepping time on the same .ssp and step divided by
  ours (best of 3 alternated runs each).  libcosim runs in a child process (it unloads FMUs); both are timed around the
  stepping only (libcosim: ``execution.step(n)`` in the child; ours: :meth:`Master.stepping`'s run).
  Target >= 1.5.
* ``realtime_factor``: simulated time / wall time of the default scenario (the run of
  ``heactv run``: 8 FMUs with sensors and estimator, Gauss-Seidel) at the default step (whole
  run: instantiate, initialize, step).  Target >= 50.  Also ``realtime_factor_plain_system``
  (6 FMUs, truth-fed controller, Jacobi) and with the quasi-static plenum FMU (``plenum_qs``)
  in place of the dynamic one.
* ``cosim_vs_monolithic_ratio``: our co-simulation wall time / the monolithic reference's
  (:class:`heactv.system.studies.monolithic.MonolithicSystem`), same horizon and output step.
* ``pythonfmu_floor_us``: one fmi2SetReal/fmi2DoStep/fmi2GetReal per step of a heactv FMU
  with no state and no physics (built in a temporary folder), raw calls; with it
  ``realtime_bound_zero_physics``, the real-time factor 8 such FMUs (the default scenario's
  count) would allow at the default step with a master that cost nothing.
* ``estimator_step_us``: one sample of the estimator filter (predict + the updates) as the
  default system runs it (``heactv.system.vehicle.scenario.estimation_parameters()``: since
  issue 16 sinkage_model 3 with the heave balance's soil scale, the flow balance's update every
  sample); ``estimator_step_us_ekf`` / ``_ukf``: the component's default (sinkage_model 2) with
  the EKF / UKF.
* ``sweep_speedup_2_workers``: a 16-run sweep (10 s runs) with 1 worker process vs 2 (wall time of
  :func:`heactv.system.studies.sweep.run_tasks` on a started, warmed-up LocalCluster; ``_cold``:
  run_tasks starting its own cluster, worker start and FMU extraction included).  Target >= 1.7.
"""
from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..engine.errors import UsageError
from ..engine.algorithms import SteppingAlgorithm
from ..engine.master import Master
from ..engine.run import RunOptions, run
from ..vehicle.scenario import default_system, plain_system

__all__ = ["run_bench", "machine_info", "KEYS"]

KEYS = ("master_overhead_ratio", "libcosim_speed_ratio", "realtime_factor", "cosim_vs_monolithic_ratio",
        "estimator_step_us", "sweep_speedup_2_workers", "isolated_call_us", "startup_s", "gs_logic_ratio",
        "jacobi_logic_ratio", "libcosim_whole_process_ratio", "adaptive_wall_ratio")
#: the targets of the issue "Speed" (docs/performance.md)
TARGETS = {"realtime_factor": (">=", 25.0), "startup_s": ("<=", 0.6), "estimator_step_us": ("<=", 150.0),
           "gs_logic_ratio": ("<=", 1.10), "jacobi_logic_ratio": ("<=", 1.10),
           "libcosim_whole_process_ratio": (">=", 2.0),
           "sweep_speedup_2_workers": (">=", 1.8), "master_overhead_ratio": ("<=", 1.25),
           "libcosim_speed_ratio": (">=", 1.5), "adaptive_wall_ratio": ("<=", 0.6)}


def machine_info() -> dict[str, Any]:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    vers = {}
    for mod in ("fmpy", "pythonfmu", "numpy", "scipy", "dask", "distributed", "pyarrow", "libcosimpy"):
        try:
            from importlib.metadata import version
            vers[mod] = version(mod)
        except Exception:  # noqa: BLE001
            vers[mod] = None
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "versions": vers}


def _run_for(system, horizon: float, **experiment_changes: Any):
    """A run of ``system``'s own experiment over ``horizon`` seconds (no stop condition), rows not
    kept: the figures of record are the system's algorithm at its step."""
    experiment = system.experiment.replace(stop_time=system.experiment.start_time + horizon, **experiment_changes)
    experiment.stop_condition = None
    return run(system, experiment, RunOptions(keep_in_memory=False))


class _Timed(SteppingAlgorithm):
    """Another stepping scheme, timed on its master (setup and initialization excluded)."""

    def __init__(self, inner: SteppingAlgorithm):
        self.inner = inner

    def run(self, m, observers, rec_keys):
        t0 = time.perf_counter()
        self.inner.run(m, observers, rec_keys)
        m.loop_time = time.perf_counter() - t0


class _TimedMaster(Master):
    """Our master with its stepping timed."""
    loop_time = 0.0

    def stepping(self):
        return _Timed(super().stepping())


class _BareFloor(SteppingAlgorithm):
    """The bare FMI floor instead of the master's stepping: per step and FMU one fmi2SetReal
    (connected inputs), fmi2DoStep, one fmi2GetReal (all outputs), preallocated buffers, no
    transfer between the FMUs (inputs held)."""

    def run(self, m, observers, rec_keys):
        calls = []
        for n in m.names:
            inst = m.instances[n]
            fmu = m.fmus[n]
            ins = [v for v in fmu.inputs if (n, v.name) in m.src_of]
            pin = inst.port([v.name for v in ins])
            for i, v in enumerate(ins):
                pin.values[i] = m.inputs_now[(n, v.name)]
            pout = inst.port([v.name for v in fmu.outputs])
            calls.append((inst.component, inst.fmi2SetReal, inst.fmi2DoStep, inst.fmi2GetReal, pin, pout))
        h, start, n_steps = m.h, m.start, m.n_steps
        t0 = time.perf_counter()
        for k in range(n_steps):
            t = start + k * h
            for comp, setr, dostep, getr, pin, pout in calls:
                setr(comp, pin.vrs, pin.n, pin.values)
                dostep(comp, t, h, 1)
                getr(comp, pout.vrs, pout.n, pout.values)
        m.loop_time = time.perf_counter() - t0
        m.result.status, m.result.steps = "completed", n_steps


class _BareMaster(Master):
    """Initialized exactly like our master, then the bare FMI floor (:class:`_BareFloor`)."""
    loop_time = 0.0

    def stepping(self):
        return _BareFloor()


class _Recorded(SteppingAlgorithm):
    """``inner`` run to the end with every FMI call recorded, step by step, with the values set:
    :attr:`steps` ``[k]`` is step ``k``'s list of ``(component, kind, value references, values)``
    (kind "set", "get" or "step"; values: the set ones, None otherwise)."""

    def __init__(self, inner: SteppingAlgorithm, calls: list[Any], raw: dict[str, tuple]):
        self.inner, self.calls, self.raw = inner, calls, raw
        self.steps: list[list[Any]] = []

    def run(self, m, observers, rec_keys):
        marks: list[int] = []
        record = m.record
        m.record = lambda obs, t, keys: (marks.append(len(self.calls)), record(obs, t, keys))
        try:
            self.inner.run(m, observers, rec_keys)
        finally:
            m.record = record
            for inst in m.instances.values():
                inst.fmi2SetReal, inst.fmi2GetReal, inst.fmi2DoStep = self.raw[inst.name]
        self.steps = [self.calls[a:b] for a, b in zip(marks, marks[1:])]


class _RecordingMaster(Master):
    """Our master with every FMI call of its stepping recorded at the raw FMI functions (each
    instance's ``fmi2SetReal``/``fmi2GetReal``/``fmi2DoStep``, wrapped before the loop is built,
    so the lean loops, which call them directly, are recorded too)."""

    def stepping(self):
        calls: list[Any] = []
        raw = {}
        for inst in self.instances.values():
            setr, getr, dostep = raw[inst.name] = (inst.fmi2SetReal, inst.fmi2GetReal, inst.fmi2DoStep)

            def sp(comp, vrs, n, vals, f=setr, c=inst.name):
                calls.append((c, "set", tuple(vrs[:n]), tuple(vals[:n])))
                return f(comp, vrs, n, vals)

            def gp(comp, vrs, n, vals, f=getr, c=inst.name):
                calls.append((c, "get", tuple(vrs[:n]), None))
                return f(comp, vrs, n, vals)

            def ds(comp, t, h, no_set_prior, f=dostep, c=inst.name):
                calls.append((c, "step", None, None))
                return f(comp, t, h, no_set_prior)
            inst.fmi2SetReal, inst.fmi2GetReal, inst.fmi2DoStep = sp, gp, ds
        self.recorded = _Recorded(super().stepping(), calls, raw)
        return self.recorded


class _SameCallsFloor(SteppingAlgorithm):
    """The same-calls floor: the FMI calls our loop made, step by step (:class:`_Recorded`),
    replayed raw on freshly initialized FMUs with the values our loop set (copied into
    preallocated buffers), so the FMUs follow our loop's trajectory and do the same work; no
    master logic.  Our loop / this = the cost of the master's own logic.  (Replaying one step's
    calls with frozen inputs, as this floor did before, lets the FMUs settle and work less.)"""

    def __init__(self, steps: list[list[Any]]):
        self.steps = steps

    def run(self, m, observers, rec_keys):
        import ctypes
        bufs: dict[tuple, tuple] = {}
        program = []
        for calls in self.steps:
            ops = []
            for c, kind, vrs, values in calls:
                inst = m.instances[c]
                if kind == "step":
                    ops.append((inst.fmi2DoStep, inst.component, None, 0, None, None))
                    continue
                key = (c, kind, vrs)
                if key not in bufs:
                    bufs[key] = ((ctypes.c_uint * len(vrs))(*vrs), (ctypes.c_double * len(vrs))())
                vr_arr, val_arr = bufs[key]
                fn = inst.fmi2SetReal if kind == "set" else inst.fmi2GetReal
                ops.append((fn, inst.component, vr_arr, len(vrs), val_arr, values))
            program.append(ops)
        h, start = m.h, m.start
        t0 = time.perf_counter()
        for k, ops in enumerate(program):
            t = start + k * h
            for fn, comp, vrs, nv, vals, values in ops:
                if vrs is None:
                    fn(comp, t, h, 1)
                    continue
                if values is not None:
                    vals[:nv] = values
                fn(comp, vrs, nv, vals)
        m.loop_time = time.perf_counter() - t0
        m.steps_timed = len(program)
        m.calls_per_step = len(program[1]) if len(program) > 1 else len(program[0])
        m.result.status, m.result.steps = "completed", len(program)


class _SameCallsFloorMaster(Master):
    """A master initialized like ours whose stepping is the replay of ``steps``
    (:class:`_SameCallsFloor`)."""
    loop_time = 0.0

    def __init__(self, system, steps, **kw):
        super().__init__(system, **kw)
        self.steps = steps

    def stepping(self):
        return _SameCallsFloor(self.steps)


def _same_calls_floor(system, **kw) -> tuple[float, int]:
    """Per-step time of the same-calls floor of our loop on ``system`` (``kw``: the Master's),
    and the number of FMI calls per step."""
    rec = _RecordingMaster(system, **kw)
    rec.run()
    f = _SameCallsFloorMaster(system, rec.recorded.steps, **kw)
    f.run()
    return f.loop_time / f.steps_timed, f.calls_per_step


class _UnbatchedMaster(_TimedMaster):
    """The master before the batched exchange (one fmi2Get/SetReal per variable)."""

    def exchange_plan(self, due):
        return None


#: the loops measured by :func:`bench_overhead`: (key suffix, algorithm, output sampling)
OVERHEAD_MODES = (("", "jacobi", "after-step"),
                  ("_consistent_jacobi", "jacobi", None),
                  ("_gauss_seidel", "gauss-seidel", None))


def bench_overhead(system, step: float, n: int, repeats: int) -> dict[str, Any]:
    """Per stepping mode (:data:`OVERHEAD_MODES`): our loop vs the minimal floor (one
    set/doStep/get per FMU) and vs the same-calls floor (the calls that mode makes).

    The figure of record, ``master_overhead_ratio``, is Jacobi with the outputs sampled right
    after ``doStep`` (libcosim's semantics): the loop then makes exactly the floor's calls, one
    ``fmi2SetReal``, ``fmi2DoStep`` and ``fmi2GetReal`` per FMU.  The consistent modes (the
    default sampling) also re-read the direct-feedthrough outputs after their inputs change,
    which the minimal floor does not do; their ``master_logic_ratio*`` compare them with the
    same calls made bare."""
    _run_for(system, 10 * step, step=step, algorithm="jacobi")   # warm-up (imports, caches)
    out: dict[str, Any] = {}
    for suffix, alg, sampling in OVERHEAD_MODES:
        ours, bare, same, unbatched = [], [], [], []
        kw = dict(step=step, stop_time=n * step, keep_in_memory=False, algorithm=alg)
        if sampling is not None:
            kw["output_sampling"] = sampling
        calls = None
        for _ in range(repeats):   # alternate, keep the best of each (least disturbed)
            m = _TimedMaster(system, **kw)
            m.run()
            ours.append(m.loop_time / n)
            b = _BareMaster(system, **kw)
            b.run()
            bare.append(b.loop_time / n)
            same_s, calls = _same_calls_floor(system, **kw)
            same.append(same_s)
            if suffix == "_consistent_jacobi":
                u = _UnbatchedMaster(system, **kw)
                u.run()
                unbatched.append(u.loop_time / n)
        out.update({f"master_overhead_ratio{suffix}": min(ours) / min(bare),
                    f"ours_step_ms{suffix}": min(ours) * 1e3, f"bare_step_ms{suffix}": min(bare) * 1e3,
                    f"master_logic_ratio{suffix}": min(ours) / min(same),
                    f"same_calls_floor_step_ms{suffix}": min(same) * 1e3,
                    f"fmi_calls_per_step{suffix}": calls})
        if unbatched:
            out["master_overhead_ratio_unbatched_exchange"] = min(unbatched) / min(bare)
            out["unbatched_step_ms"] = min(unbatched) * 1e3
    rec = _TimedMaster(system, step=step, stop_time=n * step)   # consistent Jacobi, every output recorded in memory
    rec.run()
    out["ours_recording_step_ms"] = rec.loop_time / n * 1e3
    out["master_overhead_ratio_recording"] = (rec.loop_time / n) / (out["bare_step_ms"] * 1e-3)
    return out


_CHILD = r"""
import sys, time, json
from libcosimpy import _internal
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
log_output_level(CosimLogLevel.ERROR)
ssp, step_ns, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
try:
    ex = CosimExecution.from_ssp_file(ssp, step_size=step_ns)
except AssertionError:
    print("libcosim error:", _internal.get_last_error_message(), file=sys.stderr); sys.exit(3)
ok = ex.step(1)          # first step (initialization happens here), not timed
t0 = time.perf_counter()
ok = ok and ex.step(n)
dt = time.perf_counter() - t0
if not ok:
    print("libcosim step failed:", _internal.get_last_error_message(), file=sys.stderr); sys.exit(4)
print(json.dumps({"loop_s": dt, "steps": n}))
"""


def bench_libcosim(system, step: float, n: int, repeats: int = 3) -> dict[str, Any]:
    """libcosim per step / ours on the same .ssp and step, ``n`` steps, best of ``repeats``
    alternated runs of each (both sides the least disturbed run)."""
    from ..engine.ssp import export_ssp
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        return {"libcosim_speed_ratio": None, "libcosim_note": "libcosimpy not installed"}
    theirs, ours = [], []
    with tempfile.TemporaryDirectory(prefix="heactv_bench_") as tmp:
        ssp = export_ssp(system, Path(tmp) / "bench.ssp")
        for _ in range(repeats):
            proc = subprocess.run([sys.executable, "-c", _CHILD, str(ssp), str(round(step * 1e9)), str(n)],
                                  capture_output=True, text=True, timeout=1800)
            if proc.returncode != 0:
                return {"libcosim_speed_ratio": None, "libcosim_note": proc.stderr.strip()[-500:]}
            lc = json.loads(proc.stdout.strip().splitlines()[-1])
            theirs.append(lc["loop_s"] / n)
            m = _TimedMaster(system, step=step, stop_time=(n + 1) * step, keep_in_memory=False,
                             output_sampling="after-step")   # libcosim's semantics
            m.run()
            ours.append(m.loop_time / (n + 1))
    return {"libcosim_speed_ratio": min(theirs) / min(ours), "libcosim_step_ms": min(theirs) * 1e3,
            "ours_after_step_ms": min(ours) * 1e3, "libcosim_repeats": repeats,
            "libcosim_step_ms_all": [round(v * 1e3, 4) for v in theirs],
            "ours_after_step_ms_all": [round(v * 1e3, 4) for v in ours]}


def _whole_process_s(argv: list[str], repeats: int) -> float:
    """The best wall time [s] of ``repeats`` runs of a child process (start-up included)."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=1800)
        dt = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(argv[:4])}...: exit {proc.returncode}: {proc.stderr.strip()[-300:]}")
        best = min(best, dt)
    return best


def bench_startup(repeats: int) -> dict[str, Any]:
    """``startup_s``: ``heactv run --stop-time 0.01`` of the default scenario as a whole process
    (best of ``repeats``; the FMUs built and their extractions cached by an untimed first run).
    Beside it the import bound: a process that only imports what the eight FMUs import
    (numpy, scipy.optimize for the terrain, filterpy for the estimator, whose filterpy.kalman
    imports scipy.stats), which no start-up can go below while the FMUs run in-process."""
    with tempfile.TemporaryDirectory(prefix="heactv_bench_") as tmp:
        run = [sys.executable, "-m", "heactv.system.cli", "run", "--stop-time", "0.01", "--quiet",
               "--out", str(Path(tmp) / "r.csv")]
        _whole_process_s(run, 1)
        imports = [sys.executable, "-c", "import numpy, scipy.optimize, filterpy.kalman"]
        return {"startup_s": _whole_process_s(run, repeats), "startup_import_bound_s": _whole_process_s(imports, repeats),
                "python_startup_s": _whole_process_s([sys.executable, "-c", "pass"], repeats)}


def bench_whole_process_libcosim(system, horizon: float, step: float, repeats: int) -> dict[str, Any]:
    """``libcosim_whole_process_ratio``: libcosim's whole process (import, load the exported .ssp,
    ``horizon`` seconds at ``step``) / ours (``heactv run`` of the same .ssp with libcosim's
    semantics: Jacobi, outputs sampled after doStep), best of ``repeats`` each."""
    from ..engine.ssp import export_ssp
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        return {"libcosim_whole_process_ratio": None, "libcosim_note": "libcosimpy not installed"}
    with tempfile.TemporaryDirectory(prefix="heactv_bench_") as tmp:
        exported = system.copy()
        exported.experiment = exported.experiment.replace(step=step, stop_time=horizon, algorithm="jacobi",
                                                          output_sampling="after-step")
        exported.experiment.stop_condition = None
        ssp = export_ssp(exported, Path(tmp) / "bench.ssp")
        n = int(round(horizon / step))
        theirs = _whole_process_s([sys.executable, "-c", _CHILD, str(ssp), str(round(step * 1e9)), str(n - 1)],
                                  repeats)
        ours = _whole_process_s([sys.executable, "-m", "heactv.system.cli", "run", str(ssp), "--quiet",
                                 "--out", str(Path(tmp) / "r.csv")], repeats)
    return {"libcosim_whole_process_ratio": theirs / ours, "libcosim_whole_process_s": theirs,
            "ours_whole_process_s": ours, "whole_process_horizon_s": horizon, "whole_process_step_s": step}


def bench_realtime(system, horizon: float) -> dict[str, Any]:
    """``realtime_factor``: the default scenario as ``heactv run`` runs it (sensors, estimator,
    its algorithm, Gauss-Seidel), at the default step, whole run (instantiate, initialize,
    step) after a short warm-up run; ``realtime_factor_plain_system``: the same for the 6-FMU
    plain system (truth-fed controller, Jacobi)."""
    from ..vehicle.scenario import default_system
    from ...fmus.build import ensure_fmus
    step = system.experiment.step or 0.01
    out: dict[str, Any] = {"realtime_horizon_s": horizon}
    r = _run_for(system, horizon, step=step)
    out.update({"realtime_factor_plain_system": horizon / r.wall_time_s, "realtime_wall_plain_system_s": r.wall_time_s,
                "dostep_share_plain_system": sum(r.dostep_time_s.values()) / r.wall_time_s,
                "dostep_s_per_fmu_plain_system": {k: round(v, 4) for k, v in r.dostep_time_s.items()}})
    full = default_system(estimation=True)
    # warm-up like the plain system's (the FMUs' first import of filterpy is not a step cost)
    _run_for(full, 10 * step, step=step)
    r3 = _run_for(full, horizon, step=step)
    out.update({"realtime_factor": horizon / r3.wall_time_s, "realtime_wall_s": r3.wall_time_s,
                "dostep_share": sum(r3.dostep_time_s.values()) / r3.wall_time_s,
                "dostep_s_per_fmu": {k: round(v, 4) for k, v in r3.dostep_time_s.items()}})
    try:
        qs = system.copy()
        qs.components["plenum"].fmu = ensure_fmus(["plenum_qs"])["plenum_qs"]
        # its F_lift depends directly on plate_gap_rate: an algebraic loop with the vehicle
        r2 = _run_for(qs, horizon, step=step, iterate_loops=True)
        out["realtime_factor_quasi_static_plenum"] = horizon / r2.wall_time_s
    except Exception as exc:  # noqa: BLE001 - optional figure
        out["realtime_factor_quasi_static_plenum"] = None
        out["quasi_static_note"] = " ".join(str(exc).split())[:300]
    return out


#: a heactv FMU with no state and no physics (y = k u): what pythonfmu and our shim cost per step
_TRIVIAL_MODEL = """\"\"\"bench: the pythonfmu floor (no state, no physics).\"\"\"
from dataclasses import dataclass

import numpy as np

from ._params import Parameters, param
from ._subsystem import Signal, Subsystem


@dataclass(frozen=True)
class PassParams(Parameters):
    k: float = param(1.0, "1", "bench", doc="gain")


class Pass(Subsystem):
    params_class = PassParams
    inputs = (Signal("u", "1", "input"),)
    outputs = (Signal("y", "1", "output"),)
    feedthrough = {"y": ("u",)}
    continuous = False
    max_step = float("inf")

    def outputs_of(self, t, x, u):
        return np.array([self.params.k * u[0]])
"""
_TRIVIAL_SHIM = """from heactv.fmus._slave import SubsystemSlave
from heactv.components.bench_pass import Pass


class HeactvBenchPass(SubsystemSlave):
    model_class = Pass
    description = "bench: y = k u, no state"
"""


def bench_pythonfmu_floor(step: float, n: int, repeats: int, n_fmus: int) -> dict[str, Any]:
    """The cost of one set/doStep/get per step of a heactv FMU with no state and no physics
    (built here, in a child process), raw ctypes calls with preallocated buffers; and the
    real-time factor that ``n_fmus`` such FMUs would allow with a master costing nothing."""
    import shutil
    from ...fmus.build import COMPONENTS
    from ...fmus.build import build_in_subprocess
    from ..engine.fmu import Instance, load_fmu
    with tempfile.TemporaryDirectory(prefix="heactv_bench_floor_") as tmp:
        comp = Path(tmp, "components")
        shutil.copytree(COMPONENTS, comp, ignore=shutil.ignore_patterns("__pycache__"))
        (comp / "bench_pass.py").write_text(_TRIVIAL_MODEL)
        shim = Path(tmp, "bench_pass_fmu.py")
        shim.write_text(_TRIVIAL_SHIM)
        path, = build_in_subprocess([shim], Path(tmp), components_dir=comp)
        inst = Instance(load_fmu(path), "floor")
        try:
            inst.setup_experiment(0.0)
            inst.enter_initialization_mode()
            inst.exit_initialization_mode()
            pin, pout = inst.port(["u"]), inst.port(["y"])
            setr, dostep, getr, c = inst.fmi2SetReal, inst.fmi2DoStep, inst.fmi2GetReal, inst.component
            best = math.inf
            for r in range(repeats):
                t0 = time.perf_counter()
                for k in range(n):
                    pin.values[0] = 0.5
                    setr(c, pin.vrs, 1, pin.values)
                    dostep(c, (r * n + k) * step, step, 1)
                    getr(c, pout.vrs, 1, pout.values)
                best = min(best, (time.perf_counter() - t0) / n)
        finally:
            inst.free()
    return {"pythonfmu_floor_us": best * 1e6, "pythonfmu_floor_fmus": n_fmus,
            "realtime_bound_zero_physics": step / (n_fmus * best)}


def bench_monolithic(system, horizon: float) -> dict[str, Any]:
    import numpy as np
    from .monolithic import MonolithicSystem
    step = system.experiment.step or 0.01
    r = _run_for(system, horizon, step=step)
    times = np.arange(0.0, horizon + 0.5 * step, step)
    t0 = time.perf_counter()
    from .accuracy import HOLDS
    MonolithicSystem(system, holds=HOLDS).simulate(times)
    mono = time.perf_counter() - t0
    return {"cosim_vs_monolithic_ratio": r.wall_time_s / mono, "monolithic_wall_s": mono,
            "cosim_wall_s": r.wall_time_s, "monolithic_horizon_s": horizon}


def bench_isolation(system, n: int, repeats: int) -> dict[str, Any]:
    """``isolated_call_us``: one step's FMI calls (setReal, doStep, getReal) of the propeller FMU
    through the child-process proxy (``--isolate``), beside the same calls in process."""
    from ..engine.isolation import isolated_call_us
    r = isolated_call_us(system.components["propeller"].fmu, step=system.experiment.step, n=n, repeats=repeats)
    return {"isolated_call_us": r["isolated_call_us"], "in_process_call_us": r["in_process_call_us"],
            "isolation_overhead_us": r["isolation_overhead_us"]}


def bench_estimator(n: int) -> dict[str, Any]:
    from ...components.estimator import Estimator
    from ..vehicle.scenario import estimation_parameters
    names = [s.name for s in Estimator.inputs]

    def per_sample_us(params: dict[str, Any]) -> float:
        # every measurement valid, a pressure and a fan command of the default run's steady driving
        # (1.3 kPa, the fan at its maximum); n samples after a first one
        est = Estimator(Estimator.params_class(**params))
        x = est.initial_state()
        u = est.default_inputs().copy()
        for n_valid in ("omega_sprocket_valid", "v_valid", "a_x_valid", "z_valid", "p_cushion_valid"):
            u[names.index(n_valid)] = 1.0
        u[names.index("z_meas")] = 0.07
        u[names.index("p_cushion_meas")] = 1300.0
        u[names.index("fan_speed_cmd")] = 300.0
        T = 1.0 / est.params.rate
        x = est.update_discrete(0.0, x, u)
        t0 = time.perf_counter()
        for k in range(1, n + 1):
            x = est.update_discrete(k * T, x, u)
        return (time.perf_counter() - t0) / n * 1e6

    # the component's default (sinkage_model 2) with the EKF and the UKF, then the default system's
    out = {f"estimator_step_us_{label}": per_sample_us({"filter_type": ftype}) for ftype, label in ((0, "ekf"), (1, "ukf"))}
    out["estimator_step_us"] = per_sample_us(estimation_parameters()["estimator"])
    return out


def bench_sweep(n_runs: int, stop_time: float) -> dict[str, Any]:
    """16 runs with 1 worker vs 2: cold (run_tasks starting its LocalCluster) and warm
    (a started cluster whose workers have imported heactv and extracted the FMUs)."""
    from .sweep import build_tasks, parse_spec, run_one, run_tasks
    spec = parse_spec({"sweep": {"stop_time": stop_time, "step": 0.01, "stop_condition": "none"},
                       "parameters": {"vehicle.W": {"grid": {"start": 3000.0, "stop": 4000.0, "num": n_runs}}},
                       "outputs": {"summary": ["distance_m"]}}, "bench")
    _, tasks = build_tasks(spec)
    warm_tasks = [dict(t, stop_time=0.02) for t in tasks[:4]]

    def check(res):
        bad = [r for r in res if not isinstance(r, dict) or r["status"] == "failed"]
        if bad:
            raise UsageError(f"bench sweep: {len(bad)} runs failed: {bad[0]}")

    cold, warm = {}, {}
    for w in (1, 2):
        t0 = time.perf_counter()
        check(run_tasks(run_one, tasks, workers=w, progress=False))
        cold[w] = time.perf_counter() - t0
    from dask.distributed import LocalCluster
    for w in (1, 2):
        with LocalCluster(n_workers=w, threads_per_worker=1, processes=True, dashboard_address=":0",
                          silence_logs=40) as cluster:
            check(run_tasks(run_one, warm_tasks, scheduler=cluster.scheduler_address, progress=False))
            t0 = time.perf_counter()
            check(run_tasks(run_one, tasks, scheduler=cluster.scheduler_address, progress=False))
            warm[w] = time.perf_counter() - t0
    return {"sweep_speedup_2_workers": warm[1] / warm[2], "sweep_speedup_2_workers_cold": cold[1] / cold[2],
            "sweep_wall_1_worker_s": warm[1], "sweep_wall_2_workers_s": warm[2],
            "sweep_wall_1_worker_cold_s": cold[1], "sweep_wall_2_workers_cold_s": cold[2],
            "sweep_runs": n_runs, "sweep_run_stop_time_s": stop_time}


#: the error-controlled step's candidates (tolerance of AdaptiveMaster's extrapolation estimate)
ADAPTIVE_TOLERANCES = (1.0, 0.3, 0.15, 0.1, 0.03)
#: the outputs whose largest deviation from the reference is "the error" of a run
ADAPTIVE_ERROR_VARIABLES = ("vehicle.v", "vehicle.z", "plenum.p_cushion")


def bench_adaptive(system, horizon: float, tolerances: tuple[float, ...] = ADAPTIVE_TOLERANCES,
                   variables: tuple[str, ...] = ADAPTIVE_ERROR_VARIABLES) -> dict[str, Any]:
    """``adaptive_wall_ratio``: the error-controlled step's wall time at the fixed step's error / the
    fixed step's wall time.

    The fixed step is the system's own experiment (its algorithm at its step); the reference the
    same algorithm at a tenth of the step.  The error of a run is the largest relative deviation
    from the reference on the fixed step's grid (linear interpolation of the adaptive run's
    points), each variable scaled by its range in the reference.  Of the adaptive runs
    (``AdaptiveMaster(estimate="extrapolation")``, one doStep an attempt, with and without
    rollback) with an error at most the fixed step's, the fastest is taken; None when none of the
    tolerances reaches that error.
    """
    from ..engine.run import RunOptions, make_master
    ex = system.experiment.replace(stop_time=horizon)
    ex.stop_condition = None
    record = list(variables)

    def timed(experiment, **master_options):
        m = make_master(system, experiment, RunOptions(record=record, master_options=master_options))
        t0 = time.perf_counter()
        res = m.run()
        wall = time.perf_counter() - t0
        return res, wall

    ref, _ = timed(ex.replace(step=ex.step / 10.0))
    fixed, fixed_wall = timed(ex)
    grid = np.asarray(fixed.column("time"), dtype=float)
    t_ref = np.asarray(ref.column("time"), dtype=float)
    scale = {v: max(float(np.ptp(np.asarray(ref.column(v), dtype=float))), 1e-12) for v in record}

    def error(res) -> float:
        t = np.asarray(res.column("time"), dtype=float)
        return max(float(np.max(np.abs(np.interp(grid, t, np.asarray(res.column(v), dtype=float))
                                       - np.interp(grid, t_ref, np.asarray(ref.column(v), dtype=float)))))
                   / scale[v] for v in record)

    e_fixed = error(fixed)
    runs = []
    for rollback in (True, False):
        for tol in tolerances:
            res, wall = timed(ex.replace(algorithm="adaptive", tolerance=tol), estimate="extrapolation",
                              rollback=rollback)
            runs.append({"tolerance": tol, "rollback": rollback, "error": error(res), "wall_s": wall,
                         "steps": res.steps, "status": res.status})
    ok = [r for r in runs if r["status"] == "completed" and r["error"] <= e_fixed]
    best = min(ok, key=lambda r: r["wall_s"]) if ok else None
    return {"adaptive_wall_ratio": None if best is None else best["wall_s"] / fixed_wall,
            "adaptive_fixed_error": e_fixed, "adaptive_fixed_wall_s": fixed_wall, "adaptive_fixed_steps": fixed.steps,
            "adaptive_runs": runs}


def run_bench(quick: bool = False, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    log = log or (lambda s: None)
    system = plain_system()
    out: dict[str, Any] = {"quick": quick, "machine": machine_info(), "system": "default_system(estimation=False)",
                           "step_s": system.experiment.step}
    n = 30 if quick else 200
    log("master overhead ...")
    out.update(bench_overhead(system, system.experiment.step, n, 1 if quick else 3))
    log("libcosim ...")
    out.update(bench_libcosim(system, system.experiment.step, n, 1 if quick else 3))
    log("real-time factor ...")
    out.update(bench_realtime(system, 0.5 if quick else 5.0))
    log("pythonfmu floor ...")
    try:
        out.update(bench_pythonfmu_floor(system.experiment.step, 200 if quick else 2000, 1 if quick else 5, 8))
    except Exception as exc:  # noqa: BLE001 - a supporting figure
        out["pythonfmu_floor_us"] = None
        out["pythonfmu_floor_note"] = " ".join(str(exc).split())[:300]
    log("monolithic ...")
    try:
        out.update(bench_monolithic(system, 0.2 if quick else 0.5))
    except Exception as exc:  # noqa: BLE001 - another engineer's module
        out["cosim_vs_monolithic_ratio"] = None
        out["monolithic_note"] = " ".join(str(exc).split())[:300]
    log("start-up ...")
    out.update(bench_startup(1 if quick else 3))
    log("libcosim, whole process ...")
    full = default_system()
    out.update(bench_whole_process_libcosim(full, 0.5 if quick else 10.0, 0.005, 1 if quick else 3))
    log("isolated FMI call ...")
    out.update(bench_isolation(system, 200 if quick else 2000, 1 if quick else 5))
    log("estimator ...")
    out.update(bench_estimator(50 if quick else 2000))
    log("sweep ...")
    out.update(bench_sweep(4 if quick else 16, 0.1 if quick else 10.0))
    log("adaptive step ...")
    out.update(bench_adaptive(system, 0.5 if quick else 5.0, ADAPTIVE_TOLERANCES[:1] if quick else ADAPTIVE_TOLERANCES))
    out["gs_logic_ratio"] = out.get("master_logic_ratio_gauss_seidel")
    out["jacobi_logic_ratio"] = out.get("master_logic_ratio_consistent_jacobi")
    out["targets"] = {k: {"target": f"{op} {v:g}", "met": None if out.get(k) is None else
                          (out[k] <= v if op == "<=" else out[k] >= v)} for k, (op, v) in TARGETS.items()}
    return out


def cmd_bench(args) -> int:
    from ..engine.results import atomic_write, check_outputs
    check_outputs({"--json": args.json})
    res = run_bench(args.quick, log=lambda s: print(f"bench: {s}", file=sys.stderr))
    text = json.dumps(res, indent=2, default=str)
    if args.json:
        with atomic_write(args.json) as f:
            f.write(text + "\n")
    print(text)
    return 0
