"""Where the estimator's sinkage error is, and how much the pressure input relies on the plant copy.

    python -m benchmarks.estimator_study [--seeds 1000-1009] [--workers 2] [--json FILE]

Closed-loop runs of the default scenario on the given sensor seeds (default: the tuning seeds,
never the evaluation seeds), then off-line replays of the estimator on their sensor records
(heactv.system.studies.estimation.replay_estimator, the runs' own input timing):

* the sinkage RMSE and share of the squared error by stretch of the path (start, steady, soft
  patch entry/on/exit) with the default estimator;
* the pooled sinkage RMSE with a wrong copy of the plant in the estimator (the pressure input
  of sinkage_model 2 uses the vehicle weight, cushion area and soil shape; the flow balance of
  sinkage_model 3, the default system's, the plenum's fan, skirt and lag and the vehicle's plate),
  without the flow-bias estimate, without the flow balance (sinkage_model 2) and without the
  pressure input (sinkage_model 1 with its own tuned values).

The numbers are quoted in docs/estimation.md ("Against the targets").
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

#: stretches of the default path [m] (soft patch 15-40 m)
STRETCHES = {"start (1 s - 5 m)": (None, 5.0), "steady 5-15 m": (5.0, 15.0), "patch entry 15-20 m": (15.0, 20.0),
             "patch 20-35 m": (20.0, 35.0), "patch exit 35-40 m": (35.0, 40.0), "steady 40-50 m": (40.0, None)}
#: sinkage model 1's own tuned values (docs/estimation/tuning.json, "imm")
MODEL_1 = {"sinkage_model": 1, "q_z_quiet": 3e-6, "p_stay_quiet": 0.998, "p_stay_manoeuvre": 0.95}


def _cases(base: dict) -> dict[str, dict]:
    return {"nominal": {},
            "soil_m_m x2": {"soil_m_m": 2.0 * base["soil_m_m"]},
            "soil_m_m x0.5": {"soil_m_m": 0.5 * base["soil_m_m"]},
            "soil_m_m = 0 (pure k_p law)": {"soil_m_m": 0.0},
            "W +10 %": {"W": 1.1 * base["W"]},
            "W -10 %": {"W": 0.9 * base["W"]},
            "A_C +10 %": {"A_C": 1.1 * base["A_C"]},
            "plenum Q_max +10 %": {"plenum_Q_max": 1.1 * base["plenum_Q_max"]},
            "plenum D_c -10 %": {"plenum_D_c": 0.9 * base["plenum_D_c"]},
            "plenum h_c +10 %": {"plenum_h_c": 1.1 * base["plenum_h_c"]},
            "plenum tau_fan +10 %": {"plenum_tau_fan": 1.1 * base["plenum_tau_fan"]},
            "vehicle k_s +10 %": {"vehicle_k_s": 1.1 * base["vehicle_k_s"]},
            "vehicle H0 +5 mm": {"vehicle_H0": base["vehicle_H0"] + 0.005},
            "vehicle H0 +2 mm": {"vehicle_H0": base["vehicle_H0"] + 0.002},
            "vehicle H0 -2 mm": {"vehicle_H0": base["vehicle_H0"] - 0.002},
            "vehicle H0 +2 mm, no bias estimate": {"vehicle_H0": base["vehicle_H0"] + 0.002, "tau_flow_bias": 0.0},
            "plenum D_c -10 %, no bias estimate": {"plenum_D_c": 0.9 * base["plenum_D_c"], "tau_flow_bias": 0.0},
            "no bias estimate (tau_flow_bias 0)": {"tau_flow_bias": 0.0},
            "flow update linearised (flow_update 0)": {"flow_update": 0},
            "model 2 (no flow balance)": {"sinkage_model": 2},
            "model 1 (no pressure input)": dict(MODEL_1)}


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = (int(v) for v in text.split("-"))
        return list(range(a, b + 1))
    return [int(v) for v in text.split(",")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1000-1009", help="sensor seeds, 'a-b' or 'a,b,c' (default 1000-1009)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", help="also write the numbers to this file")
    a = ap.parse_args(argv)
    from heactv.components.vehicle import VehicleParams
    from heactv.system.vehicle.scenario import SCENARIO, estimation_parameters
    from heactv.system.studies.estimation import T_SKIP, _input_lead, make_params, replay_estimator, run_all
    seeds = _seeds(a.seeds)
    plist = [dict(p, keep_columns=True) for p in make_params(len(seeds), seed_base=seeds[0],
                                                            allow_tuning_seeds=True)]
    for p, s in zip(plist, seeds):
        p["seed"] = s
    runs = run_all(plist, a.workers)
    base = estimation_parameters(SCENARIO, {"r_sprocket": VehicleParams().r_sprocket})["estimator"]
    by_stretch = {k: [0.0, 0] for k in STRETCHES}
    pooled = {k: [0.0, 0] for k in _cases(base)}
    for r in runs:
        cols = r["cols"]
        t, x_true, z_true = cols["time"], cols["vehicle.x"], cols["vehicle.z"]
        sel = t >= t[0] + T_SKIP
        lead = _input_lead(r["algorithm"])
        for name, over in _cases(base).items():
            e = replay_estimator(cols, {**base, **over}, input_lead=lead)["x"][:, 2] - z_true
            pooled[name][0] += float(np.sum(e[sel] ** 2))
            pooled[name][1] += int(np.sum(sel))
            if name == "nominal":
                for k, (lo, hi) in STRETCHES.items():
                    m = sel & (x_true >= (lo if lo is not None else -np.inf)) & (x_true < (hi if hi is not None else np.inf))
                    by_stretch[k][0] += float(np.sum(e[m] ** 2))
                    by_stretch[k][1] += int(np.sum(m))
    total = sum(v[0] for v in by_stretch.values())
    out = {"seeds": seeds,
           "sinkage_rmse_mm": {k: 1000.0 * math.sqrt(s / n) for k, (s, n) in pooled.items()},
           "by_stretch": {k: {"rmse_mm": 1000.0 * math.sqrt(s / n) if n else None, "share": s / total}
                          for k, (s, n) in by_stretch.items()}}
    print(f"seeds {a.seeds}: pooled sinkage RMSE of the replays")
    for k, v in out["sinkage_rmse_mm"].items():
        print(f"  {k:32s} {v:7.3f} mm")
    print("default estimator by stretch of the path")
    for k, v in out["by_stretch"].items():
        print(f"  {k:22s} {v['rmse_mm']:6.2f} mm RMS  {100 * v['share']:4.0f} % of the squared error")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
