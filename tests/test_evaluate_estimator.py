"""`heactv evaluate-estimator`: JSON keys, filter better than raw, determinism, the chi-square band,
the tuning grid and its replay scores."""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import chi2

from heactv.system.cli import main
from heactv.system.studies.estimation import (FLOW_KEYS, IMM_KEYS, P_STAY_MANOEUVRE_GRID, P_STAY_MANOEUVRE_GRID_P, P_STAY_QUIET_GRID,
                                      P_STAY_QUIET_GRID_P, Q_SLIP_GRID, Q_Z_GRID, Q_Z_MANOEUVRE_GRID,
                                      Q_Z_MANOEUVRE_GRID_P, Q_Z_QUIET_GRID, Q_Z_QUIET_GRID_P, SIGMA_FLOW_GRID,
                                      Q_Z_QUIET_GRID_F, Q_Z_MANOEUVRE_GRID_F, P_STAY_QUIET_GRID_F,
                                      TUNING_SEEDS, make_params,
                                      moving_average, nees_band, replay_scores, run_one, tuning_candidates)

KEYS = ("runs", "slip_rmse_pp", "sinkage_rmse_mm", "raw_slip_rmse_pp", "raw_sinkage_rmse_mm",
        "moving_average_slip_rmse_pp", "moving_average_sinkage_rmse_mm", "nees_mean", "nees_band",
        "nis_mean", "nis_band")


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory):
    d = tmp_path_factory.mktemp("ev")
    js = d / "ev.json"
    assert main(["evaluate-estimator", "--runs", "2", "--distance", "8", "--json", str(js),
                 "--out", str(d / "fig")]) == 0
    return json.loads(js.read_text()), d


def test_keys_and_figures(evaluation):
    ev, d = evaluation
    for k in KEYS:
        assert k in ev, k
    assert ev["runs"] == 2 and ev["seeds"] == [0, 1]
    assert (d / "fig" / "estimator_slip.png").is_file() and (d / "fig" / "estimator_sinkage.png").is_file()


def test_filter_beats_raw(evaluation):
    ev, _ = evaluation
    assert ev["sinkage_rmse_mm"] < ev["raw_sinkage_rmse_mm"], ev
    # the default scenario runs Gauss-Seidel: no sensor-chain latency, so the filter's slip
    # is compared with the truth of the same instant
    assert ev["algorithm"] == "gauss-seidel" and ev["lag_steps"] == 0, ev
    assert ev["slip_rmse_pp"] < ev["raw_slip_rmse_pp"], (ev["slip_rmse_pp"], ev["raw_slip_rmse_pp"])


def test_deterministic(evaluation, tmp_path):
    ev, _ = evaluation
    js = tmp_path / "again.json"
    assert main(["evaluate-estimator", "--runs", "1", "--distance", "8", "--json", str(js)]) == 0
    again = json.loads(js.read_text())
    # seed 0 again: the same numbers bit for bit
    assert again["per_run"][0] == ev["per_run"][0]


def test_band_formula():
    for n, dof in ((1, 1), (2, 3), (20, 3), (20, 1)):
        lo, hi = nees_band(n, dof)
        ref = chi2.ppf([0.025, 0.975], n * dof) / n
        np.testing.assert_allclose([lo, hi], ref, rtol=1e-14, err_msg=f"N={n} dof={dof}")
    # independent check: the N-run mean of chi2(dof) samples falls in the band ~95 % of the time
    rng = np.random.default_rng(7)
    lo, hi = nees_band(20, 3)
    m = rng.chisquare(3, size=(20000, 20)).mean(axis=1)
    np.testing.assert_allclose(np.mean((m >= lo) & (m <= hi)), 0.95, atol=0.01)


def test_tuning_seeds_refused():
    from heactv.system.engine.errors import HeactvError
    with pytest.raises(HeactvError):
        make_params(3, seed_base=TUNING_SEEDS[0] - 1)


def test_moving_average_closed_form():
    t = np.arange(10) * 0.1
    y = np.arange(10, dtype=float)
    ma = moving_average(t, y, 0.3)
    np.testing.assert_allclose(ma, [0, 0.5, 1, 2, 3, 4, 5, 6, 7, 8], err_msg="trailing 3-sample mean")


def test_tuning_candidates_vary_one_block_each():
    base = {"q_slip": 1.0, "q_z": 1e-3, "sinkage_model": 1, "q_z_quiet": 3e-6}
    cands = tuning_candidates(base)
    n_imm = len(Q_Z_QUIET_GRID) * len(Q_Z_MANOEUVRE_GRID) * len(P_STAY_QUIET_GRID) * len(P_STAY_MANOEUVRE_GRID)
    n_imm_p = (len(Q_Z_QUIET_GRID_P) * len(Q_Z_MANOEUVRE_GRID_P) * len(P_STAY_QUIET_GRID_P)
               * len(P_STAY_MANOEUVRE_GRID_P))
    n_flow = len(SIGMA_FLOW_GRID) * len(Q_Z_QUIET_GRID_F) * len(Q_Z_MANOEUVRE_GRID_F) * len(P_STAY_QUIET_GRID_F)
    by = {g: [c for c in cands if c["_grid"] == g] for g in ("slip", "kf", "imm", "imm_p", "flow")}
    assert len(cands) == len(Q_SLIP_GRID) + len(Q_Z_GRID) + n_imm + n_imm_p + n_flow
    assert (len(by["slip"]), len(by["kf"]), len(by["imm"]), len(by["imm_p"]), len(by["flow"])) == (
        len(Q_SLIP_GRID), len(Q_Z_GRID), n_imm, n_imm_p, n_flow)
    assert sorted(c["q_slip"] for c in by["slip"]) == sorted(Q_SLIP_GRID)
    assert all(c["sinkage_model"] == 1 and c["q_z_quiet"] == 3e-6 for c in by["slip"])
    assert all(c["sinkage_model"] == 0 and c["q_slip"] == 1.0 for c in by["kf"])
    assert all(c["sinkage_model"] == 1 and c["q_slip"] == 1.0 for c in by["imm"])
    assert len({tuple(c[k] for k in IMM_KEYS) for c in by["imm"]}) == n_imm  # the full product
    assert all(c["sinkage_model"] == 2 and c["q_slip"] == 1.0 for c in by["imm_p"])
    assert len({tuple(c[k] for k in IMM_KEYS) for c in by["imm_p"]}) == n_imm_p
    # the flow balance: its noise and the IMM's q_z_*, p_stay_quiet over their product, the rest at base
    assert all(c["sinkage_model"] == 3 and c["q_slip"] == 1.0 and "p_stay_manoeuvre" not in c for c in by["flow"])
    assert len({tuple(c[k] for k in FLOW_KEYS) for c in by["flow"]}) == n_flow
    assert base == {"q_slip": 1.0, "q_z": 1e-3, "sinkage_model": 1, "q_z_quiet": 3e-6}  # not modified


def test_replay_scores_reproduce_the_evaluation():
    # the tuning's score of the default candidate on a run's record = that run's evaluation numbers
    from heactv.system.vehicle.scenario import SCENARIO, estimation_parameters
    from heactv.system.studies.estimation import _input_lead
    r = run_one({"seed": 3, "distance_m": 8.0, "keep_columns": True})
    base = estimation_parameters(SCENARIO, {"r_sprocket": 0.1})["estimator"]
    cand = {**base, "_grid": "imm", "_key": "default"}
    sc = replay_scores({"cols": r["cols"], "input_lead": _input_lead(r["algorithm"]),
                        "candidates": [cand, {**cand, "sinkage_model": 0}]})
    np.testing.assert_allclose(1000 * np.sqrt(sc[0]["sse_z"] / sc[0]["n_z"]), r["sinkage_rmse_mm"], rtol=1e-12,
                               err_msg="sinkage RMSE: replay score vs the FMU run's")
    np.testing.assert_allclose(100 * np.sqrt(sc[0]["sse_slip"] / sc[0]["n_slip"]), r["slip_rmse_pp"], rtol=1e-12,
                               err_msg="slip RMSE: replay score vs the FMU run's")
    # the sinkage model does not touch the slip (decoupled blocks)
    assert sc[1]["sse_slip"] == sc[0]["sse_slip"]
    assert len(r["mu_manoeuvre"]) == len(r["z"]) and 0.0 < np.max(r["mu_manoeuvre"]) <= 1.0


def test_plant_sets_reach_the_runs_and_the_copies_follow_or_not(capsys):
    """``--set vehicle.W=...`` changes every run's plant; the estimator's copy follows it, or keeps
    the default with ``--estimator-mismatch``; the run's replay (checked against the FMU's outputs
    to 1e-9 inside run_one) uses the run's own estimator parameters either way."""
    from heactv.components.vehicle import VehicleParams
    from heactv.system.studies.estimation import run_one, system_for
    w = 1.1 * VehicleParams().W
    follow, = make_params(1, distance_m=1.0, sets=[("vehicle.W", w)])
    keep, = make_params(1, distance_m=1.0, sets=[("vehicle.W", w)], estimator_mismatch=True)
    s_follow, _, _, notes = system_for(follow)
    s_keep, _, _, notes_keep = system_for(keep)
    assert s_follow.components["vehicle"].parameters["W"] == s_keep.components["vehicle"].parameters["W"] == w
    assert s_follow.components["estimator"].parameters["W"] == w
    assert s_keep.components["estimator"].parameters["W"] == VehicleParams().W
    assert notes == [f"estimator.W = {w!r} (was {VehicleParams().W!r}), following --set vehicle.W"]
    assert notes_keep == []
    for params in (follow, keep):
        r = run_one(params)
        assert r["distance_m"] >= 1.0 and np.isfinite(r["sinkage_rmse_mm"])


def test_bad_plant_set_is_one_line_before_any_run(capsys, tmp_path):
    out = tmp_path / "ev.json"
    code = main(["evaluate-estimator", "--runs", "2", "--set", "vehicle.WW=3", "--json", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "vehicle" in err[0] and "WW" in err[0], err
    assert not out.exists()
