"""Validation against the papers: ``heactv validate`` (and the ``heactv accuracy`` entry).

Every number is regenerated from the FMUs:

* single-FMU runs with fmpy (:func:`run_fmu_series`) of the terrain FMU (slip and
  load-distribution sweeps, memoryless Eq. 5) and the quasi-static plenum FMU (cushion
  pressure, stiffness and frequency), each checked against the component called directly
  (the differences are in the JSON under ``fmu_checks`` and in the page);
* co-simulations of the plain default system (truth-fed controller) for the steady
  forces, powers, sinkage, load distribution and the battery range.

One parameter set per terrain, never tuned per claim (:data:`TERRAINS`): P1's claims
(Figs. 7-11) are evaluated on the P1 terrain (P1 Table 1 k_p, m_m; Sepang's shear data),
P2's on Sarawak (the default).  Writes ``docs/validation.md``, ``docs/validation/*.png``
and a JSON file with one entry per claim.  ``--fast`` (CI): short co-simulations and no
swap runs; it does not write the page unless ``--doc`` is given.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ...components import plenum as plm
from ...components import terrain as ter
from ...components.electrical import ElectricalParams
from ...components.plenum import PlenumParams, QuasiStaticPlenum
from ...components.propeller import PropellerParams, shaft_power
from ...components.terrain import Terrain, TerrainParams
from ..vehicle.scenario import plain_system

__all__ = ["TERRAINS", "validate", "run_fmu_series", "slip_sweep", "delta_sweep",
           "cushion_table", "render_claims_table", "cmd_validate", "swap_study", "steady_run"]

DOC = "docs/validation.md"
FIG_DIR = "docs/validation"
COMMAND = "heactv validate --out docs/validation --json docs/validation/validation.json"

#: one parameter set per terrain (heactv.components.terrain presets)
TERRAINS: dict[str, ter.SoilParams] = {"sarawak": ter.SARAWAK, "sepang": ter.SEPANG, "p1": ter.P1_SOIL}
TERRAIN_SOURCE = {
    "sarawak": "P2 Table 1 Sarawak (phi 20 deg as printed), bearing 7.7 kPa (P1 text); the default",
    "sepang": "P2 Table 1 Sepang, bearing 12 kPa",
    "p1": "P1 Table 1 k_p, m_m; c, phi, K_w of Sepang (P1 gives none); bearing 7.7 kPa",
}
W_LOADED, W_DRY = 3433.5, 2450.0    # N (P1 Table 1; P2 text)
V_T = 10.0 / 3.6                     # m/s, theoretical speed (P1 Table 1)
DELTA_P1 = 0.2                       # P1's optimum load distribution, the operating point of Figs. 7-8
Z_LIMIT = 0.07                       # m, sinkage limit (P1/P2 text)
TOL = 0.10                           # "reproduced": within 10 %
TERRAIN_INPUTS = ("x", "z", "z_dot", "slip", "v", "F_cushion", "v_track")


# ----------------------------------------------------------------------------------------
# single-FMU runs
# ----------------------------------------------------------------------------------------
def fmu_path(name: str, build_dir=None) -> Path:
    from ...fmus.build import ensure_fmus
    return ensure_fmus((name,), build_dir)[name]


def run_fmu_series(fmu: Path, parameters: Mapping[str, Any], input_names: Sequence[str],
                   output_names: Sequence[str], times: Sequence[float], inputs: np.ndarray,
                   instance: str = "validate") -> np.ndarray:
    """Run one FMU on an input series: set u_k, read y_k, doStep to t_{k+1}.

    The FMI twin of :func:`heactv.components._subsystem.simulate` (same convention), with
    :class:`heactv.system.engine.fmu.Instance` (never fmpy's freeInstance on our FMUs).
    """
    from ..engine.fmu import Instance, load_fmu
    f = load_fmu(fmu)
    inst = Instance(f, instance)
    try:
        inst.setup_experiment(float(times[0]))
        inst.enter_initialization_mode()
        for k, v in parameters.items():
            inst.set(k, v)
        inst.exit_initialization_mode()
        pin, pout = inst.port(input_names), inst.port(output_names)
        out = np.empty((len(times), len(output_names)))
        for k, t in enumerate(times):
            for i, v in enumerate(inputs[k]):
                pin.values[i] = float(v)
            if input_names:
                inst.set_port(pin, t)
            out[k] = list(inst.get_port(pout, t))[:len(output_names)]
            if k + 1 < len(times):
                st = inst.do_step(float(t), float(times[k + 1] - t))
                if st > 1:
                    raise RuntimeError(f"{fmu.name}: doStep failed at t={t}")
        inst.terminate()
    finally:
        inst.free()
    return out


def soil_parameters(soil: ter.SoilParams) -> dict[str, float]:
    return {f"soil.{k}": getattr(soil, k) for k in ("k_p", "m_m", "c", "phi", "K_w", "bearing_capacity")}


def _terrain_fmu_and_component(rows: np.ndarray, soil: ter.SoilParams, build_dir=None):
    """Terrain FMU (memoryless Eq. 5) and component outputs on the input rows."""
    params = {**soil_parameters(soil), "shear_transient": False}
    names = [s.name for s in Terrain.outputs]
    times = 0.01 * np.arange(len(rows))
    y_fmu = run_fmu_series(fmu_path("terrain", build_dir), params, TERRAIN_INPUTS, names, times, rows)
    comp = Terrain(TerrainParams(soil=soil, shear_transient=False))
    x0 = comp.initial_state()
    y_cmp = np.array([comp.outputs_of(0.0, x0, r) for r in rows])
    return {n: y_fmu[:, i] for i, n in enumerate(names)}, {n: y_cmp[:, i] for i, n in enumerate(names)}


def _maxdiff(a: Mapping[str, np.ndarray], b: Mapping[str, np.ndarray]) -> float:
    return float(max(np.max(np.abs(a[k] - b[k]) / np.maximum(1.0, np.abs(b[k]))) for k in b))


# ----------------------------------------------------------------------------------------
# P1 Figs. 7-8: traction against slip
# ----------------------------------------------------------------------------------------
def operating_point(delta: float, soil: ter.SoilParams, W: float = W_LOADED) -> dict[str, float]:
    """Quasi-static point: the cushion carries delta W, the tracks the rest (P1 Eq. 3)."""
    tp = TerrainParams(soil=soil)
    W_t = (1.0 - delta) * W
    z = ter.static_track_sinkage(W_t, tp.B, tp.L_YZ, tp.theta, tp.R_rs, soil.k_p, soil.m_m, tp.D_h)
    A_t = float(ter.track_area(z, tp.B, tp.L_YZ, tp.theta, tp.R_rs))
    return {"delta": delta, "W_t": W_t, "W_c": delta * W, "z": z, "A_t": A_t, "p_track": W_t / A_t,
            "L": float(ter.contact_length(z, tp.L_YZ, tp.theta, tp.R_rs))}


def slip_sweep(soil: ter.SoilParams = ter.P1_SOIL, delta: float = DELTA_P1, n: int = 401,
               i_max: float = 0.3, build_dir=None) -> dict[str, Any]:
    """TE and TC against slip from the terrain FMU at the quasi-static operating point."""
    op = operating_point(delta, soil)
    slip = np.linspace(0.0, i_max, n)
    v = V_T * (1.0 - slip)
    rows = np.column_stack([np.zeros(n), np.full(n, op["z"]), np.zeros(n), slip, v,
                            np.full(n, op["W_c"]), np.full(n, V_T)])
    y, yc = _terrain_fmu_and_component(rows, soil, build_dir)
    F, R, cap = y["F_traction"], y["R_motion"], y["shear_cap"]
    with np.errstate(divide="ignore", invalid="ignore"):
        te = np.where(F > R, (F - R) / F * (1.0 - slip), 0.0)   # TE = (F - R)/F (1 - i), 0 for F <= R
        tc_mob = np.where(cap > 0, F / cap, 0.0)                # mobilised fraction (our TC)
    tc_w = F / W_LOADED
    k_te, k_tc = int(np.argmax(te)), int(np.argmax(tc_mob))
    i_85 = 0.085
    tc_85 = float(np.interp(i_85, slip, tc_mob))
    # closed form: the peak of the bracket beta(x) is at x* = 1.7933, i* = x* K_w / L
    i_star = ter.PEAK_BRACKET_ARGMAX * soil.K_w / op["L"]
    return {"op": op, "slip": slip, "F": F, "R": R, "cap": cap, "te": te, "tc": tc_mob, "tc_w": tc_w,
            "te_peak": float(te[k_te]), "te_peak_slip": float(slip[k_te]),
            "tc_peak": float(tc_mob[k_tc]), "tc_peak_slip": float(slip[k_tc]), "tc_at_8_5": tc_85,
            "te_at_8_5": float(np.interp(i_85, slip, te)), "tc_w_peak": float(np.max(tc_w)),
            "i_star_closed_form": i_star, "fmu_vs_component": _maxdiff(y, yc),
            "fmu": y, "component": yc}


# ----------------------------------------------------------------------------------------
# P1 Figs. 9-11: load distribution, P1 Eqs. 12-14
# ----------------------------------------------------------------------------------------
def cushion_air_power(p: float, pp: PlenumParams) -> tuple[float, float]:
    """P_c = p Q with Q the skirt leakage at the sealing clearance h_c (P1 Eqs. 11-12)."""
    Q = plm.leakage_flow(p, pp.h_c, pp)
    return p * Q, Q


def delta_sweep(soil: ter.SoilParams = ter.P1_SOIL, W: float = W_LOADED, n: int = 81,
                delta_max: float = 0.8, build_dir=None) -> dict[str, Any]:
    """Tractive effort, resistance, power against the load distribution ratio.

    For each delta the tracks carry (1 - delta) W at their static sinkage; the slip is the
    traction peak i* (maximum tractive effort).  The terrain FMU gives F and R; the power
    is P1 Eq. 12-13 with eta = 1: P = p'_o Q + R_t v_t, p'_o = delta W / A_C.
    """
    pp = PlenumParams()
    deltas = np.linspace(0.0, delta_max, n)
    ops = [operating_point(d, soil, W) for d in deltas]
    slip = np.array([ter.PEAK_BRACKET_ARGMAX * soil.K_w / o["L"] for o in ops])
    rows = np.array([[0.0, o["z"], 0.0, s, V_T * (1 - s), o["W_c"], V_T] for o, s in zip(ops, slip)])
    y, yc = _terrain_fmu_and_component(rows, soil, build_dir)
    F, R, R_drag = y["F_traction"], y["R_motion"], y["R_drag"]
    p_c = deltas * W / pp.A_C
    PQ = np.array([cushion_air_power(p, pp) for p in p_c])
    P_c, Q = PQ[:, 0], PQ[:, 1]
    P_d = R * V_T
    P = P_c + P_d
    dP = np.gradient(P, deltas)
    z = np.array([o["z"] for o in ops])
    p_track = np.array([o["p_track"] for o in ops])
    feasible = (z <= Z_LIMIT) & (p_track <= soil.bearing_capacity)
    interior = bool(np.any((dP[:-1] < 0) & (dP[1:] > 0)))
    k_min = int(np.argmin(P))
    k_con = int(np.argmin(np.where(feasible, P, np.inf))) if feasible.any() else None
    return {"delta": deltas, "F": F, "F_plus_drag": F + R_drag, "R": R, "R_drag": R_drag, "P": P,
            "P_c": P_c, "P_d": P_d, "Q": Q, "dPdd": dP, "z": z, "p_track": p_track, "slip": slip,
            "feasible": feasible, "interior_optimum": interior, "dPdd_at_0": float(dP[0]),
            "delta_opt": float(deltas[k_min]), "P_opt": float(P[k_min]),
            "delta_con": float(deltas[k_con]) if k_con is not None else math.nan,
            "P_con": float(P[k_con]) if k_con is not None else math.nan,
            "fmu_vs_component": _maxdiff(y, yc)}


# ----------------------------------------------------------------------------------------
# P1 Eqs. 15-24: the cushion spring
# ----------------------------------------------------------------------------------------
def cushion_table(W_ac: float = DELTA_P1 * W_LOADED, build_dir=None) -> dict[str, Any]:
    """Eqs. 15-24 by the closed forms, and the plenum_qs FMU at the same pressure."""
    pp = PlenumParams()
    p_f = plm.final_pressure(W_ac, pp.A_C, pp.p_atm)                      # Eq. 17 (absolute)
    k_C = plm.cushion_stiffness(p_f, pp.A_C, pp.h_i, pp.n_poly)           # Eq. 18
    dz = plm.compression(W_ac, k_C)                                       # Eq. 19
    M_ac = W_ac / plm.G
    f_fixed = plm.natural_frequency_fixed(k_C, M_ac)                      # Eq. 20
    k_F = plm.free_surface_stiffness(pp.A_C)                              # Eq. 21
    k_T = plm.series_stiffness(k_C, k_F)                                  # Eq. 22
    dz_T = plm.total_heave(W_ac, k_C, k_F)                                # Eq. 23
    f_free = plm.natural_frequency_free(k_T, M_ac)                        # Eq. 24
    # gauge-pressure reading of Eq. 18 (the model notes reject it): much softer
    k_C_gauge = plm.cushion_stiffness(W_ac / pp.A_C, pp.A_C, pp.h_i, pp.n_poly)
    # the quasi-static plenum FMU at the fan speed that holds p = W_ac / A_C on the ground
    p_target = W_ac / pp.A_C
    h = plm.leak_gap(0.0, pp)  # plate on the ground: h_c + gap_smooth / 2
    c2 = (h * pp.L_c * pp.D_c) ** 2 * 2.0 / pp.rho
    s = math.sqrt(p_target * (pp.Q_max ** 2 / pp.dp_max + c2)) / pp.Q_max
    omega = s * pp.omega_ref
    names = ["p_cushion", "F_lift", "k_cushion", "f_fixed", "Q_leak"]
    n = 401
    times = 0.01 * np.arange(n)
    rows = np.column_stack([np.full(n, omega), np.zeros(n), np.zeros(n)])
    y = run_fmu_series(fmu_path("plenum_qs", build_dir), {"omega_fan0": omega}, ["fan_speed_cmd", "plate_gap",
                       "plate_gap_rate"], names, times, rows)[-1]
    comp = QuasiStaticPlenum(PlenumParams(omega_fan0=omega))
    yc = comp.output_dict(0.0, comp.initial_state(), rows[0])
    fmu = dict(zip(names, map(float, y)))
    return {"W_ac": W_ac, "p_f": p_f, "k_C": k_C, "dz": dz, "M_ac": M_ac, "f_fixed": f_fixed, "k_F": k_F,
            "k_T": k_T, "dz_T": dz_T, "f_free": f_free, "k_C_gauge": k_C_gauge, "omega_fan": omega,
            "fmu": fmu, "fmu_vs_component": max(abs(fmu[k] - yc[k]) / max(1.0, abs(yc[k])) for k in names),
            "fmu_vs_closed_form": max(abs(fmu["k_cushion"] - k_C) / k_C, abs(fmu["f_fixed"] - f_fixed) / f_fixed,
                                      abs(fmu["p_cushion"] - p_target) / p_target)}


# ----------------------------------------------------------------------------------------
# co-simulation: steady values, battery range
# ----------------------------------------------------------------------------------------
STEADY_COLUMNS = ("vehicle.x", "vehicle.v", "vehicle.z", "vehicle.load_ratio", "vehicle.slip",
                  "terrain.F_traction", "terrain.R_motion", "terrain.R_drag", "terrain.shear_cap",
                  "terrain.F_support", "terrain.A_t", "propeller.thrust", "propeller.P_electric",
                  "electrical.P_track_electric", "electrical.P_battery", "electrical.i_batt",
                  "electrical.v_oc", "plenum.P_fan_electric", "plenum.p_cushion", "plenum.F_lift")


def steady_run(W: float, v_kmh: float, *, fast: bool, build_dir=None, system=None) -> dict[str, float]:
    """Mean values on firm ground after the speed ramp (plain default system)."""
    from ..engine.run import RunOptions, run
    s = (system or plain_system(build_dir)).copy()
    s.set("vehicle.W", W)
    s.set("controller.v_target", v_kmh / 3.6)
    s.set("vehicle.z0", ter.static_track_sinkage(W))  # as the default: tracks alone at rest
    s.set("terrain.patch1.enabled", False)            # steady values on firm Sarawak
    # CI (--fast): a steeper speed ramp so the steady window comes sooner
    ramp = 2.0 if fast else 0.5  # controller.ramp_rate [m/s2] (0.5 = the default)
    s.set("controller.ramp_rate", ramp)
    t_steady = v_kmh / 3.6 / ramp + 1.0
    stop = math.ceil(t_steady) + (1.0 if fast else 6.0)
    experiment = s.experiment.replace(stop_time=stop)
    experiment.stop_condition = None   # steady values over a fixed window
    res = run(s, experiment, RunOptions(record=list(STEADY_COLUMNS)))
    c = {k: np.asarray(res.column(k), float) for k in ("time", *STEADY_COLUMNS)}
    win = c["time"] >= t_steady
    if win.sum() < 5:
        raise RuntimeError(f"steady window empty (W={W}, v={v_kmh})")
    mean = {k: float(np.mean(c[k][win])) for k in STEADY_COLUMNS}
    mean["P_ocv"] = float(np.mean((c["electrical.v_oc"] * c["electrical.i_batt"])[win]))
    mean["mobilised"] = float(np.mean((c["terrain.F_traction"] / c["terrain.shear_cap"])[win]))
    mean["max_z"] = float(np.max(c["vehicle.z"][win]))
    mean["max_z_run"] = float(np.max(c["vehicle.z"]))
    mean["status"] = res.status
    mean["window_s"] = float(np.sum(win) * s.experiment.step)
    ep = ElectricalParams()
    E_pack = ep.capacity_C * 0.5 * (ep.v_oc_empty + ep.v_oc_full)      # J, SOC 1 -> 0
    mean["E_pack_Wh"] = E_pack / 3600.0
    mean["range_km"] = E_pack / mean["P_ocv"] * mean["vehicle.v"] / 1000.0
    mean["range_km_to_engine_on"] = mean["range_km"] * (1.0 - ep.soc_engine_on)
    return mean


# ----------------------------------------------------------------------------------------
# swaps (heactv compare's checks + the default summary)
# ----------------------------------------------------------------------------------------
def _run_summary(system, stop_time=None) -> dict[str, Any]:
    """The summary of a run of ``system``'s own experiment (to ``stop_time`` without its stop
    condition when given)."""
    from ..engine.run import run
    from ..vehicle.summary import summarize
    experiment = system.experiment
    if stop_time:
        experiment = experiment.replace(stop_time=stop_time)
        experiment.stop_condition = None
    res = run(system, experiment)
    cols = {k: res.column(k) for k in res.columns}
    return summarize(cols, res.status, res.steps)


def swap_variants(build_dir=None) -> dict[str, Callable]:
    from ..engine.checks import check_replacement
    from ...fmus.build import ensure_fmus

    def law(s):
        s.set("terrain.traction_law", 1)

    def sepang(s):
        for k, v in soil_parameters(ter.SEPANG).items():
            s.set(f"terrain.{k}", v)
        for k in ("c", "phi", "K_w"):
            s.set(f"terrain.patch1.{k}", getattr(ter.SEPANG, k))
        s.set("terrain.patch1.k_p", 0.5 * ter.SEPANG.k_p)
        s.set("terrain.patch1.m_m", 0.5 * ter.SEPANG.m_m)

    def plenum_qs(s):
        p = ensure_fmus(("plenum_qs",), build_dir)["plenum_qs"]
        check_replacement(s, "plenum", p)
        s.components["plenum"].fmu = Path(p)
        # the quasi-static cushion feeds plate_gap_rate through to F_lift, and the vehicle
        # F_lift through to plate_gap_rate: an algebraic loop the master iterates
        s.experiment.iterate_loops = True

    return {"terrain: Janosi-Hanamoto (traction_law = 1)": law,
            "terrain: Sepang instead of Sarawak": sepang,
            "plenum -> plenum_qs FMU (quasi-static cushion)": plenum_qs}


def swap_study(build_dir=None, stop_time: float | None = None) -> dict[str, Any]:
    base_sys = plain_system(build_dir)
    out = {"baseline": _run_summary(base_sys, stop_time)}
    for label, fn in swap_variants(build_dir).items():
        s = base_sys.copy()
        fn(s)
        out[label] = _run_summary(s, stop_time)
    return out


# ----------------------------------------------------------------------------------------
# the claims
# ----------------------------------------------------------------------------------------
def _verdict(paper: float, ours: float) -> str:
    return "reproduced" if abs(ours - paper) <= TOL * abs(paper) else "not reproducible"


def _trend(paper: float, ours: float, trend_ok: bool) -> str:
    """reproduced within 10 %; else "trend only" when the paper's trend/shape holds."""
    if abs(ours - paper) <= TOL * abs(paper):
        return "reproduced"
    return "trend only" if trend_ok else "not reproducible"


def claims(sl: dict, ds: dict, ds_sar: dict, st: dict[str, dict], pr: dict) -> list[dict]:
    """The claims table: id, source, quantity, paper/our value, unit, method, verdict, reason."""
    C: list[dict] = []

    def add(id_, source, quantity, paper, ours, unit, method, verdict=None, reason="", cosim=False):
        v = verdict or _verdict(paper, ours)
        C.append({"id": id_, "source": source, "quantity": quantity, "paper_value": paper,
                  "our_value": float(ours), "unit": unit, "method": method, "verdict": v,
                  "reason": reason, "cosim": cosim})

    contradiction = ("TE and TC claims contradict each other: with R independent of slip, "
                     "dTE/di < 0 wherever dF/di <= 0, so the TE maximum lies below the slip of "
                     "the traction maximum; the paper has TE peak at 8.5 % > TC peak at 4.5 %")
    add("p1_te_peak", "P1 Fig. 7 / text / concl. (iii)", "peak tractive efficiency", 62.0,
        100 * sl["te_peak"], "%", "TE = (F-R)/F (1-i), terrain FMU, P1 terrain, delta 0.2",
        verdict=_trend(62.0, 100 * sl["te_peak"], True),
        reason="peaked curve as in Fig. 7; value from the P1 terrain resistances")
    add("p1_te_peak_slip", "P1 Fig. 7 / text", "slip at peak TE", 8.5, 100 * sl["te_peak_slip"], "%",
        "argmax of TE(i)", reason=contradiction + f"; K_w = {ter.P1_SOIL.K_w * 100:g} cm puts the "
        "traction peak at i* = 1.793 K_w / L")
    add("p1_tc_peak", "P1 Fig. 8 / text", "peak traction coefficient", 87.0, 100 * sl["tc_peak"], "%",
        "TC = F / (A_t c + W_t tan phi) (mobilised shear), max of Eq. 5 bracket = 0.8112",
        reason="the peak-type law caps the mobilised fraction at 81.1 %")
    add("p1_tc_peak_slip", "P1 Fig. 8 / text", "slip at peak TC", 4.5, 100 * sl["tc_peak_slip"], "%",
        "argmax of TC(i) = i* = 1.793 K_w / L", reason="needs K_w ~ 2.8 cm; P1/Sepang K_w is 0.635 cm")
    add("p1_tc_at_8_5", "P1 text / abstract / concl. (iii)", "TC at 8.5 % slip", 71.0, 100 * sl["tc_at_8_5"],
        "%", "TC(i = 8.5 %)", reason="8.5 % is far beyond our traction peak; the shape ratio "
        "TC(8.5)/TC(4.5) = 0.816 of the paper would follow from the peak-type law (0.843) only "
        "if the peak were at 4.5 %")
    cap0 = ds["F"][0] / ter.PEAK_BRACKET_MAX
    add("p1_te_delta_0", "P1 Fig. 9 / text", "tractive effort at delta = 0 (paper: the largest)", 3.9,
        float(ds["F_plus_drag"][0]) / 1000, "kN", "P1 Eq. 5 incl. +R_drag at the traction peak, P1 terrain",
        reason="3.9 kN > W = 3.43 kN: above the soil shear capacity A_t c + W tan phi "
        f"({cap0 / 1000:.2f} kN) at any slip")
    add("p1_te_delta_08", "P1 Fig. 9 / text", "tractive effort at delta = 0.8 (paper: the smallest)", 1.87,
        float(ds["F_plus_drag"][-1]) / 1000, "kN", "as above (delta range 0..0.8 assumed)",
        reason="same shear-capacity limit; with +R_drag our effort rises with delta (beta_max < 1)")
    tr_F = "trend only" if ds["F"][-1] < ds["F"][0] else "not reproducible"
    add("p1_te_trend", "P1 Fig. 9", "gross traction falls with delta (ratio delta=0.8 / delta=0)", 1.87 / 3.9,
        float(ds["F"][-1] / ds["F"][0]), "1", "F (Eq. 5 without +R_drag) at the peak slip",
        verdict=tr_F, reason="decreasing as in Fig. 9 (gross traction); the ratio's agreement depends on "
        "the assumed delta range, so only the trend counts")
    add("p1_R_min", "P1 Fig. 10 / text", "smallest motion resistance", 0.45, float(np.min(ds["R"])) / 1000,
        "kN", "R = R_c + R_in + R_drag (P1 Eqs. 6-9)",
        verdict=_trend(0.45, float(np.min(ds["R"])) / 1000, ds["R"][-1] > ds["R"][0]),
        reason="increasing with delta (drag) as in Fig. 10; the magnitudes follow from Table 1")
    add("p1_R_max", "P1 Fig. 10 / text", "largest motion resistance", 1.32, float(np.max(ds["R"])) / 1000,
        "kN", "as above", verdict=_trend(1.32, float(np.max(ds["R"])) / 1000, ds["R"][-1] > ds["R"][0]),
        reason="drag R_drag = delta W tan phi; 1.32 kN would need tan phi ~ 0.48")
    add("p1_P_min", "P1 Fig. 11 / text", "smallest total power", 1.25, float(np.min(ds["P"])) / 1000, "kW",
        "P1 Eqs. 11-13: p Q + R v_t, h_c 3 mm, D_c 0.6, eta 1", reason="cushion air power depends on "
        "the assumed skirt clearance (not in the papers)", verdict=_trend(1.25, float(np.min(ds["P"])) / 1000, ds["P"][-1] > ds["P"][0]))
    add("p1_P_max", "P1 Fig. 11 / text", "largest total power", 8.3, float(np.max(ds["P"])) / 1000, "kW",
        "as above", verdict=_trend(8.3, float(np.max(ds["P"])) / 1000, ds["P"][-1] > ds["P"][0]),
        reason="increasing with delta as in Fig. 11")
    opt_reason = ("P1 Eq. 14 has no interior zero: dP/d delta > 0 at delta = 0 "
                  f"({ds['dPdd_at_0']:.0f} W per unit delta), so the unconstrained optimum is delta = 0; "
                  "constrained (z <= 70 mm, p_track <= bearing capacity) optimum: "
                  f"delta = {ds['delta_con']:.2f} on the P1 terrain, {ds_sar['delta_con']:.2f} on Sarawak"
                  ) if not ds["interior_optimum"] else "interior optimum of Eq. 14"
    add("p1_delta_opt", "P1 Fig. 11 / text, Eq. 14", "optimum load distribution ratio", 0.2,
        ds["delta_con"], "1", "argmin P subject to z <= 70 mm, p_track <= bearing (P1 terrain)",
        reason=opt_reason)
    add("p1_P_opt", "P1 Fig. 11 / text", "power at the optimum", 3.5, ds["P_con"] / 1000, "kW",
        "P at the constrained optimum", reason="the paper's 3.5 kW exceeds the 3.4 kW battery supply "
        "P2 states; our power is the quasi-static P1 Eq. 12 with eta = 1")
    add("p1_delta_sarawak", "P1 abstract", "share of the weight on the cushion (Sarawak)", 25.0,
        100 * ds_sar["delta_con"], "%", "smallest delta with z <= 70 mm on Sarawak (quasi-static)",
        reason=f"close ({100 * ds_sar['delta_con'] / 0.25 - 100:+.0f} %) but outside 10 %; the co-simulation's steady "
        f"load ratio is {100 * st['3.43@10']['vehicle.load_ratio']:.1f} %")
    # P2 Fig. 8: ground pressure
    for W, paper, key in ((W_DRY, 2.33, "2.45"), (W_LOADED, 3.26, "3.43")):
        add(f"p2_vgp_{key}", "P2 Fig. 8 / text", f"vehicle ground pressure with cushion, {key} kN", paper,
            ter.vehicle_ground_pressure(W) / 1000, "kPa", "W / (A_t + A_C), 0.508 + 0.544 m2")
    add("p2_vgp_no_cushion", "P2 Fig. 8 / text", "VGP without cushion above 5 kPa for 2.45 kN",
        5.0, W_DRY / 0.508 / 1000, "kPa", "W / A_t, A_t = 0.508 m2",
        verdict="not reproducible", reason="2.45 kN / 0.508 m2 = 4.82 kPa is below 5 kPa, not above")
    # P2 Figs. 6-7, 9 and conclusions: co-simulation
    s10 = st["3.43@10"]
    add("p2_track_force", "P2 Fig. 6 / text", "tractive effort of the tracks (3.43 kN)", 0.49,
        s10["terrain.F_traction"] / 1000, "kN", "co-simulation, steady 10 km/h, firm Sarawak", cosim=True,
        reason="our tracks carry the resistance minus the propeller thrust")
    add("p2_prop_thrust", "P2 Fig. 6 / text", "propeller thrust (3.43 kN)", 0.54,
        s10["propeller.thrust"] / 1000, "kN", "co-simulation, thrust command = cushion drag", cosim=True,
        reason="the controller asks the propeller for the cushion drag (P2 Eq. 22 reading)")
    add("p2_motor_power", "P2 Fig. 7 / text", "electric power per track motor", 0.90,
        s10["electrical.P_track_electric"] / 2000, "kW", "co-simulation, P_track_electric / 2", cosim=True,
        reason=f"follows our smaller track force: F v / P = "
        f"{100 * s10['terrain.F_traction'] * s10['vehicle.v'] / s10['electrical.P_track_electric']:.0f} % drive "
        f"efficiency vs the paper's 490 N x 2.78 m/s / 1.8 kW = {100 * 490 * V_T / 1800:.0f} %")
    add("p2_prop_power", "P2 Fig. 7 / text", "propeller power for 0.54 kN", 1.80,
        pr["P_540"] / 1000, "kW", "momentum theory, D 1.1 m, FM 0.72, V = 2.78 m/s",
        reason=f"momentum theory needs {pr['P_540'] / 1000:.1f} kW for 540 N; 1.8 kW buys "
        f"{pr['T_1800']:.0f} N (D = 1.1 m); 0.54 kN at 1.8 kW would need D ~ 5 m")
    add("p2_prop_2.45", "P2 Fig. 9 / text", "propeller power, 2.45 kN vehicle", 1.28,
        st["2.45@10"]["propeller.P_electric"] / 1000, "kW", "co-simulation, steady 10 km/h", cosim=True,
        reason=f"the lighter vehicle needs no cushion (sinkage {1e3 * st['2.45@10']['vehicle.z']:.1f} mm "
        "< 70 mm), so the propeller idles")
    add("p2_prop_3.43", "P2 Fig. 9 / text", "propeller power, 3.43 kN vehicle", 2.2,
        s10["propeller.P_electric"] / 1000, "kW", "co-simulation, steady 10 km/h", cosim=True,
        reason="propeller limited by its 12 V drive")
    p245 = st["2.45@10"]["propeller.P_electric"]
    ratio = st["3.43@10"]["propeller.P_electric"] / p245 if p245 > 1.0 else math.nan
    add("p2_prop_ratio", "P2 Fig. 9", "propeller power ratio 3.43 kN / 2.45 kN", 2.2 / 1.28, ratio, "1",
        "co-simulation", cosim=True, verdict=None if math.isfinite(ratio) else "not reproducible",
        reason=(f"the 2.45 kN vehicle sinks only {1e3 * st['2.45@10']['vehicle.z']:.1f} mm < 70 mm on Sarawak: "
                "no cushion load, no drag, no thrust") if not math.isfinite(ratio) else "")
    sar = ter.SARAWAK
    need = W_LOADED * math.tan(math.radians(sar.phi)) + float(ter.internal_resistance(W_LOADED, V_T))
    add("p2_need_1.4", "P2 concl. 2(i), Eqs. 12-13", "force the vehicle must develop", 1.4, need / 1000, "kN",
        "W tan phi + R_in (Sarawak, phi 20 deg, 10 km/h)", reason="P2 Eq. 12-13 read as friction + R_in; "
        "with phi = 6.3 deg it would be "
        f"{(W_LOADED * math.tan(math.radians(6.3)) + float(ter.internal_resistance(W_LOADED, V_T))) / 1000:.2f} kN")
    mob = 100 * s10["mobilised"]
    add("p2_tc_77_85", "P2 concl. 4(iii)", "traction coefficient (mid of 77-85 %)", 81.0, mob, "%",
        "co-simulation: F / (A_t c + W_t tan phi) at the operating slip", cosim=True,
        reason="at steady speed the vehicle mobilises only this share of the soil's shear capacity; "
        "77-85 % is near the peak-type cap 81.1 %, i.e. the traction peak, not an operating point")
    add("p1_sinkage_70", "P1 concl. (ii), P2 concl. 4(iv)", "largest sinkage with cushion (3.43 kN)", 70.0,
        1000 * st["3.43@10"]["max_z"], "mm", "co-simulation, max over the steady window (firm Sarawak)",
        verdict="reproduced" if 1000 * st["3.43@10"]["max_z"] <= 70.0 * (1 + TOL) else "not reproducible",
        cosim=True, reason="upper bound: reproduced if <= 70 mm (+10 %); the start from the tracks-alone "
        f"static sinkage ({1e3 * st['3.43@10']['max_z_run']:.1f} mm) before the cushion inflates is excluded")
    zt = ter.static_track_sinkage(W_LOADED)
    add("p2_sinkage_no_cushion", "P2 concl. 4(iv)", "sinkage without cushion (3.43 kN) exceeds 70 mm", 70.0,
        1000 * zt, "mm", "static track sinkage A_t(z) p(z) = W (Sarawak)",
        verdict="reproduced" if zt > Z_LIMIT else "not reproducible",
        reason="claim is a lower bound: reproduced if > 70 mm")
    add("p1_gcp_7", "P1 concl. (ii)", "track ground pressure with cushion below 7 kPa", 7.0,
        st["3.43@10"]["terrain.F_support"] / st["3.43@10"]["terrain.A_t"] / 1000, "kPa",
        "co-simulation, F_support / A_t", cosim=True,
        verdict="reproduced" if st["3.43@10"]["terrain.F_support"] / st["3.43@10"]["terrain.A_t"] < 7000
        else "not reproducible", reason="upper bound")
    ep = ElectricalParams()
    for v in (10, 15):
        sv = st[f"3.43@{v}"]
        slow = sv["vehicle.v"] * 3.6 < 0.95 * v
        add(f"p2_range_{v}", "P2 text", f"range on one charge at {v} km/h (3.43 kN)", 24.0,
            sv["range_km"], "km", "pack energy (SOC 1 -> 0, mean OCV) / steady OCV power x speed",
            cosim=True, reason=f"{ep.n_batt} x {ep.C_Ah:g} Ah is our assumption (papers give no capacity)"
            + (f"; the 12 V drive (G = {ep.G:g}) reaches only {sv['vehicle.v'] * 3.6:.1f} km/h" if slow else ""))
    rmin = min(st["3.43@10"]["range_km"], st["3.43@15"]["range_km"])
    add("p2_range_15km", "P2 concl. 3", "range at least 15 km on one charge", 15.0, rmin, "km",
        "smaller of the two ranges above", cosim=True,
        verdict="reproduced" if rmin >= 15.0 else "not reproducible", reason="lower bound")
    return C


def propeller_numbers() -> dict[str, float]:
    from scipy.optimize import brentq
    pp = PropellerParams()
    P540 = shaft_power(540.0, V_T, pp.rho, pp.area, pp.FM)
    T1800 = brentq(lambda T: shaft_power(T, V_T, pp.rho, pp.area, pp.FM) - 1800.0, 1e-6, 540.0)
    # disc diameter for 540 N at 1.8 kW
    D = brentq(lambda D: shaft_power(540.0, V_T, pp.rho, math.pi * D * D / 4, pp.FM) - 1800.0, 0.5, 50.0)
    return {"P_540": P540, "T_1800": T1800, "D_540_1800": D}


# ----------------------------------------------------------------------------------------
# figures and page
# ----------------------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def figures(sl, ds, ds_sar, st, out: Path, suffix: str = "") -> list[Path]:
    plt = _plt()
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    a1.plot(100 * sl["slip"], 100 * sl["te"], label="ours (P1 terrain, delta 0.2)")
    a1.plot([8.5], [62], "r*", ms=12, label="P1: 62 % at 8.5 %")
    a1.set_xlabel("slip [%]"); a1.set_ylabel("tractive efficiency [%]"); a1.legend(); a1.grid(alpha=0.3)
    a1.set_title("P1 Fig. 7: TE = (F-R)/F (1-i)")
    a2.plot(100 * sl["slip"], 100 * sl["tc"], label="TC = F/(A c + W_t tan phi)")
    a2.plot(100 * sl["slip"], 100 * sl["tc_w"], "--", label="F/W")
    a2.plot([4.5, 8.5], [87, 71], "r*", ms=12, label="P1: 87 % at 4.5 %, 71 % at 8.5 %")
    a2.set_xlabel("slip [%]"); a2.set_ylabel("traction coefficient [%]"); a2.legend(); a2.grid(alpha=0.3)
    a2.set_title("P1 Fig. 8")
    fig.tight_layout(); p = out / f"p1_fig7_8_slip{suffix}.png"; fig.savefig(p, dpi=100); plt.close(fig)
    paths.append(p)
    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    for d, lab, ls in ((ds, "P1 terrain", "-"), (ds_sar, "Sarawak", "--")):
        ax[0].plot(d["delta"], d["F"] / 1000, ls, label=f"gross F, {lab}")
        ax[0].plot(d["delta"], d["F_plus_drag"] / 1000, ls, label=f"F + R_drag, {lab}")
        ax[1].plot(d["delta"], d["R"] / 1000, ls, label=lab)
        ax[2].plot(d["delta"], d["P"] / 1000, ls, label=lab)
        ax[2].axvline(d["delta_con"], ls=ls, color="gray", lw=0.8)
    ax[0].axhspan(1.87, 3.9, color="r", alpha=0.1, label="P1 1.87-3.9 kN")
    ax[1].axhspan(0.45, 1.32, color="r", alpha=0.1, label="P1 0.45-1.32 kN")
    ax[2].axhspan(1.25, 8.3, color="r", alpha=0.1, label="P1 1.25-8.3 kW")
    ax[2].plot([0.2], [3.5], "r*", ms=12, label="P1 optimum 0.2, 3.5 kW")
    for a, t in zip(ax, ("P1 Fig. 9 tractive effort [kN]", "P1 Fig. 10 motion resistance [kN]",
                         "P1 Fig. 11 total power [kW] (grey: constrained optimum)")):
        a.set_xlabel("load distribution ratio delta"); a.set_title(t, fontsize=9); a.legend(fontsize=7)
        a.grid(alpha=0.3)
    fig.tight_layout(); p = out / f"p1_fig9_11_delta{suffix}.png"; fig.savefig(p, dpi=100); plt.close(fig)
    paths.append(p)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    labels = ["2.45 kN", "3.43 kN"]
    xs = np.arange(2)
    a1.bar(xs - 0.3, [W_DRY / 0.508 / 1e3, W_LOADED / 0.508 / 1e3], 0.2, label="W / A_t (no cushion)")
    a1.bar(xs - 0.1, [ter.vehicle_ground_pressure(W_DRY) / 1e3, ter.vehicle_ground_pressure(W_LOADED) / 1e3],
           0.2, label="W / (A_t + A_C) (ours)")
    a1.bar(xs + 0.1, [2.33, 3.26], 0.2, label="P2 Fig. 8")
    a1.bar(xs + 0.3, [st["2.45@10"]["terrain.F_support"] / st["2.45@10"]["terrain.A_t"] / 1e3,
                      st["3.43@10"]["terrain.F_support"] / st["3.43@10"]["terrain.A_t"] / 1e3], 0.2,
           label="track pressure, co-sim")
    a1.set_xticks(xs, labels); a1.set_ylabel("kPa"); a1.legend(fontsize=7); a1.set_title("ground pressure")
    a2.bar(xs - 0.2, [1e3 * ter.static_track_sinkage(W_DRY), 1e3 * ter.static_track_sinkage(W_LOADED)], 0.4,
           label="without cushion (static)")
    a2.bar(xs + 0.2, [1e3 * st["2.45@10"]["vehicle.z"], 1e3 * st["3.43@10"]["vehicle.z"]], 0.4,
           label="with cushion (co-sim, steady)")
    a2.axhline(70, color="r", ls="--", label="70 mm")
    a2.set_xticks(xs, labels); a2.set_ylabel("sinkage [mm]"); a2.legend(fontsize=7)
    a2.set_title("P2 Fig. 8, Sarawak")
    fig.tight_layout(); p = out / f"p2_fig8_pressure{suffix}.png"; fig.savefig(p, dpi=100); plt.close(fig)
    paths.append(p)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    s = st["3.43@10"]
    a1.bar(["tracks F", "propeller T", "R_motion"], [s["terrain.F_traction"], s["propeller.thrust"],
                                                     s["terrain.R_motion"]], label="ours")
    a1.plot([0, 1], [490, 540], "r*", ms=12, label="P2 Fig. 6")
    a1.set_ylabel("N"); a1.legend(); a1.set_title("P2 Fig. 6 (3.43 kN, 10 km/h)")
    a2.bar(["motor (each)", "propeller", "fan"], [s["electrical.P_track_electric"] / 2,
                                                  s["propeller.P_electric"], s["plenum.P_fan_electric"]],
           label="ours")
    a2.plot([0, 1], [900, 1800], "r*", ms=12, label="P2 Fig. 7")
    a2.set_ylabel("W"); a2.legend(); a2.set_title("P2 Fig. 7 electric power")
    fig.tight_layout(); p = out / f"p2_fig6_7_forces_power{suffix}.png"; fig.savefig(p, dpi=100); plt.close(fig)
    paths.append(p)
    return paths


def _fmt(v: float | None) -> str:
    if isinstance(v, str):
        return v
    if v is None or not math.isfinite(v):
        return "n/a"
    if v == 0:
        return f"{v:g}"
    return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.4g}"


def render_claims_table(entries: Sequence[Mapping[str, Any]]) -> str:
    rows = ["| id | claim | paper, figure | paper | ours | unit | equations / interpretation | verdict | reason |",
            "|---|---|---|---|---|---|---|---|---|"]
    for e in entries:
        rows.append(f"| `{e['id']}` | {e['quantity']} | {e['source']} | {_fmt(e['paper_value'])} | "
                    f"{_fmt(e['our_value'])} | {e['unit']} | {e['method']} | **{e['verdict']}** | "
                    f"{e['reason'] or '-'} |")
    return "\n".join(rows)


def verdict_counts(entries) -> dict[str, int]:
    out = {"reproduced": 0, "trend only": 0, "not reproducible": 0}
    for e in entries:
        out[e["verdict"]] += 1
    return out


def render_doc(res: dict, figs: Sequence[Path], doc: Path) -> str:
    cu = res["cushion"]
    sl, ds, ds_sar = res["slip_sweep"], res["delta_sweep"], res["delta_sweep_sarawak"]
    counts = verdict_counts(res["claims"])
    rel = [p.relative_to(doc.parent) if p.is_relative_to(doc.parent) else p for p in figs]
    terr = "\n".join(f"| `{k}` | {s.k_p:g} | {s.m_m:g} | {s.c:g} | {s.phi:g} | {s.K_w:g} | "
                     f"{s.bearing_capacity:g} | {TERRAIN_SOURCE[k]} |" for k, s in TERRAINS.items())
    st = res["steady"]
    steady_rows = "\n".join(
        f"| {k} | {v['vehicle.v'] * 3.6:.2f} | {1e3 * v['vehicle.z']:.1f} | {v['vehicle.load_ratio']:.3f} | "
        f"{v['terrain.F_traction']:.0f} | {v['propeller.thrust']:.0f} | {v['terrain.R_motion']:.0f} | "
        f"{v['electrical.P_track_electric']:.0f} | {v['propeller.P_electric']:.0f} | {v['plenum.P_fan_electric']:.0f} | "
        f"{v['P_ocv']:.0f} | {v['range_km']:.1f} | {v['range_km_to_engine_on']:.1f} |" for k, v in st.items())
    sw = res.get("swaps")
    if sw:
        keys = [k for k in sw["baseline"] if k not in ("status",)]
        hdr = "| quantity | baseline | " + " | ".join(k for k in sw if k != "baseline") + " |"
        sep = "|---|---|" + "---|" * (len(sw) - 1)
        lines = [hdr, sep]
        for q in keys:
            b = sw["baseline"][q]
            cells = []
            for k, v in sw.items():
                if k == "baseline":
                    continue
                x = v.get(q)
                if isinstance(x, (int, float)) and isinstance(b, (int, float)) and x is not None and b is not None:
                    cells.append(f"{_fmt(x)} ({x - b:+.3g})")
                else:
                    cells.append(str(x))
            lines.append(f"| {q} | {_fmt(b) if isinstance(b, (int, float)) else b} | " + " | ".join(cells) + " |")
        swap_text = "\n".join(lines)
    else:
        swap_text = "(not run: `--fast`)"
    fc = res["fmu_checks"]
    return f"""# Validation against the papers

Generated by `{COMMAND}` (do not edit by hand; a test checks that the claims table below is
the one in `docs/validation/validation.json`, and `--fast` recomputes the FMU-derived
values in CI).

**Summary**: {len(res['claims'])} numeric claims: {counts['reproduced']} reproduced (within 10 %),
{counts['trend only']} trend only, {counts['not reproducible']} not reproducible.

## Definitions

* slip i = 1 - v / (r omega) (P1); the quasi-static sweeps use v = v_t (1 - i), v_t = 10 km/h.
* **tractive efficiency** TE = drawbar power / input power = (F - R)/F (1 - i), 0 when F <= R
  (P1: TE = 0 in uniform motion, F = R), F the gross traction of both tracks (P1 Eq. 5 without
  "+R_drag"), R = R_c + R_in + R_drag (P1 Eq. 9).
* **traction coefficient** TC = F / (A_t c + W_t tan phi): the mobilised fraction of the soil's
  shear capacity, i.e. the bracket of P1 Eq. 5.  Why: of the three candidates only this one can
  reach the paper's 71-87 %; F/W (dashed in the figure) is at most
  {100 * sl['tc_w_peak']:.1f} % on the P1 terrain and (F - R)/W less, because A_t c + W tan phi is only
  a fraction of W on peat.  Its maximum is the bracket maximum 0.8112 at i L / K_w = 1.793.
* **tractive effort** (P1 Fig. 9): P1 Eq. 5 as printed, F + R_drag (the propeller's added thrust),
  at the traction-peak slip; the gross F is shown too.
* **load distribution ratio** delta = W_v(ac) / W (P1 Eq. 3): the tracks carry (1 - delta) W at their
  static sinkage (A_t(z) p(z) = (1 - delta) W), the cushion delta W at p'_o = delta W / A_C.
* **total power** (P1 Eqs. 11-13): P = p'_o Q + R_t v_t, Q = h_c L_c D_c sqrt(2 p'_o / rho) with
  the plenum defaults h_c = 3 mm, D_c = 0.6 (not given by the papers), fan efficiency 1.

## Parameter sets (one per terrain, never tuned per claim)

| terrain | k_p [N/m3] | m_m [N/m3] | c [Pa] | phi [deg] | K_w [m] | bearing [Pa] | source |
|---|---|---|---|---|---|---|---|
{terr}

P1's claims (Figs. 7-11) use `p1`, P2's use `sarawak` (the default system's terrain).  Vehicle,
cushion, propeller and battery: the component defaults (docs/models/*.md).

## Claims

{render_claims_table(res['claims'])}

## Figures

![P1 Figs. 7-8]({rel[0]})

P1 Figs. 7-8 from the terrain FMU (memoryless Eq. 5, P1 terrain, delta = 0.2, sinkage
{1e3 * sl['op']['z']:.1f} mm): TE peak {100 * sl['te_peak']:.1f} % at {100 * sl['te_peak_slip']:.2f} % slip,
TC peak {100 * sl['tc_peak']:.1f} % at {100 * sl['tc_peak_slip']:.2f} % (closed form i* = 1.793 K_w / L =
{100 * sl['i_star_closed_form']:.2f} %).

![P1 Figs. 9-11]({rel[1]})

P1 Eq. 14: dP/d delta at delta = 0 is {ds['dPdd_at_0']:.0f} W (P1 terrain) and
{ds_sar['dPdd_at_0']:.0f} W (Sarawak); interior zero: {ds['interior_optimum']} / {ds_sar['interior_optimum']}.
{'No interior optimum: ' if not ds['interior_optimum'] else ''}the constrained optimum (sinkage <= 70 mm, track
pressure <= bearing capacity) is delta = {ds['delta_con']:.2f} with {ds['P_con'] / 1e3:.2f} kW on the P1 terrain
(the constraints are inactive there: the tracks alone sink {1e3 * ds['z'][0]:.1f} mm) and delta =
{ds_sar['delta_con']:.2f} with {ds_sar['P_con'] / 1e3:.2f} kW on Sarawak (sinkage {1e3 * ds_sar['z'][0]:.1f} mm
without cushion).

![P2 Fig. 8]({rel[2]})

![P2 Figs. 6-7]({rel[3]})

## Co-simulation steady values (plain default system, firm Sarawak, after the ramp)

Soft patch disabled (firm Sarawak); mean over the samples with t >= v_target / ramp_rate + 1 s
({'2' if res['fast'] else '6'} s after that point); default step {res['step_s'] * 1e3:g} ms.

| case (W kN @ km/h) | v [km/h] | z [mm] | load ratio | F_tracks [N] | T_prop [N] | R [N] | P_tracks [W] | P_prop [W] | P_fan [W] | P_batt,OCV [W] | range [km] | to SOC 0.3 [km] |
|---|---|---|---|---|---|---|---|---|---|---|---|---|
{steady_rows}

**Battery range** method: pack energy E = n_batt C_Ah 3600 s/h x mean open-circuit voltage
(8 x 75 Ah x (11.8 + 12.8)/2 V = {st['3.43@10']['E_pack_Wh']:.0f} Wh from SOC 1 to 0; C_Ah = 75 Ah is our
assumption, the papers give none), drawn at the steady power v_oc i_batt (includes the internal
losses, fan, propeller and track motors), so range = E / P x v.  The last column stops at the
recharger threshold SOC 0.3.

## P1 Eqs. 15-24: the cushion spring (W_ac = 0.2 W = {cu['W_ac']:.0f} N)

| quantity | equation | value |
|---|---|---|
| final pressure p_f (absolute) | Eq. 17 | {cu['p_f']:.1f} Pa |
| cushion stiffness k_C = p_f gamma A_C / h_i | Eq. 18 | {cu['k_C']:.0f} N/m |
| compression dz = W_ac / k_C | Eq. 19 | {1e3 * cu['dz']:.3f} mm |
| natural frequency, fixed ground | Eq. 20 | {cu['f_fixed']:.2f} Hz |
| free-surface spring k_F = rho_w g A_C | Eq. 21 | {cu['k_F']:.0f} N/m |
| series spring k_T | Eq. 22 | {cu['k_T']:.0f} N/m |
| total heave W_ac/k_C + W_ac/k_F | Eq. 23 | {1e3 * cu['dz_T']:.1f} mm |
| natural frequency, free surface (M_A = M_ac) | Eq. 24 | {cu['f_free']:.3f} Hz |
| k_C with gauge pressure (rejected reading) | Eq. 18 | {cu['k_C_gauge']:.0f} N/m |

The cushion spring is {cu['k_C'] / cu['k_F']:.0f} times stiffer than the free-surface spring (with absolute
pressure, as the model notes require), so on a free surface the heave is set by k_F.  The quasi-static plenum
FMU held at the fan speed {cu['omega_fan']:.1f} rad/s that gives p = W_ac / A_C on the ground reproduces
k_C and f (Eqs. 18, 20) to {cu['fmu_vs_closed_form']:.1e} (relative).

## Swapping for validation

{swap_text}

How: the traction law and the terrain are *parameters* of the same terrain FMU (`traction_law`,
`soil.*`): a variant FMU would carry identical code with another start value, so we set the
parameter on the system (`System.set`); the cushion is a real FMU swap: the `plenum_qs` FMU
(quasi-static cushion, `QuasiStaticPlenum`) replaces `plenum` after `heactv compare`'s
interface check (`check_replacement`).  Same summary as `heactv run`; difference in brackets.
CLI equivalent of the last column: `heactv compare SYSTEM.ssp --replace plenum=fmus/build/plenum_qs.fmu`.

## FMU against component

Largest relative difference of every output (terrain FMU, slip sweep {fc['slip_sweep']:.1e}, delta sweep
{fc['delta_sweep']:.1e}; plenum_qs FMU vs component {fc['cushion']:.1e}).
"""


# ----------------------------------------------------------------------------------------
# the command
# ----------------------------------------------------------------------------------------
def validate(fast: bool = False, build_dir=None, log=print) -> dict[str, Any]:
    log("validate: terrain FMU sweeps")
    sl = slip_sweep(ter.P1_SOIL, build_dir=build_dir)
    ds = delta_sweep(ter.P1_SOIL, build_dir=build_dir)
    ds_sar = delta_sweep(ter.SARAWAK, build_dir=build_dir)
    log("validate: cushion (plenum_qs FMU)")
    cu = cushion_table(build_dir=build_dir)
    pr = propeller_numbers()
    system = plain_system(build_dir)
    steady = {}
    for W, key in ((W_DRY, "2.45"), (W_LOADED, "3.43")):
        for v in ((10,) if W == W_DRY else (10, 15)):
            log(f"validate: co-simulation {key} kN at {v} km/h")
            steady[f"{key}@{v}"] = steady_run(W, v, fast=fast, build_dir=build_dir, system=system)
    entries = claims(sl, ds, ds_sar, steady, pr)
    res = {"fast": fast, "step_s": system.experiment.step, "claims": entries, "counts": verdict_counts(entries),
           "slip_sweep": sl, "delta_sweep": ds, "delta_sweep_sarawak": ds_sar, "cushion": cu,
           "propeller": pr, "steady": steady,
           "fmu_checks": {"slip_sweep": sl["fmu_vs_component"], "delta_sweep": ds["fmu_vs_component"],
                          "cushion": cu["fmu_vs_component"]}}
    if not fast:
        log("validate: swap runs")
        res["swaps"] = swap_study(build_dir)
        zmax = res["swaps"]["baseline"].get("max_sinkage_m")
        for e in entries:
            if e["id"] == "p1_sinkage_70" and zmax is not None:
                e["reason"] += (f"; the 50 m default run with the soft patch (k_p, m_m halved) reaches "
                                f"{1e3 * zmax:.0f} mm there")
    return res


def _jsonable(o):
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items() if k not in ("fmu", "component")}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    return o


def json_payload(res: dict) -> dict:
    keep = ("id", "source", "quantity", "paper_value", "our_value", "unit", "verdict", "method", "reason", "cosim")
    return {"fast": res["fast"], "counts": res["counts"],
            "claims": [{k: (None if k == "our_value" and not math.isfinite(e[k]) else e[k]) for k in keep}
                       for e in res["claims"]],
            "fmu_checks": res["fmu_checks"], "steady": _jsonable(res["steady"]),
            "cushion": _jsonable(res["cushion"]), "propeller": res["propeller"],
            "delta_optimum": {t: {k: _jsonable(d[k]) for k in ("interior_optimum", "dPdd_at_0", "delta_con", "P_con",
                                                                "delta_opt", "P_opt")}
                              for t, d in (("p1", res["delta_sweep"]), ("sarawak", res["delta_sweep_sarawak"]))},
            "swaps": _jsonable(res.get("swaps"))}


def cmd_validate(args) -> int:
    """Every output where the command line says and only there (docs/reliability.md): with none
    of --out/--json/--doc, the defaults (figures in docs/validation, the page docs/validation.md
    unless --fast); otherwise the figures go to --out (none without it), the JSON to --json, the
    page to --doc, or to docs/validation.md when --out is docs/validation (the documented
    regeneration command).  Each file is written under a temporary name and renamed into place."""
    import os
    from ..engine.errors import UsageError
    from ..engine.results import atomic_write, check_outputs, staged_folder, staged_name
    given = args.out or args.json or args.doc
    fig_dir = Path(args.out) if args.out else (None if given else Path(FIG_DIR))
    if args.doc and fig_dir is None:
        raise UsageError("--doc FILE shows the figures: give --out DIR for them too")
    doc = Path(args.doc) if args.doc else None
    if doc is None and not args.fast and fig_dir is not None and os.path.realpath(fig_dir) == os.path.realpath(FIG_DIR):
        doc = Path(DOC)
    check_outputs({"--json": args.json, "--doc": doc}, folders={"--out": fig_dir})
    res = validate(fast=args.fast, build_dir=getattr(args, "build_dir", None),
                   log=lambda m: print(m, file=sys.stderr))
    figs: list[Path] = []
    if fig_dir is not None:
        with staged_folder(fig_dir) as stage:
            made = figures(res["slip_sweep"], res["delta_sweep"], res["delta_sweep_sarawak"], res["steady"],
                           stage, suffix="_fast" if args.fast else "")
        figs = [staged_name(f, stage, fig_dir) for f in made]
    if doc is not None:
        text = render_doc(res, [f.resolve() for f in figs], doc.resolve())
        with atomic_write(doc) as f:
            f.write(text)
        print(doc)
    if args.json:
        with atomic_write(args.json) as f:
            f.write(json.dumps(json_payload(res), indent=2))
        print(args.json)
    for f in figs:
        print(f)
    c = res["counts"]
    print(f"{len(res['claims'])} claims: {c['reproduced']} reproduced, {c['trend only']} trend only, "
          f"{c['not reproducible']} not reproducible")
    return 0
