"""Research prototype: the plenum's flow balance as a sinkage-rate measurement (not in the FMUs).

    python -m benchmarks.flow_balance_prototype --records DIR [--workers 2] [--json FILE]

Why: 83 % of the estimator's squared sinkage error is at the soft-patch edges, where the 20 Hz,
1 cm ultrasonic needs 2-3 samples to see a 40-50 mm step (docs/estimation.md, "Against the
targets").  The cushion pressure reacts within 10-20 ms, through the skirt's leak gap.

What: an :class:`~heactv.components.estimator.Estimator` subclass (sinkage_model 2 plus this
update) replayed off-line on recorded closed-loop runs of the tuning seeds 1000-1009 (recorded
once into DIR; never the evaluation seeds).  Per estimator instant (10 ms):

* the fan speed from the controller's *command* ``controller.fan_speed_cmd`` through the
  plenum's first-order lag (``tau_fan``; the command is known to the vehicle computer, no new
  sensor), reproducing ``plenum.fan_speed`` to 5e-13 rad/s;
* the plate-spring compression ``s`` from the measured pressure, ``4 (k_s s + c_s s') = A_C p_m``;
* the flow balance over the step as a pseudo-measurement
  ``m = s' - [Q_fan(p, omega) - (V / n) d ln(p + p_atm)/dt] / A_C``, modelled as
  ``m = z' - Q_leak(p, h(H0 - z + s)) / A_C`` (EKF update of each IMM model at its own ``z``,
  ``H = [(Q_leak / h) h'(g) / A_C, 1]``), whose likelihood also enters the mode probabilities;
* optionally a low-pass estimate of the flow model's bias (``tau_b``), updated from the quiet
  model's innovation while its probability exceeds 0.9.

Shortcuts that a component version must not take: the fan speed, ``s``, the last command and
pressure and the bias live outside the state vector (no exact rollback); the IMM's ``mu`` is
re-weighted through filterpy's private ``_compute_*`` helpers; the timing assumes Gauss-Seidel
with the estimator period equal to the communication step.  Open-loop replays only: the
controller acts on ``z_hat``, so a closed-loop evaluation is still to be done.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

SEEDS = tuple(range(1000, 1010))
STRETCHES = {"start": (None, 5.0), "5-15 m": (5.0, 15.0), "entry 15-20 m": (15.0, 20.0),
             "patch 20-35 m": (20.0, 35.0), "exit 35-40 m": (35.0, 40.0), "40-50 m": (40.0, None)}
#: flow-measurement noise: (20 mm/s)^2, ~3x the pressure-noise level (model error of the exit region)
R_FLOW = 0.02 ** 2
R_GAP = 0.03


def record(out: Path, workers: int) -> None:
    """The closed-loop runs of the tuning seeds (current defaults), every column, as .npz."""
    from heactv.system.estimation import _input_lead, make_params, run_all
    plist = [dict(p, keep_columns=True) for p in make_params(len(SEEDS), seed_base=SEEDS[0],
                                                            allow_tuning_seeds=True)]
    out.mkdir(parents=True, exist_ok=True)
    for r in run_all(plist, workers):
        np.savez(out / f"run_{r['seed']}.npz", **{k.replace(".", "__"): v for k, v in r["cols"].items()},
                 _lead=np.array(_input_lead(r["algorithm"])))


def _flow_estimator(plenum, vehicle):
    from heactv.components.estimator import Estimator
    from heactv.components.plenum import fan_flow, leak_gap, leakage_flow
    PP, VP = plenum, vehicle

    class FlowEstimator(Estimator):
        def setup(self, opts):
            self.opts = opts
            self.omega, self.s, self.cmd_prev, self.p_prev, self.bias = PP.omega_fan0, VP.s0, None, None, 0.0

        def _relax(self, T, c, p):
            # fan: first-order lag to the clipped command; plate: 4 (k_s s + c_s s') = A_C p (exact)
            self.omega = c + (self.omega - c) * math.exp(-T / PP.tau_fan)
            if p is not None:
                a = VP.k_s / VP.c_s
                self.s = self.s * math.exp(-a * T) + PP.A_C * p / (4 * VP.k_s) * (1 - math.exp(-a * T))

        def _flow_update(self, u, cmd_now):
            o = self.opts
            T = 1.0 / self.params.rate
            p_now = float(u[8]) if u[9] > 0.5 else None
            cmd = self.cmd_prev
            if cmd is not None:
                c = min(max(cmd, 0.0), PP.omega_max)
                if p_now is not None and self.p_prev is not None and self.z_initialised:
                    pk, pk1 = self.p_prev, p_now
                    w_mid = c + (self.omega - c) * math.exp(-0.5 * T / PP.tau_fan)
                    imm = self.imm
                    g_hat = VP.H0 - float(imm.x[0, 0]) + self.s
                    s_dot = (PP.A_C * pk - 4 * VP.k_s * self.s) / (4 * VP.c_s)
                    pb = 0.5 * (pk + pk1)
                    V = PP.A_C * (PP.h_i + max(g_hat, 0.0))
                    # Q_fan - Q_leak - (V/n) d ln(p + p_atm)/dt = A_C (s' - z')  (plenum.py)
                    q = (fan_flow(pb, w_mid, PP) - leakage_flow(pb, leak_gap(g_hat, PP), PP)
                         - V / PP.n_poly * math.log((pk1 + PP.p_atm) / (pk + PP.p_atm)) / T)
                    m_val = s_dot - q / PP.A_C - leakage_flow(pb, leak_gap(g_hat, PP), PP) / PP.A_C - self.bias
                    lik = np.ones(2)
                    y_bias = None
                    for j, kf in enumerate(imm.filters):
                        x, P = kf.x, kf.P
                        g = VP.H0 - float(x[0, 0]) + self.s
                        h = leak_gap(g, PP)
                        dh = 0.5 * (1 + g / math.hypot(g, PP.gap_smooth))
                        ql = leakage_flow(pb, h, PP)
                        # m = z' - Q_leak(p, h(H0 - z + s)) / A_C;  H = [Q_leak h'(g) / (h A_C), 1]
                        H = np.array([[ql / h * dh / PP.A_C, 1.0]])
                        y = m_val - (float(x[1, 0]) - ql / PP.A_C)
                        if j == 0 and o.get("tau_b") and imm.mu[0] > 0.9:
                            y_bias = y
                        R = R_FLOW + (R_GAP * dh) ** 2
                        S = float((H @ P @ H.T)[0, 0]) + R
                        K = P @ H.T / S
                        kf.x = x + K * y
                        # P = (I-KH)P(I-KH)' + KRK'
                        I_KH = np.eye(2) - K @ H
                        kf.P = I_KH @ P @ I_KH.T + K @ K.T * R
                        lik[j] = math.exp(-0.5 * y * y / S) / math.sqrt(2 * math.pi * S)
                    if y_bias is not None:
                        self.bias += T / o["tau_b"] * y_bias
                    mu = imm.mu * np.maximum(lik, 1e-300)
                    imm.mu = mu / mu.sum()
                    imm._compute_mixing_probabilities()
                    imm._compute_state_estimate()
                self._relax(T, c, self.p_prev)
            self.cmd_prev = cmd_now
            if p_now is not None:
                self.p_prev = p_now

        def update_discrete(self, t, x, u):
            p = self.params
            k = math.floor((t - p.t0) / (1.0 / p.rate) + 1e-9)
            if k <= int(x[14]) or k < 0:
                return x
            if self.opts.get("on") and int(x[14]) >= 0:
                self._flow_update(u[:10], float(u[10]))
            elif int(x[14]) < 0:
                self.cmd_prev, self.p_prev = float(u[10]), (float(u[8]) if u[9] > 0.5 else None)
            return super().update_discrete(t, x, u[:10])

    return FlowEstimator


def score(records: Path, opts: dict, plenum_over: dict | None = None) -> dict:
    """Pooled and by-stretch sinkage RMSE of the replays (selection t >= t0 + T_SKIP)."""
    from heactv.components.estimator import Estimator, EstimatorParams
    from heactv.components.plenum import PlenumParams
    from heactv.components.vehicle import VehicleParams
    from heactv.system.default_system import SCENARIO, estimation_parameters
    from heactv.system.estimation import T_SKIP
    from heactv.system.default_system import default_system
    # the plant's vehicle as the default system sets it (H0 = 0.05 m there, not the class default)
    vp = VehicleParams(**{k: v for k, v in default_system(estimation=True).components["vehicle"].parameters.items()
                          if k in VehicleParams.__dataclass_fields__})
    cls = _flow_estimator(PlenumParams(**(plenum_over or {})), vp)
    base = estimation_parameters(SCENARIO, {"r_sprocket": vp.r_sprocket})["estimator"]
    names = [s.name for s in Estimator.inputs]
    acc = {k: [0.0, 0] for k in STRETCHES}
    for seed in SEEDS:
        d = np.load(records / f"run_{seed}.npz")
        cols = {k.replace("__", "."): d[k] for k in d.files if not k.startswith("_")}
        lead = int(d["_lead"])
        t = cols["time"]
        U = np.column_stack([cols[f"sensors.{n}"] for n in names] + [cols["controller.fan_speed_cmd"]])
        m = cls(EstimatorParams(**base))
        m.setup(opts)
        x = m.initial_state()
        z = np.zeros(len(t))
        z[0] = x[2]
        for k in range(len(t) - 1):
            # as replay_estimator: the FMU's sub-steps of [t_k, t_k+1] with the inputs it was given
            h = t[k + 1] - t[k]
            nsub = max(1, math.ceil(h / m.max_step - 1e-9))
            for j in range(nsub):
                x = m.update_discrete(t[k] + (j + 1) * (h / nsub), x, U[k + lead])
            z[k + 1] = x[2]
        e = z - cols["vehicle.z"]
        sel = t >= t[0] + T_SKIP
        for name, (lo, hi) in STRETCHES.items():
            mm = sel & (cols["vehicle.x"] >= (-np.inf if lo is None else lo)) & \
                (cols["vehicle.x"] < (np.inf if hi is None else hi))
            acc[name][0] += float(np.sum(e[mm] ** 2))
            acc[name][1] += int(np.sum(mm))
    tot = sum(a for a, _ in acc.values())
    n = sum(b for _, b in acc.values())
    return {"pooled_mm": 1000 * math.sqrt(tot / n),
            "by_stretch_mm": {k: 1000 * math.sqrt(a / b) for k, (a, b) in acc.items()}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--records", required=True, help="folder of the recorded runs (recorded if missing)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    rec = Path(a.records)
    if not all((rec / f"run_{s}.npz").exists() for s in SEEDS):
        record(rec, a.workers)
    from heactv.components.plenum import PlenumParams
    pp = PlenumParams()
    cases = [("model 2 (the defaults)", {"on": False}, None),
             ("+ flow balance", {"on": True}, None),
             ("+ flow balance + bias, tau_b 0.3 s", {"on": True, "tau_b": 0.3}, None)]
    for name, over in (("Q_max +10 %", {"Q_max": 1.1 * pp.Q_max}), ("D_c -10 %", {"D_c": 0.9 * pp.D_c}),
                       ("h_c +10 %", {"h_c": 1.1 * pp.h_c}), ("tau_fan +10 %", {"tau_fan": 1.1 * pp.tau_fan})):
        cases.append((f"flow balance, {name} in the copy", {"on": True}, over))
        cases.append((f"flow balance + bias, {name} in the copy", {"on": True, "tau_b": 0.3}, over))
    out = {}
    for name, opts, over in cases:
        r = score(rec, opts, over)
        out[name] = r
        print(f"{name:48s} {r['pooled_mm']:7.3f} mm   " +
              "  ".join(f"{k} {v:.2f}" for k, v in r["by_stretch_mm"].items()), flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
