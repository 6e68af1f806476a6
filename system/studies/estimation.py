"""``heactv evaluate-estimator``: Monte Carlo evaluation of the speed/slip/sinkage estimator.

Each Monte Carlo run is ONE closed-loop co-simulation of the default scenario
(:func:`heactv.system.vehicle.scenario.default_system` with ``estimation=True``: the
controller reads the estimator) with its own sensor seed.  A run is described by a plain
parameter dict (:func:`make_params`) and executed by :func:`run_one` (``params -> dict of
arrays and scalars``), so the list of runs can go through any task runner (the project's
``heactv.system.studies.sweep.run_tasks`` when it is installed, otherwise a serial loop).

Per run, against the simulated truth (``vehicle.slip``, ``vehicle.z``, ``vehicle.v``) over
the recorded samples with ``t >= T_SKIP`` (the first second, the start-up of the plant and
the filter's convergence from its initial guess, is left out):

* the filter: ``estimator.slip_hat``, ``estimator.z_hat`` (and, for the sinkage figure, the
  IMM's ``mu_manoeuvre``);
* raw sensor values: slip from the encoder and the GNSS with the plant's own slip
  definition (regularised ``1 - v_m / (r omega_m)``, :func:`heactv.components.vehicle.slip_ratio`),
  sinkage = the ultrasonic reading ``z_m``;
* a causal (trailing) moving average of the raw values whose window was tuned on the tuning
  seeds (:data:`MA_WINDOW_SLIP_S`, :data:`MA_WINDOW_Z_S`).

Consistency: the estimator is replayed off-line (the same :class:`Estimator` code, fed the
recorded sensor outputs step by step exactly as the FMU was; the replay reproduces the FMU's
outputs, checked per run) to get the full covariance ``P`` and the innovations of every
update.  NEES ``e^T P^-1 e`` on the states with a truth (v, slip, z: 3 dof); NIS ``y^2/S`` of
every GNSS, encoder, ultrasonic and flow-balance update (1 dof).  Both are averaged over the N runs at each
instant and compared with the N-run 95 % band ``chi2.ppf([0.025, 0.975], N dof) / N``.

Seeds: the filter's process noise (``q_slip``, ``q_z`` in
``heactv.system.vehicle.scenario.ESTIMATION``), the sinkage IMM's parameters (``q_z_quiet``,
``q_z_manoeuvre``, ``p_stay_quiet``, ``p_stay_manoeuvre``: the defaults of
:class:`heactv.components.estimator.EstimatorParams`) and the moving-average windows were tuned
with :func:`tune` on :data:`TUNING_SEEDS` (1000-1009) only; the evaluation uses seeds
``seed_base + 0 .. N-1`` (default 0 .. N-1), which may not overlap the tuning seeds.
Reproduce: ``heactv evaluate-estimator --tune --workers 2 --json docs/estimation/tuning.json``
and ``heactv evaluate-estimator --runs 20 --workers 2 --out docs/estimation --json
docs/estimation/evaluation.json``.
"""
from __future__ import annotations

import copy
import json
import math
import sys
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..engine.console import text_table
from ..engine.errors import UsageError

__all__ = ["TUNING_SEEDS", "T_SKIP", "MA_WINDOW_SLIP_S", "MA_WINDOW_Z_S", "make_params", "run_one",
           "run_all", "evaluate", "nees_band", "moving_average", "replay_estimator", "replay_scores",
           "tuning_candidates", "tune"]

#: seeds used to tune q_slip, q_z, the IMM and the moving-average windows (never used for evaluation)
TUNING_SEEDS: tuple[int, ...] = tuple(range(1000, 1010))
#: start of the error statistics [s] (filter convergence left out)
T_SKIP = 1.0
#: trailing moving-average windows, tuned by :func:`tune` on TUNING_SEEDS (the sinkage's 0.3 s until
#: issue 16's plant, where 0.2 s is best: 6.16 against 6.25 mm)
MA_WINDOW_SLIP_S = 0.75
MA_WINDOW_Z_S = 0.2
#: slip errors count only where the true speed is >= this [m/s] (= ESTIMATOR_RMSE_V_MIN)
V_EVAL_MIN = 1.0
#: latency of the sensor chain in communication steps, by algorithm.  Jacobi: a sensor sample
#: taken at t_k sees the truth of t_k - h and reaches the estimator at t_k + h, so the estimate
#: at t describes the plant at t - 2h.  Gauss-Seidel in the default order (plant, controller,
#: sensors, estimator): the sensors step on the plant's outputs of the same step and the
#: estimator on the sensors' outputs of the same step, so no latency.  The "lag_aligned"
#: statistics compare the estimate with the truth that many steps earlier.
LAG_STEPS = {"jacobi": 2, "gauss-seidel": 0}
#: NEES states: (estimator column, truth column)
NEES_STATES = (("v_hat", "vehicle.v"), ("slip_hat", "vehicle.slip"), ("z_hat", "vehicle.z"))


# ----------------------------------------------------------------------------------------
# one run
# ----------------------------------------------------------------------------------------
def make_params(runs: int, *, filter_type: str = "ekf", distance_m: float | None = None,
                seed_base: int = 0, estimation: Mapping[str, Any] | None = None,
                allow_tuning_seeds: bool = False, sets: Sequence[tuple[str, Any]] = (),
                estimator_mismatch: bool = False) -> list[dict[str, Any]]:
    """The Monte Carlo runs as parameter dicts (seeds ``seed_base .. seed_base + runs - 1``).
    ``sets``: ``(component.parameter, value)`` of every run's system (:func:`system_for`)."""
    if runs < 1:
        raise UsageError(f"--runs must be >= 1, got {runs}")
    if filter_type not in ("ekf", "ukf"):
        raise UsageError(f"--filter must be ekf or ukf, got {filter_type!r}")
    seeds = list(range(seed_base, seed_base + runs))
    if not allow_tuning_seeds and set(seeds) & set(TUNING_SEEDS):
        raise UsageError(f"evaluation seeds {seeds[0]}..{seeds[-1]} overlap the tuning seeds "
                         f"{TUNING_SEEDS[0]}..{TUNING_SEEDS[-1]}: choose another --seed-base")
    return [{"seed": s, "filter_type": 0 if filter_type == "ekf" else 1, "distance_m": distance_m,
             "estimation": dict(estimation or {}), "sets": list(sets),
             "estimator_mismatch": bool(estimator_mismatch)} for s in seeds]


def system_for(params: Mapping[str, Any]):
    """``(system, scenario, algorithm, notes)`` of one run: the default system with the run's seed,
    filter and distance, then ``params["sets"]``; the estimator's copies of a changed plant
    parameter follow it (heactv.system.vehicle.copies) unless ``params["estimator_mismatch"]``."""
    from ..engine.checks import assign_value
    from ..vehicle.copies import follow_plant
    from ..vehicle.scenario import SCENARIO, default_system
    scen = copy.deepcopy(dict(SCENARIO))
    est = {**scen["estimation"], **dict(params.get("estimation") or {})}
    est["seed"] = int(params.get("seed", est.get("seed", 0)))
    est["filter_type"] = int(params.get("filter_type", 0))
    scen["estimation"] = est
    if params.get("distance_m") is not None:
        scen["distance_m"] = float(params["distance_m"])
    algorithm = str(params.get("algorithm") or scen["algorithm"])
    system = default_system(scenario=scen, algorithm=algorithm)
    sets = list(params.get("sets") or ())
    for key, value in sets:
        assign_value(system, key, value, where="--set")
    notes = [] if params.get("estimator_mismatch") else follow_plant(system, [k for k, _ in sets])
    return system, scen, algorithm, notes


def moving_average(t: np.ndarray, y: np.ndarray, window_s: float) -> np.ndarray:
    """Causal trailing mean of ``y`` over the samples in ``(t - window_s, t]`` (uniform ``t``)."""
    y = np.asarray(y, dtype=float)
    if len(y) < 2 or window_s <= 0:
        return y.copy()
    dt = float(np.median(np.diff(t)))
    n = max(1, int(round(window_s / dt)))
    c = np.concatenate(([0.0], np.cumsum(y)))
    out = np.empty_like(y)
    idx = np.arange(len(y))
    lo = np.maximum(idx + 1 - n, 0)
    out[:] = (c[idx + 1] - c[lo]) / (idx + 1 - lo)
    return out


def _rmse(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(e)))) if len(e) else math.nan


def raw_values(cols: Mapping[str, np.ndarray], r_sprocket: float, v_eps: float) -> tuple[np.ndarray, np.ndarray]:
    """(raw slip, raw sinkage) from the held sensor outputs."""
    vt = r_sprocket * np.asarray(cols["sensors.omega_sprocket_meas"], dtype=float)
    vm = np.asarray(cols["sensors.v_meas"], dtype=float)
    # slip i = (r omega_m - v_m) / max(|r omega_m|, |v_m|, v_eps)  (= 1 - v_m/(r omega_m) when driving)
    slip = (vt - vm) / np.maximum(np.maximum(np.abs(vt), np.abs(vm)), v_eps)
    return slip, np.asarray(cols["sensors.z_meas"], dtype=float)


class _LoggingEstimator:
    """Wraps an Estimator: records the full P after every estimator instant and each NIS."""

    def __init__(self, params):
        from heactv.components.estimator import Estimator

        outer = self

        class _E(Estimator):
            def _update(self, m, z_m):
                nis = super()._update(m, z_m)
                outer.nis.append((m, nis))
                return nis

            def _update_flow(self, *args):
                nis = super()._update_flow(*args)
                outer.nis.append(("flow", nis))
                return nis

        self.model = _E(params)
        self.nis: list[tuple[str, float]] = []


def _input_column(cols: Mapping[str, np.ndarray], name: str, n: int, input_lead: int) -> np.ndarray:
    """The recorded values that fed the estimator's input ``name`` in the default system
    (``default_system.ESTIMATOR_CONNECTIONS``), indexed like the sensor columns (row ``k +
    input_lead`` is the input of the step ``[t_k, t_k+1]``).

    ``fan_speed_cmd`` comes from the estimator's own echo ``estimator.fan_speed_cmd_in`` when
    recorded (row ``k + 1`` is the command received in step ``k``): under Gauss-Seidel the
    estimator receives the controller's output before the controller's inputs are refreshed
    with the estimator's new outputs, and the recorded ``controller.fan_speed_cmd`` is the
    refreshed value (the one the plenum uses), which differs through the controller's
    feedthrough of ``z``.  Else the controller's column; zeros if neither is recorded (only
    sinkage_model 3 reads the command).
    """
    from ..vehicle.scenario import ESTIMATOR_CONNECTIONS
    echo = cols.get("estimator.fan_speed_cmd_in")
    if name == "fan_speed_cmd" and echo is not None:
        out = np.empty(n)
        # U[k + lead] = echo[k + 1]
        idx = np.clip(np.arange(n) - input_lead + 1, 0, n - 1)
        out[:] = np.asarray(echo, dtype=float)[idx]
        return out
    src = {b.split(".", 1)[1]: a for a, b in ESTIMATOR_CONNECTIONS}[name]
    return np.asarray(cols[src], dtype=float) if src in cols else np.zeros(n)


def replay_estimator(cols: Mapping[str, np.ndarray], est_params: Mapping[str, Any],
                     input_lead: int = 0) -> dict[str, Any]:
    """Re-run the estimator component on the recorded sensor outputs exactly as the FMU ran.

    ``input_lead``: which recorded row the estimator's inputs of the step [t_k, t_k+1] come
    from: 0 for Jacobi (row k, the values at t_k), 1 for Gauss-Seidel with the sensors
    stepped before the estimator (row k+1, the sensors' outputs of the same step).

    Returns ``{"x": (n, n_outputs) outputs, "P": (n, 5, 5), "nis": {m: array}}`` at the
    recorded times (row k: after the step ending at time[k]; row 0: the initial state); the
    columns of ``x`` are ``Estimator.outputs``.
    """
    from heactv.components.estimator import Estimator, EstimatorParams
    t = np.asarray(cols["time"], dtype=float)
    U = np.column_stack([_input_column(cols, s.name, len(t), input_lead) for s in Estimator.inputs])
    le = _LoggingEstimator(EstimatorParams(**dict(est_params)))
    m = le.model
    x = m.initial_state()
    n = len(t)
    X = np.zeros((n, len(Estimator.outputs)))
    P = np.zeros((n, 5, 5))
    X[0] = m.outputs_of(t[0], x, U[0])
    P[0] = m.P
    for k in range(n - 1):
        # the FMU's step [t_k, t_k+1] with the inputs it was given (see input_lead).  The estimator has no
        # continuous state (derivatives 0) and acts only at its instants, which fall on the last
        # sub-step of a step: update_discrete at t_k + n_sub dt, the time advance() would pass
        h = t[k + 1] - t[k]
        nsub = max(1, math.ceil(h / m.max_step - 1e-9))
        for j in range(nsub):
            x = m.update_discrete(t[k] + (j + 1) * (h / nsub), x, U[k + input_lead])
        X[k + 1] = m.outputs_of(t[k + 1], x, U[k + input_lead])
        P[k + 1] = m.P
    nis: dict[str, list[float]] = {"v": [], "omega": [], "z": [], "flow": []}
    for name, val in le.nis:
        nis[name].append(val)
    return {"x": X, "P": P, "nis": {k: np.asarray(v) for k, v in nis.items()}}


def run_one(params: Mapping[str, Any]) -> dict[str, Any]:
    """One closed-loop co-simulation with the sensor seed ``params["seed"]``; errors and
    consistency statistics.  Deterministic for given params."""
    from heactv.components.vehicle import VehicleParams
    from ..engine.run import run
    from ..vehicle.summary import summarize
    system, scen, algorithm, _ = system_for(params)
    res = run(system)
    cols = {c: np.asarray(res.column(c), dtype=float) for c in res.columns}
    summary = summarize(cols, res.status, res.steps)
    if res.status not in ("completed", "stopped"):
        raise UsageError(f"run with seed {params['seed']}: {res.status} ({res.reason})")
    t = cols["time"]
    vehicle = system.components["vehicle"].parameters
    vp = VehicleParams()
    r_sprocket = float(vehicle.get("r_sprocket", vp.r_sprocket))
    v_eps = float(vehicle.get("v_eps", vp.v_eps))
    # the replay runs the estimator with the run's own parameters (copies included)
    ep = dict(system.components["estimator"].parameters)
    rep = replay_estimator(cols, ep, input_lead=_input_lead(algorithm))
    # the replay must reproduce the FMU's outputs (same code, same inputs)
    from heactv.components.estimator import Estimator
    out_idx = Estimator.index("outputs")
    for nm in ("v_hat", "slip_hat", "z_hat", "z_std", "mu_manoeuvre"):
        if f"estimator.{nm}" not in cols:
            continue
        d = float(np.max(np.abs(rep["x"][:, out_idx[nm]] - cols[f"estimator.{nm}"])))
        if not d <= 1e-9:
            raise UsageError(f"estimator replay differs from the FMU run by {d:g} in {nm}")
    sel = t >= t[0] + T_SKIP
    sels = sel & (cols["vehicle.v"] >= V_EVAL_MIN)
    raw_slip, raw_z = raw_values(cols, r_sprocket, v_eps)
    ma_slip = moving_average(t, raw_slip, float(params.get("ma_window_slip_s", MA_WINDOW_SLIP_S)))
    ma_z = moving_average(t, raw_z, float(params.get("ma_window_z_s", MA_WINDOW_Z_S)))
    slip, z = cols["vehicle.slip"], cols["vehicle.z"]
    # NEES on (v, slip, z): e^T P_sub^-1 e
    e = np.column_stack([cols[f"estimator.{a}"] - cols[b] for a, b in NEES_STATES])
    Psub = rep["P"][:, :3, :3]
    nees = np.einsum("ki,ki->k", e, np.linalg.solve(Psub, e[:, :, None])[:, :, 0])
    L = LAG_STEPS[algorithm]
    ea = e.copy()
    if L:
        ea[L:] = np.column_stack([cols[f"estimator.{a}"][L:] - cols[b][:-L] for a, b in NEES_STATES])
    nees_lag = np.einsum("ki,ki->k", ea, np.linalg.solve(Psub, ea[:, :, None])[:, :, 0])
    return {
        "seed": int(params["seed"]),
        "algorithm": algorithm, "lag_steps": L,
        "filter_type": int(params.get("filter_type", 0)),
        "time": t[sel],
        "slip": slip[sel], "slip_hat": cols["estimator.slip_hat"][sel], "slip_std": cols["estimator.slip_std"][sel],
        "z": z[sel], "z_hat": cols["estimator.z_hat"][sel], "z_std": cols["estimator.z_std"][sel],
        "mu_manoeuvre": rep["x"][sel, out_idx["mu_manoeuvre"]],
        "raw_slip": raw_slip[sel], "raw_z": raw_z[sel],
        "nees": nees[sel],
        "nees_lag_aligned": nees_lag[sel],
        "slip_rmse_pp_lag_aligned": 100.0 * _rmse(ea[:, 1][sels]),
        "sinkage_rmse_mm_lag_aligned": 1000.0 * _rmse(ea[:, 2][sel]),
        "nis": {k: v for k, v in rep["nis"].items()},
        "slip_rmse_pp": 100.0 * _rmse(cols["estimator.slip_hat"][sels] - slip[sels]),
        "sinkage_rmse_mm": 1000.0 * _rmse(cols["estimator.z_hat"][sel] - z[sel]),
        "raw_slip_rmse_pp": 100.0 * _rmse(raw_slip[sels] - slip[sels]),
        "raw_sinkage_rmse_mm": 1000.0 * _rmse(raw_z[sel] - z[sel]),
        "moving_average_slip_rmse_pp": 100.0 * _rmse(ma_slip[sels] - slip[sels]),
        "moving_average_sinkage_rmse_mm": 1000.0 * _rmse(ma_z[sel] - z[sel]),
        "distance_m": summary["distance_m"],
        "duration_s": summary["duration_s"],
        "max_sinkage_m": summary["max_sinkage_m"],
        "cols": cols if params.get("keep_columns") else None,
    }


def run_all(param_list: Sequence[Mapping[str, Any]], workers: int = 1) -> list[dict[str, Any]]:
    """``run_one`` over the list: serially for ``workers <= 1``, else through
    :func:`heactv.system.studies.sweep.run_tasks` (dask worker processes)."""
    if workers <= 1:
        return [run_one(p) for p in param_list]
    from .sweep import TaskFailure, run_tasks
    results = list(run_tasks(run_one, list(param_list), workers=workers))
    failed = [r for r in results if isinstance(r, TaskFailure)]
    if failed:
        raise UsageError(f"{len(failed)} of {len(results)} runs failed; first: seed "
                         f"{failed[0].params.get('seed')}: {failed[0].error}")
    return results


# ----------------------------------------------------------------------------------------
# statistics
# ----------------------------------------------------------------------------------------
def nees_band(n_runs: int, dof: int, p: float = 0.95) -> tuple[float, float]:
    """Two-sided ``p`` band of the N-run average of chi-square(dof) values."""
    from scipy.stats import chi2
    a = (1.0 - p) / 2.0
    lo, hi = chi2.ppf([a, 1.0 - a], n_runs * dof) / n_runs
    return float(lo), float(hi)


def evaluate(results: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Averages over the runs; NEES/NIS against their N-run bands."""
    N = len(results)
    keys = ("slip_rmse_pp", "sinkage_rmse_mm", "raw_slip_rmse_pp", "raw_sinkage_rmse_mm",
            "moving_average_slip_rmse_pp", "moving_average_sinkage_rmse_mm",
            "slip_rmse_pp_lag_aligned", "sinkage_rmse_mm_lag_aligned")
    out: dict[str, Any] = {"runs": N, "seeds": [int(r["seed"]) for r in results],
                           "algorithm": results[0]["algorithm"], "lag_steps": results[0]["lag_steps"],
                           "tuning_seeds": list(TUNING_SEEDS), "t_skip_s": T_SKIP,
                           "slip_v_min_mps": V_EVAL_MIN,
                           "filter": "ekf" if results[0]["filter_type"] == 0 else "ukf"}
    for k in keys:
        # RMSE over all runs' samples pooled (root of the mean of the per-run mean squares)
        out[k] = float(np.sqrt(np.mean([r[k] ** 2 for r in results])))
    n = min(len(r["nees"]) for r in results)
    nees_avg = np.mean([r["nees"][:n] for r in results], axis=0)  # N-run average at each instant
    lo, hi = nees_band(N, len(NEES_STATES))
    out["nees_dof"] = len(NEES_STATES)
    out["nees_mean"] = float(np.mean(nees_avg))
    out["nees_band"] = [lo, hi]
    out["nees_fraction_in_band"] = float(np.mean((nees_avg >= lo) & (nees_avg <= hi)))
    out["nees_median"] = float(np.median(nees_avg))
    nees_lag = np.mean([r["nees_lag_aligned"][:n] for r in results], axis=0)
    out["nees_mean_lag_aligned"] = float(np.mean(nees_lag))
    out["nees_fraction_in_band_lag_aligned"] = float(np.mean((nees_lag >= lo) & (nees_lag <= hi)))
    tt = results[0]["time"][:n]
    late = tt >= 5.0
    out["nees_mean_t_ge_5s"] = float(np.mean(nees_avg[late])) if np.any(late) else None
    nis_all, nis_by = [], {}
    for m in ("v", "omega", "z", "flow"):
        nm = min(len(r["nis"].get(m, ())) for r in results)
        avg = np.mean([r["nis"][m][:nm] for r in results], axis=0) if nm else np.array([])
        nis_by[m] = float(np.mean(avg)) if nm else None
        nis_all.append(avg)
    allv = np.concatenate(nis_all)
    lo1, hi1 = nees_band(N, 1)
    out["nis_mean"] = float(np.mean(allv))
    out["nis_band"] = [lo1, hi1]
    out["nis_mean_by_measurement"] = nis_by
    out["nis_fraction_in_band"] = float(np.mean((allv >= lo1) & (allv <= hi1)))
    out["ma_window_slip_s"] = MA_WINDOW_SLIP_S
    out["ma_window_z_s"] = MA_WINDOW_Z_S
    out["per_run"] = [{k: r[k] for k in ("seed",) + keys + ("distance_m", "duration_s")} for r in results]
    return out


def figures(results: Sequence[Mapping[str, Any]], out_dir: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out_dir.mkdir(parents=True, exist_ok=True)
    r = results[0]
    t = r["time"]
    paths = []
    for key, scale, unit, raw in (("slip", 100.0, "slip [%]", "raw_slip"), ("z", 1000.0, "sinkage z [mm]", "raw_z")):
        mode = key == "z" and r.get("mu_manoeuvre") is not None
        if mode:
            # sinkage with the IMM's manoeuvre-model probability below it
            fig, (ax, axm) = plt.subplots(2, 1, figsize=(8, 5.2), sharex=True,
                                          gridspec_kw={"height_ratios": [3, 1]})
            axm.plot(t, r["mu_manoeuvre"], color="C3", lw=1.0)
            axm.set_ylim(-0.02, 1.02)
            axm.set_ylabel("P(manoeuvre)")
        else:
            fig, ax = plt.subplots(figsize=(8, 4))
        ax.plot(t, scale * r[raw], ".", ms=1.5, color="0.7", label="raw sensor value")
        est, sd = scale * r[f"{key}_hat"], scale * r[f"{key}_std"]
        ax.fill_between(t, est - 2 * sd, est + 2 * sd, color="C0", alpha=0.3, label="estimate +- 2 sigma")
        ax.plot(t, est, color="C0", lw=1.0, label="estimate")
        ax.plot(t, scale * r[key], color="k", lw=1.0, label="truth")
        lo, hi = np.percentile(scale * r[key], [0.5, 99.5])
        pad = max(hi - lo, 1e-6)
        ax.set_ylim(lo - 0.6 * pad, hi + 0.6 * pad)
        (axm if mode else ax).set_xlabel("time [s]")
        ax.set_ylabel(unit)
        ax.set_title(f"{'slip' if key == 'slip' else 'sinkage'}: seed {r['seed']}")
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        p = out_dir / f"estimator_{'slip' if key == 'slip' else 'sinkage'}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


# ----------------------------------------------------------------------------------------
# tuning (tuning seeds only)
# ----------------------------------------------------------------------------------------
Q_SLIP_GRID = (1e-1, 1.0, 10.0)
#: the single sinkage model (sinkage_model 0), for comparison with the IMM
Q_Z_GRID = (1e-4, 3e-4, 1e-3, 3e-3)
#: the IMM's sinkage models and Markov chain (sinkage_model 1): the full product is replayed
Q_Z_QUIET_GRID = (1e-6, 3e-6, 1e-5)
Q_Z_MANOEUVRE_GRID = (0.1, 0.3, 1.0)
P_STAY_QUIET_GRID = (0.995, 0.998, 0.999)
P_STAY_MANOEUVRE_GRID = (0.9, 0.95, 0.97)
#: the same IMM with the cushion-pressure input (sinkage_model 2, the default): its quiet model
#: needs far less random walk, and it stays in it longer
Q_Z_QUIET_GRID_P = (1e-7, 3e-7, 1e-6)
Q_Z_MANOEUVRE_GRID_P = (0.1, 0.3, 1.0)
P_STAY_QUIET_GRID_P = (0.999, 0.9995, 0.9998)
P_STAY_MANOEUVRE_GRID_P = (0.8, 0.9, 0.95)
#: the flow balance (sinkage_model 3, the default system's, with the heave balance's soil scale and
#: its gates): its measurement noise with the IMM's random walks and quiet-model stay, the product
#: (the bias low-pass stays at the base, off: it absorbed the soil steps, docs/estimation.md)
SIGMA_FLOW_GRID = (0.04, 0.08, 0.15, 0.3)
Q_Z_QUIET_GRID_F = (1e-7, 1e-6)
Q_Z_MANOEUVRE_GRID_F = (0.3, 1.0)
P_STAY_QUIET_GRID_F = (0.998, 0.9998)
FLOW_KEYS = ("sigma_flow", "q_z_quiet", "q_z_manoeuvre", "p_stay_quiet")
#: a sinkage candidate counts only if its pooled sinkage NEES (1 dof, consistent: 1) is at most this.
#: 2.0 until issue 16's pass, where the flow grid's least RMSE under 2.0 (sigma_flow 0.08 m/s, q_z_quiet
#: 1e-7: NEES 1.85) would put the evaluation's 3-dof NEES (speed and slip give ~2 of it) at the top of
#: its band; the next candidate, 0.01 mm worse, has 1.40 (docs/estimation.md, Tuning)
SINKAGE_NEES_MAX = 1.5
MA_GRID_S = (0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
IMM_KEYS = ("q_z_quiet", "q_z_manoeuvre", "p_stay_quiet", "p_stay_manoeuvre")


def tuning_candidates(base: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The estimator parameter sets :func:`tune` replays, each a full parameter dict.

    The slip and the sinkage blocks are decoupled (no cross terms in F, Q or H), so each
    grid varies its own block with the other at ``base``: ``q_slip`` over Q_SLIP_GRID; the
    single sinkage model's ``q_z`` over Q_Z_GRID (``sinkage_model = 0``); the IMM over the
    product Q_Z_QUIET_GRID x Q_Z_MANOEUVRE_GRID x P_STAY_QUIET_GRID x P_STAY_MANOEUVRE_GRID
    (``sinkage_model = 1``); the IMM with the cushion-pressure input over the ``*_GRID_P``
    product (``sinkage_model = 2``); the flow balance over the ``*_GRID_F`` product with
    SIGMA_FLOW_GRID (``sinkage_model = 3``, its other settings at ``base``).  Each candidate carries ``"_grid"`` (``"slip"``, ``"kf"``, ``"imm"``,
    ``"imm_p"`` or ``"flow"``) and ``"_key"``.
    """
    import itertools
    out = []
    for qs in Q_SLIP_GRID:
        out.append({**base, "q_slip": qs, "_grid": "slip", "_key": f"{qs:g}"})
    for qz in Q_Z_GRID:
        out.append({**base, "sinkage_model": 0, "q_z": qz, "_grid": "kf", "_key": f"{qz:g}"})
    for vals in itertools.product(Q_Z_QUIET_GRID, Q_Z_MANOEUVRE_GRID, P_STAY_QUIET_GRID, P_STAY_MANOEUVRE_GRID):
        out.append({**base, "sinkage_model": 1, **dict(zip(IMM_KEYS, vals)), "_grid": "imm",
                    "_key": ",".join(f"{v:g}" for v in vals)})
    for vals in itertools.product(Q_Z_QUIET_GRID_P, Q_Z_MANOEUVRE_GRID_P, P_STAY_QUIET_GRID_P,
                                  P_STAY_MANOEUVRE_GRID_P):
        out.append({**base, "sinkage_model": 2, **dict(zip(IMM_KEYS, vals)), "_grid": "imm_p",
                    "_key": ",".join(f"{v:g}" for v in vals)})
    for vals in itertools.product(SIGMA_FLOW_GRID, Q_Z_QUIET_GRID_F, Q_Z_MANOEUVRE_GRID_F, P_STAY_QUIET_GRID_F):
        out.append({**base, "sinkage_model": 3, **dict(zip(FLOW_KEYS, vals)), "_grid": "flow",
                    "_key": ",".join(f"{v:g}" for v in vals)})
    return out


def replay_scores(task: Mapping[str, Any]) -> list[dict[str, float]]:
    """Replay every candidate of ``task["candidates"]`` on one recorded run ``task["cols"]``.

    Returns, per candidate, the sums of squared slip and sinkage errors, their sample counts
    (the evaluation's selection: t >= T_SKIP, slip only where the true speed >= V_EVAL_MIN) and
    the sum of the sinkage NEES ``e_z^2 / P_zz``.  A top-level function of one argument, so
    the runs can go through :func:`heactv.system.studies.sweep.run_tasks`.
    """
    cols = task["cols"]
    t = cols["time"]
    sel = t >= t[0] + T_SKIP
    sels = sel & (cols["vehicle.v"] >= V_EVAL_MIN)
    out = []
    for cand in task["candidates"]:
        est = {k: v for k, v in cand.items() if not k.startswith("_")}
        rep = replay_estimator(cols, est, input_lead=int(task["input_lead"]))
        es = rep["x"][sels, 1] - cols["vehicle.slip"][sels]
        ez = rep["x"][sel, 2] - cols["vehicle.z"][sel]
        out.append({"sse_slip": float(np.sum(es ** 2)), "n_slip": int(np.sum(sels)),
                    "sse_z": float(np.sum(ez ** 2)), "n_z": int(np.sum(sel)),
                    "nees_z": float(np.sum(ez ** 2 / rep["P"][sel, 2, 2]))})
    return out


def _input_lead(algorithm: str) -> int:
    """Row offset of the estimator's inputs in the record (see :func:`replay_estimator`)."""
    if algorithm != "gauss-seidel":
        return 0
    from ..vehicle.scenario import default_system
    from ..engine.graph import gauss_seidel_order
    order = gauss_seidel_order(default_system(estimation=True))
    # every component that feeds the estimator must sit on the same side of it (one lead for all)
    from ..vehicle.scenario import ESTIMATOR_CONNECTIONS
    leads = {int(order.index(a.split(".", 1)[0]) < order.index("estimator")) for a, _ in ESTIMATOR_CONNECTIONS}
    if len(leads) != 1:
        raise UsageError(f"the estimator's sources straddle it in the Gauss-Seidel order {order}: no single "
                         "input row to replay from")
    return leads.pop()


def tune(seeds: Sequence[int] = TUNING_SEEDS, *, distance_m: float | None = None, workers: int = 1,
         filter_type: str = "ekf") -> dict[str, Any]:
    """Choose the process noise, the IMM's parameters and the moving-average windows on ``seeds``.

    The closed-loop runs use the current defaults; the filter candidates
    (:func:`tuning_candidates`) are evaluated by off-line replay on the recorded sensor
    outputs with the runs' own input timing (the closed-loop effect of a different estimate
    on the plant is neglected while tuning).  Criterion: the RMSE pooled over the seeds, of
    the slip for ``q_slip`` and of the sinkage for the single model's ``q_z`` and for the
    IMM's ``(q_z_quiet, q_z_manoeuvre, p_stay_quiet, p_stay_manoeuvre)``, without and with the
    cushion-pressure input, and for the flow balance's ``(sigma_flow, q_z_quiet, q_z_manoeuvre,
    p_stay_quiet)`` (the minimum
    over each grid product among the candidates whose pooled sinkage NEES is at most
    :data:`SINKAGE_NEES_MAX`).  With ``workers > 1`` the replays run one task per seed through
    :func:`heactv.system.studies.sweep.run_tasks`.
    """
    from heactv.components.vehicle import VehicleParams
    from ..vehicle.scenario import SCENARIO, estimation_parameters
    plist = [dict(p, keep_columns=True) for p in make_params(len(seeds), filter_type=filter_type,
                                                            distance_m=distance_m, seed_base=seeds[0],
                                                            allow_tuning_seeds=True)]
    for p, s in zip(plist, seeds):
        p["seed"] = s
    res = run_all(plist, workers)
    vp = VehicleParams()
    base = estimation_parameters(SCENARIO, {"r_sprocket": vp.r_sprocket})["estimator"]
    base["filter_type"] = 0 if filter_type == "ekf" else 1
    cands = tuning_candidates(base)
    tasks = [{"cols": r["cols"], "input_lead": _input_lead(r["algorithm"]), "candidates": cands} for r in res]
    if workers <= 1:
        scores = [replay_scores(tk) for tk in tasks]
    else:
        from .sweep import TaskFailure, run_tasks
        scores = list(run_tasks(replay_scores, tasks, workers=workers))
        failed = [r for r in scores if isinstance(r, TaskFailure)]
        if failed:
            raise UsageError(f"{len(failed)} of {len(scores)} replays failed; first: {failed[0].error}")
    table: dict[str, dict[str, dict[str, float]]] = {"slip": {}, "kf": {}, "imm": {}, "imm_p": {}, "flow": {}}
    for i, c in enumerate(cands):
        tot = {k: sum(sc[i][k] for sc in scores) for k in ("sse_slip", "n_slip", "sse_z", "n_z", "nees_z")}
        table[c["_grid"]][c["_key"]] = {
            "slip_rmse_pp": 100.0 * math.sqrt(tot["sse_slip"] / tot["n_slip"]),
            "sinkage_rmse_mm": 1000.0 * math.sqrt(tot["sse_z"] / tot["n_z"]),
            "sinkage_nees": tot["nees_z"] / tot["n_z"]}
    best_slip = min(table["slip"], key=lambda k: table["slip"][k]["slip_rmse_pp"])

    def best_sinkage(grid: str) -> str:
        # the least sinkage RMSE among the consistent candidates (all of them if none is)
        ok = [k for k, v in table[grid].items() if v["sinkage_nees"] <= SINKAGE_NEES_MAX] or list(table[grid])
        return min(ok, key=lambda k: table[grid][k]["sinkage_rmse_mm"])
    best_kf, best_imm, best_imm_p, best_flow = (best_sinkage(g) for g in ("kf", "imm", "imm_p", "flow"))
    ma = {}
    for key, rawi, truth in (("slip", 0, "vehicle.slip"), ("z", 1, "vehicle.z")):
        msq = {}
        for w in MA_GRID_S:
            sq = []
            for r in res:
                cols = r["cols"]
                t = cols["time"]
                sel = t >= t[0] + T_SKIP
                raw = raw_values(cols, vp.r_sprocket, vp.v_eps)[rawi]
                if key == "slip":
                    sel = sel & (cols["vehicle.v"] >= V_EVAL_MIN)
                sq.append(np.mean((moving_average(t, raw, w)[sel] - cols[truth][sel]) ** 2))
            msq[w] = math.sqrt(float(np.mean(sq)))
        ma[key] = {"best_s": min(msq, key=msq.get), "rmse": msq}
    from heactv.components.estimator import EstimatorParams
    ep = EstimatorParams(**{k: v for k, v in base.items()})
    return {"seeds": list(seeds), "distance_m": distance_m, "filter": filter_type,
            # the estimator of the closed-loop runs whose sensor records were replayed
            "closed_loop_estimator": {k: getattr(ep, k) for k in ("q_slip", "q_z", "sinkage_model") + IMM_KEYS
                                      + FLOW_KEYS},
            "q_slip": float(best_slip), "q_z": float(best_kf),
            "imm": dict(zip(IMM_KEYS, (float(v) for v in best_imm.split(",")))),
            "imm_pressure": dict(zip(IMM_KEYS, (float(v) for v in best_imm_p.split(",")))),
            "flow": dict(zip(FLOW_KEYS, (float(v) for v in best_flow.split(",")))),
            "sinkage_rmse_mm": {"kf": table["kf"][best_kf]["sinkage_rmse_mm"],
                                "imm": table["imm"][best_imm]["sinkage_rmse_mm"],
                                "imm_pressure": table["imm_p"][best_imm_p]["sinkage_rmse_mm"],
                                "flow": table["flow"][best_flow]["sinkage_rmse_mm"]},
            "grid_slip": table["slip"], "grid_kf_q_z": table["kf"],
            "grid_imm": {"keys": list(IMM_KEYS), "scores": table["imm"]},
            "grid_imm_pressure": {"keys": list(IMM_KEYS), "scores": table["imm_p"]},
            "grid_flow": {"keys": list(FLOW_KEYS), "scores": table["flow"]},
            "sinkage_nees_max": SINKAGE_NEES_MAX,
            "ma_window_slip_s": ma["slip"]["best_s"], "ma_window_z_s": ma["z"]["best_s"],
            "ma_scores": {k: {f"{w:g}": s for w, s in v["rmse"].items()} for k, v in ma.items()}}


# ----------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------
def _fmt_table(ev: Mapping[str, Any]) -> str:
    rows = [("", "filter", "raw", "moving average"),
            ("slip RMSE [pp]", ev["slip_rmse_pp"], ev["raw_slip_rmse_pp"], ev["moving_average_slip_rmse_pp"]),
            ("sinkage RMSE [mm]", ev["sinkage_rmse_mm"], ev["raw_sinkage_rmse_mm"],
             ev["moving_average_sinkage_rmse_mm"])]
    lines = text_table([rows[0], *((r[0], *(f"{v:.3f}" for v in r[1:])) for r in rows[1:])], "<>>>").splitlines()
    lines.append(f"lag-aligned (truth {ev['lag_steps']} steps earlier): slip {ev['slip_rmse_pp_lag_aligned']:.3f} pp, "
                 f"sinkage {ev['sinkage_rmse_mm_lag_aligned']:.3f} mm")
    lines.append(f"mean NEES ({ev['nees_dof']} dof) {ev['nees_mean']:.3f}  band [{ev['nees_band'][0]:.3f}, "
                 f"{ev['nees_band'][1]:.3f}]  fraction of instants in band {ev['nees_fraction_in_band']:.2f}  "
                 f"median {ev['nees_median']:.3f}  t >= 5 s {ev['nees_mean_t_ge_5s']}  lag-aligned mean "
                 f"{ev['nees_mean_lag_aligned']:.3f} (in band {ev['nees_fraction_in_band_lag_aligned']:.2f})")
    lines.append(f"mean NIS (1 dof)   {ev['nis_mean']:.3f}  band [{ev['nis_band'][0]:.3f}, "
                 f"{ev['nis_band'][1]:.3f}]  by measurement "
                 + ", ".join(f"{k} {v:.3f}" for k, v in ev["nis_mean_by_measurement"].items() if v is not None))
    return "\n".join(lines)


def cmd_evaluate_estimator(args) -> int:
    from ..engine.results import atomic_write, check_outputs, staged_folder, staged_name
    check_outputs({"--json": args.json}, folders={"--out": args.out if not args.tune else None})
    if args.tune:
        tr = tune(distance_m=args.distance, workers=args.workers, filter_type=args.filter)
        text = json.dumps(tr, indent=2)
        if args.json:
            with atomic_write(args.json) as f:
                f.write(text + "\n")
        print(text)
        return 0
    sets = list(getattr(args, "plant_sets", None) or ())
    mismatch = bool(getattr(args, "estimator_mismatch", False))
    plist = make_params(args.runs, filter_type=args.filter, distance_m=args.distance, seed_base=args.seed_base,
                        sets=sets, estimator_mismatch=mismatch)
    # a bad --set is one line before any run; the copies' notes once
    _, _, _, notes = system_for(plist[0])
    for note in notes:
        print(f"heactv: {note}" if note.startswith("warning:") else f"heactv: note: {note}", file=sys.stderr)
    results = run_all(plist, args.workers)
    ev = evaluate(results)
    ev["runner"] = "heactv.system.studies.sweep.run_tasks" if args.workers > 1 else "serial"
    ev["distance_m"] = args.distance
    ev["sets"] = {k: v for k, v in sets}
    ev["estimator_mismatch"] = mismatch
    if args.out:
        out = Path(args.out)
        with staged_folder(out) as stage:
            made = figures(results, stage)
        ev["figures"] = [staged_name(p, stage, out).name for p in made]
    if args.json:
        with atomic_write(args.json) as f:
            f.write(json.dumps(ev, indent=2) + "\n")
    print(_fmt_table(ev))
    return 0
