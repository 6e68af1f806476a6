"""Validation against the papers: ``heactv validate`` (and the ``heactv accuracy`` entry).

Every number is regenerated from the FMUs and the component functions:

* single-FMU runs with fmpy (:func:`run_fmu_series`) of the terrain FMU (slip and
  load-distribution sweeps, memoryless Eq. 5, under both traction laws) and the quasi-static
  plenum FMU (cushion pressure, stiffness and frequency), each checked against the component
  called directly (the differences are in the JSON under ``fmu_checks`` and in the page);
* co-simulations of the plain default system (truth-fed controller, the system's own
  experiment: algorithm and step) for the steady forces, powers, sinkage, load distribution,
  the propeller tests and the battery range, under both traction laws and both readings of
  Sarawak's friction angle.

**Readings.**  A claim is evaluated under every *reading* that can change it: the traction law
(``traction_law`` 0 = peak-type P1 Eq. 5, 1 = Janosi-Hanamoto) and the parameter set of the
paper's terrain (:data:`TERRAINS`; P1 studies Sarawak: P1 Table 1 k_p, m_m with Sarawak's
shear data; P2 uses Sarawak, P2 Table 1), with phi = 20 deg as printed and the flagged
phi = 6.3 deg reading (half of Sepang's, like every other Sarawak value).  A reading whose value
equals another's (phi does not enter it) is dropped.  The verdict is the best of the readings
(:func:`best_reading`); the others are shown beside it, and the page also gives the verdict
counts with one reading held fixed for every claim, so nothing is tuned per claim.

**Verdict classes** (:func:`classify`): ``reproduced`` (our model computes the number from its
physics and it agrees: within :data:`TOL`, inside a range widened by :data:`TOL`, or on the
right side of a bound), ``consistent by construction`` (it agrees, but because of a set point,
a law constant, arithmetic of the paper's own inputs or a bound that holds trivially),
``trend only`` (the value does not agree, the shape does), ``not reproducible`` (with the
reason; also when the number rests on an input the papers do not give).

Writes ``docs/validation.md``, ``docs/validation/*.png`` and a JSON file with one entry per
claim.  ``--fast`` (CI): short co-simulations and no swap runs; it does not write the page
unless ``--doc`` is given.
"""
from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ...components import plenum as plm
from ...components import terrain as ter
from ...components.controller import ControllerParams
from ...components.electrical import ElectricalParams
from ...components.plenum import PlenumParams, QuasiStaticPlenum
from ...components.propeller import PropellerParams, shaft_power
from ...components.terrain import Terrain, TerrainParams
from ..vehicle.scenario import plain_system

__all__ = ["TERRAINS", "LAW_NAMES", "CLASSES", "validate", "run_fmu_series", "slip_sweep", "delta_sweep",
           "cushion_table", "render_claims_table", "cmd_validate", "swap_study", "steady_run",
           "classify", "agrees", "best_reading", "make_claim", "verdict_counts", "fixed_reading_counts",
           "te_optimal_slip", "ground_nominal_pressure"]

DOC = "docs/validation.md"
FIG_DIR = "docs/validation"
COMMAND = "heactv validate --out docs/validation --json docs/validation/validation.json"

LAW_NAMES = {0: "peak-type", 1: "Janosi-Hanamoto"}
#: no traction law / no parameter set enters the value
ANY = "-"


def _soil(base: ter.SoilParams, **changes) -> ter.SoilParams:
    return dataclasses.replace(base, **changes)


#: P1's terrain (terrain.P1_SOIL): P1 Table 1 k_p, m_m (P1's own values); P1 gives no shear data and
#: studies Sarawak (bearing capacity 7.7 kPa, P1 text), so c, phi, K_w are Sarawak's (P2 Table 1)
P1_SARAWAK = ter.P1_SOIL
PHI_6_3 = ter.SARAWAK_PHI_6_3.phi
#: the parameter sets (one per terrain reading, never tuned per claim)
TERRAINS: dict[str, ter.SoilParams] = {
    "sarawak": ter.SARAWAK,
    "sarawak_phi6.3": ter.SARAWAK_PHI_6_3,
    "p1_sarawak": P1_SARAWAK,
    "p1_sarawak_phi6.3": _soil(P1_SARAWAK, phi=PHI_6_3),
    "sepang": ter.SEPANG,
}
TERRAIN_SOURCE = {
    "sarawak": "P2 Table 1 Sarawak, phi 20 deg as printed; bearing 7.7 kPa (P1 text); the default system's terrain",
    "sarawak_phi6.3": "as `sarawak` with phi = 6.3 deg (half of Sepang's, like every other Sarawak value): flagged reading",
    "p1_sarawak": "P1 Table 1 k_p, m_m; c, phi, K_w of Sarawak (P1 studies Sarawak and gives no shear data)",
    "p1_sarawak_phi6.3": "as `p1_sarawak` with phi = 6.3 deg: flagged reading",
    "sepang": "P2 Table 1 Sepang (moderate peat), bearing 12 kPa: only for P2's claim on moderate peat",
}
#: the sets of each paper's terrain: phi as printed first (the default reading)
P1_SETS = ("p1_sarawak", "p1_sarawak_phi6.3")
P2_SETS = ("sarawak", "sarawak_phi6.3")
PHI63_SETS = {"sarawak_phi6.3", "p1_sarawak_phi6.3"}
#: the co-simulation readings (law, set); the first is the default system
COSIM_READINGS = ((0, "sarawak"), (1, "sarawak"), (0, "sarawak_phi6.3"), (1, "sarawak_phi6.3"))

W_LOADED, W_DRY = 3433.5, 2450.0    # N (P1 Table 1; P2 text)
V_T = 10.0 / 3.6                     # m/s, theoretical speed (P1 Table 1)
DELTA_P1 = 0.2                       # P1's optimum load distribution, the operating point of Figs. 7-8
Z_LIMIT = 0.07                       # m, sinkage limit (P1/P2 text)
A_TRACKS, A_CUSHION = 0.508, 0.544   # m2, track and cushion contact areas (P1 Table 1, P2 text)
TOL = 0.10                           # "reproduced": within 10 % (a range: widened by 10 % each side)
BOUND_TOL = 0.0                      # a bound ("below 7 kPa") must hold strictly: no tolerance
CLASSES = ("reproduced", "consistent by construction", "trend only", "not reproducible")
RANK = {"reproduced": 3, "consistent by construction": 2, "trend only": 1, "not reproducible": 0}


def reading_key(law: int | None, set_: str | None) -> str:
    return f"{LAW_NAMES[law] if law is not None else ANY} / {set_ or ANY}"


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


def _fields(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def terrain_options(law: int) -> dict[str, Any]:
    """Terrain parameters of the quasi-static sweeps: memoryless Eq. 5 under ``law``, and the
    cushion drag of P1 Eq. 8 as printed (on the whole cushion force; ``drag_law = 1`` where the
    terrain offers the plate-contact drag of P2 Eq. 9), since the sweeps evaluate P1's model."""
    opts: dict[str, Any] = {"shear_transient": False, "traction_law": law}
    if "drag_law" in _fields(TerrainParams):
        opts["drag_law"] = 1
    return opts


def _terrain_rows(columns: Mapping[str, np.ndarray], n: int) -> tuple[list[str], np.ndarray]:
    """The terrain's inputs in declaration order: the given columns, every other input at its
    start value (e.g. a plate clearance that keeps the plate off the ground)."""
    names = [s.name for s in Terrain.inputs]
    rows = np.column_stack([np.asarray(columns[s.name], float) if s.name in columns else np.full(n, s.start)
                            for s in Terrain.inputs])
    return names, rows


def _terrain_fmu_and_component(columns: Mapping[str, np.ndarray], n: int, soil: ter.SoilParams, law: int = 0,
                               build_dir=None):
    """Terrain FMU (memoryless Eq. 5) and component outputs on the input rows."""
    opts = terrain_options(law)
    params = {**soil_parameters(soil), **opts}
    names_in, rows = _terrain_rows(columns, n)
    names = [s.name for s in Terrain.outputs]
    times = 0.01 * np.arange(n)
    y_fmu = run_fmu_series(fmu_path("terrain", build_dir), params, names_in, names, times, rows)
    comp = Terrain(TerrainParams(soil=soil, **opts))
    x0 = comp.initial_state()
    y_cmp = np.array([comp.outputs_of(0.0, x0, r) for r in rows])
    return {n_: y_fmu[:, i] for i, n_ in enumerate(names)}, {n_: y_cmp[:, i] for i, n_ in enumerate(names)}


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
            "L": float(ter.contact_length(z, tp.L_YZ, tp.theta, tp.R_rs)),
            "cap": A_t * soil.c + W_t * math.tan(math.radians(soil.phi))}


def slip_sweep(soil: ter.SoilParams = P1_SARAWAK, delta: float = DELTA_P1, n: int = 401,
               i_max: float = 0.3, law: int = 0, build_dir=None) -> dict[str, Any]:
    """TE and TC against slip from the terrain FMU at the quasi-static operating point.

    TC(i) = F(i) / (A_t c + W_t tan phi) (the one definition, see the page); the TC of a claim
    that names no slip is the largest over slip: an interior maximum (peak-type law) or, where
    TC rises monotonically (Janosi-Hanamoto), its limit for i -> infinity.
    """
    op = operating_point(delta, soil)
    slip = np.linspace(0.0, i_max, n)
    cols = {"x": np.zeros(n), "z": np.full(n, op["z"]), "z_dot": np.zeros(n), "slip": slip,
            "v": V_T * (1.0 - slip), "F_cushion": np.full(n, op["W_c"]), "v_track": np.full(n, V_T)}
    y, yc = _terrain_fmu_and_component(cols, n, soil, law, build_dir)
    F, R, cap = y["F_traction"], y["R_motion"], y["shear_cap"]
    with np.errstate(divide="ignore", invalid="ignore"):
        te = np.where(F > R, (F - R) / F * (1.0 - slip), 0.0)   # TE = (F - R)/F (1 - i), 0 for F <= R
        tc = np.where(cap > 0, F / cap, 0.0)                    # mobilised fraction: our TC
    tc_w = F / W_LOADED
    k_te, k_tc = int(np.argmax(te)), int(np.argmax(tc))
    tc_interior = 0 < k_tc < n - 1
    # the limit of TC for i -> infinity: the bracket far out (0 for the peak-type law)
    tc_limit = float(ter.traction_bracket(1e9, law))
    i_star = ter.PEAK_BRACKET_ARGMAX * soil.K_w / op["L"] if law == 0 else math.nan
    return {"law": law, "op": op, "slip": slip, "F": F, "R": R, "cap": cap, "te": te, "tc": tc, "tc_w": tc_w,
            "te_peak": float(te[k_te]), "te_peak_slip": float(slip[k_te]),
            "te_interior": bool(0 < k_te < n - 1),
            "tc_peak": float(tc[k_tc]) if tc_interior else max(float(tc[k_tc]), tc_limit),
            "tc_peak_slip": float(slip[k_tc]) if tc_interior else math.nan, "tc_interior": tc_interior,
            "tc_at_4_5": float(np.interp(0.045, slip, tc)), "tc_at_8_5": float(np.interp(0.085, slip, tc)),
            "te_at_8_5": float(np.interp(0.085, slip, te)), "tc_w_peak": float(np.max(tc_w)),
            "i_star_closed_form": i_star, "fmu_vs_component": _maxdiff(y, yc),
            "fmu": y, "component": yc}


# ----------------------------------------------------------------------------------------
# P1 Figs. 9-11: load distribution, P1 Eqs. 12-14
# ----------------------------------------------------------------------------------------
def cushion_air_power(p: float, pp: PlenumParams) -> tuple[float, float]:
    """P_c = p Q with Q the skirt leakage at the sealing clearance h_c (P1 Eqs. 11-12)."""
    Q = plm.leakage_flow(p, pp.h_c, pp)
    return p * Q, Q


def te_optimal_slip(op: Mapping[str, float], soil: ter.SoilParams, law: int, n: int = 3001,
                    i_max: float = 0.3) -> float:
    """The slip of maximum tractive efficiency at an operating point (P1 IV.B: "the actual
    slippage needs to be controlled at this theoretical value"), from the component functions
    (P1 Eqs. 5-9, the same as the terrain FMU); the traction maximum where TE is 0 everywhere."""
    tp = TerrainParams(soil=soil)
    slip = np.linspace(0.0, i_max, n)[1:]
    F = op["cap"] * np.asarray(ter.traction_bracket(slip * op["L"] / soil.K_w, law))
    R = (float(ter.compaction_resistance(op["z"], tp.B, soil.k_p, soil.m_m, tp.D_h))
         + ter.internal_resistance(op["W_t"], V_T * (1.0 - slip)) + float(ter.cushion_drag(op["W_c"], soil.phi)))
    te = np.where(F > R, (F - R) / np.where(F > 0, F, 1.0) * (1.0 - slip), 0.0)
    return float(slip[int(np.argmax(te))] if te.max() > 0 else slip[int(np.argmax(F))])


def delta_sweep(soil: ter.SoilParams = P1_SARAWAK, W: float = W_LOADED, n: int = 81,
                delta_max: float = 0.8, law: int = 0, build_dir=None) -> dict[str, Any]:
    """Tractive effort, resistance, power against the load distribution ratio.

    For each delta the tracks carry (1 - delta) W at their static sinkage; the slip is the
    TE-optimal slip of ``law`` there (:func:`te_optimal_slip`).  The terrain FMU gives F and R,
    the resistance at the theoretical speed v_t (P1 Eq. 7, P_d = R_t v_t), so R and P do not
    depend on the law; the power is P1 Eq. 12-13 with eta = 1: P = p'_o Q + R_t v_t,
    p'_o = delta W / A_C.
    """
    pp = PlenumParams()
    deltas = np.linspace(0.0, delta_max, n)
    ops = [operating_point(d, soil, W) for d in deltas]
    slip = np.array([te_optimal_slip(o, soil, law) for o in ops])
    cols = {"x": np.zeros(n), "z": np.array([o["z"] for o in ops]), "z_dot": np.zeros(n), "slip": slip,
            "v": np.full(n, V_T), "F_cushion": np.array([o["W_c"] for o in ops]), "v_track": np.full(n, V_T)}
    y, yc = _terrain_fmu_and_component(cols, n, soil, law, build_dir)
    F, R, R_drag = y["F_traction"], y["R_motion"], y["R_drag"]
    p_c = deltas * W / pp.A_C
    PQ = np.array([cushion_air_power(p, pp) for p in p_c])
    P_c, Q = PQ[:, 0], PQ[:, 1]
    P_d = R * V_T
    P = P_c + P_d
    dP = np.gradient(P, deltas)
    z = cols["z"]
    p_track = np.array([o["p_track"] for o in ops])
    feasible = (z <= Z_LIMIT) & (p_track <= soil.bearing_capacity)
    interior = bool(np.any((dP[:-1] < 0) & (dP[1:] > 0)))
    k_min = int(np.argmin(P))
    k_con = int(np.argmin(np.where(feasible, P, np.inf))) if feasible.any() else None
    return {"law": law, "delta": deltas, "F": F, "F_plus_drag": F + R_drag, "R": R, "R_drag": R_drag,
            "cap": y["shear_cap"], "P": P, "P_c": P_c, "P_d": P_d, "Q": Q, "dPdd": dP, "z": z,
            "p_track": p_track, "slip": slip, "feasible": feasible, "interior_optimum": interior,
            "dPdd_at_0": float(dP[0]), "delta_opt": float(deltas[k_min]), "P_opt": float(P[k_min]),
            "delta_con": float(deltas[k_con]) if k_con is not None else math.nan,
            "P_con": float(P[k_con]) if k_con is not None else math.nan,
            "fmu_vs_component": _maxdiff(y, yc)}


def fan_power_to_hold(z: float, k_p: float, m_m: float, W: float = W_LOADED) -> dict[str, float]:
    """What holding the track sinkage ``z`` on a soil ``k_p, m_m`` with the cushion air alone asks of
    the fan (quasi-static, the component defaults otherwise).

    The tracks carry ``F_t = A_t(z) p(z)`` (P1 Eqs. 5-6); the air carries the rest at
    ``p = (W - F_t) / A_C``; the plate springs compress by ``s = (W - F_t) / (4 k_s)``; the ground
    under the cushion sinks by ``z_g(p)`` (terrain.cushion_ground_sinkage), so the skirt leaks
    through the gap ``g = H0 - z + s + z_g`` (plenum.leak_gap, leakage_flow: P1 Eq. 11); the fan
    must deliver that flow at that pressure: air power ``p Q``, electrical ``p Q / (eta_fan
    eta_motor)``.  ``gap_m < 0`` means the plate rests on the soil (the air cannot hold ``z``).
    """
    from ...components.vehicle import VehicleParams
    tp, pp, vp = TerrainParams(), PlenumParams(), VehicleParams()
    H0 = float(plain_system().components["vehicle"].parameters.get("H0", vp.H0))
    F_t = float(ter.track_area(z, tp.B, tp.L_YZ, tp.theta, tp.R_rs)) * float(ter.pressure(z, k_p, m_m, tp.D_h))
    load = max(W - F_t, 0.0)
    p = load / pp.A_C
    s = load / (4.0 * vp.k_s)
    z_g = float(ter.cushion_ground_sinkage(p, k_p, m_m, tp.D_hc))
    gap = H0 - z + s + z_g
    Q = plm.leakage_flow(p, plm.leak_gap(gap, pp), pp)
    q_fan_max = plm.fan_flow(p, pp.omega_max, pp)
    return {"p_Pa": p, "gap_m": gap, "z_ground_m": z_g, "Q_m3s": Q, "P_air_W": p * Q,
            "P_electric_W": p * Q / (pp.eta_fan * pp.eta_motor), "Q_fan_max_m3s": q_fan_max}


def ground_nominal_pressure(z: float, soil: ter.SoilParams) -> float:
    """P2's ground nominal pressure (GNP) at sinkage z: P = k_p z + 4 m_m z^2 / D_h with
    D_h = D_ht + D_hc (P2 text under Fig. 8: track and cushion hydraulic diameters)."""
    tp = TerrainParams(soil=soil)
    D_ht = ter.hydraulic_diameter(tp.B, tp.L_YZ)
    pp = PlenumParams()
    D_hc = ter.hydraulic_diameter(pp.B_C, pp.L_C_len)
    return float(ter.pressure(z, soil.k_p, soil.m_m, D_ht + D_hc))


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
    # the plate on the ground (gap 0), every other input at its start value (rigid ground)
    given = {"fan_speed_cmd": omega, "plate_gap": 0.0, "plate_gap_rate": 0.0}
    inputs = [sig.name for sig in QuasiStaticPlenum.inputs]
    rows = np.column_stack([np.full(n, given.get(sig.name, sig.start)) for sig in QuasiStaticPlenum.inputs])
    y = run_fmu_series(fmu_path("plenum_qs", build_dir), {"omega_fan0": omega}, inputs, names, times, rows)[-1]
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
#: the steady co-simulation cases: (W, speed km/h, propeller on)
COSIM_CASES = {"2.45@10": (W_DRY, 10, True), "2.45@15": (W_DRY, 15, True),
               "3.43@10": (W_LOADED, 10, True), "3.43@15": (W_LOADED, 15, True),
               "2.45@10 no prop": (W_DRY, 10, False), "3.43@10 no prop": (W_LOADED, 10, False)}


def apply_reading(s, law: int, soil: ter.SoilParams) -> None:
    """Set a traction law and a soil on a system: the terrain's base soil and its patches'
    shear data, and the controller's copies of the shear data (c, phi, K_w: its traction cap,
    slip reference and cushion-drag estimate) where it has them."""
    s.set("terrain.traction_law", law)
    for k, v in soil_parameters(soil).items():
        s.set(f"terrain.{k}", v)
    for patch in ("patch1", "patch2", "patch3"):
        for k in ("c", "phi", "K_w"):
            s.set(f"terrain.{patch}.{k}", getattr(soil, k))
    ctl = _fields(ControllerParams)
    for k in ("c", "phi", "K_w"):
        if k in ctl and "controller" in s.components:
            s.set(f"controller.{k}", getattr(soil, k))


def steady_run(W: float, v_kmh: float, *, fast: bool, build_dir=None, system=None, law: int = 0,
               soil: ter.SoilParams | None = None, propeller: bool = True) -> dict[str, float]:
    """Mean values on firm ground after the speed ramp (plain default system, its own
    experiment: algorithm and step), under ``law`` on ``soil`` (default: the system's)."""
    from ..engine.run import RunOptions, run
    s = (system or plain_system(build_dir)).copy()
    s.set("vehicle.W", W)
    if "W" in _fields(ControllerParams):
        s.set("controller.W", W)                      # the controller's copy of the weight follows
    s.set("controller.v_target", v_kmh / 3.6)
    s.set("vehicle.z0", ter.static_track_sinkage(W))  # as the default: tracks alone at rest
    s.set("terrain.patch1.enabled", False)            # steady values on firm ground
    if soil is not None or law != 0:
        apply_reading(s, law, soil or ter.SARAWAK)
    if not propeller:
        s.set("controller.prop_enable", False)
    # CI (--fast): a steeper speed ramp so the steady window comes sooner
    ramp = 2.0 if fast else 0.5  # controller.ramp_rate [m/s2] (0.5 = the default)
    s.set("controller.ramp_rate", ramp)
    t_steady = v_kmh / 3.6 / ramp + 1.0
    stop = math.ceil(t_steady) + (1.0 if fast else 6.0)
    experiment = s.experiment.replace(stop_time=stop)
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
    mean["algorithm"] = experiment.algorithm
    mean["step_s"] = experiment.step
    ep = ElectricalParams()
    E_pack = ep.capacity_C * 0.5 * (ep.v_oc_empty + ep.v_oc_full)      # J, SOC 1 -> 0
    mean["E_pack_Wh"] = E_pack / 3600.0
    mean["range_km"] = E_pack / mean["P_ocv"] * mean["vehicle.v"] / 1000.0
    mean["range_km_to_engine_on"] = mean["range_km"] * (1.0 - ep.soc_engine_on)
    return mean


def steady_runs(fast: bool, build_dir=None, system=None, log=print) -> dict[str, dict[str, dict[str, float]]]:
    """Every steady case (:data:`COSIM_CASES`) under every co-simulation reading:
    ``{reading_key: {case: means}}``."""
    system = system or plain_system(build_dir)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for law, set_ in COSIM_READINGS:
        key = reading_key(law, set_)
        log(f"validate: co-simulations, {key}")
        out[key] = {case: steady_run(W, v, fast=fast, build_dir=build_dir, system=system, law=law,
                                     soil=TERRAINS[set_], propeller=prop)
                    for case, (W, v, prop) in COSIM_CASES.items()}
    return out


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
    """The baseline and every swap variant; a variant whose run fails is reported with its
    error (``status: failed: ...``) instead of ending the validation."""
    from ..engine.errors import SimulationError
    base_sys = plain_system(build_dir)
    out = {"baseline": _run_summary(base_sys, stop_time)}
    for label, fn in swap_variants(build_dir).items():
        s = base_sys.copy()
        fn(s)
        try:
            out[label] = _run_summary(s, stop_time)
        except SimulationError as e:
            out[label] = {"status": f"failed: {e}"}
    return out


# ----------------------------------------------------------------------------------------
# verdicts
# ----------------------------------------------------------------------------------------
def _finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def agrees(paper, ours: float, kind: str = "value", tol: float = TOL, bound_tol: float = BOUND_TOL) -> bool:
    """Does our value agree with the paper's?

    ``value``: within ``tol`` of the paper's value (relative); ``range``: ``paper = (lo, hi)``
    and lo (1 - tol) <= ours <= hi (1 + tol); ``upper``: the paper says "below paper",
    ours < paper (1 + bound_tol); ``lower``: "above paper", ours > paper (1 - bound_tol);
    ``trend``: never (only the shape is compared, :func:`classify`).
    """
    if not _finite(ours):
        return False
    if kind == "value":
        return abs(ours - paper) <= tol * abs(paper)
    if kind == "range":
        lo, hi = paper
        return lo * (1.0 - tol) <= ours <= hi * (1.0 + tol)
    if kind == "upper":
        return ours < paper * (1.0 + bound_tol)
    if kind == "lower":
        return ours > paper * (1.0 - bound_tol)
    if kind == "trend":
        return False
    raise ValueError(f"unknown claim kind {kind!r}")


def classify(paper, ours: float, kind: str = "value", *, construction: str | None = None,
             trend_ok: bool | None = None, missing: str | None = None, tol: float = TOL) -> str:
    """The verdict class of one reading.

    ``missing`` (an input the papers do not give decides the number) -> not reproducible;
    agreement -> ``consistent by construction`` when ``construction`` names why the number
    agrees by itself (set point, law constant, arithmetic, trivial bound), else ``reproduced``;
    no agreement -> ``trend only`` if ``trend_ok``, else ``not reproducible``.
    """
    if missing:
        return "not reproducible"
    if agrees(paper, ours, kind, tol):
        return "consistent by construction" if construction else "reproduced"
    return "trend only" if trend_ok else "not reproducible"


def _error(paper, ours: float, kind: str) -> float:
    """Relative distance to agreement (0 when a range holds it or a bound holds)."""
    if not _finite(ours):
        return math.inf
    if kind == "range":
        lo, hi = paper
        ref = lo if ours < lo else hi if ours > hi else None
        return 0.0 if ref is None else abs(ours - ref) / abs(ref)
    if kind in ("upper", "lower") and agrees(paper, ours, kind):
        return 0.0
    return abs(ours - paper) / max(abs(paper), 1e-300)


def best_reading(paper, kind: str, readings: Sequence[Mapping[str, Any]]) -> int:
    """Index of the best reading: the strongest class, then phi as printed over the flagged
    6.3 deg reading, then the closest value, then the first (the default: peak-type law)."""
    return max(range(len(readings)), key=lambda k: (RANK[readings[k]["verdict"]],
                                                    readings[k]["set"] not in PHI63_SETS,
                                                    -_error(paper, readings[k]["value"], kind), -k))


def reading(value: float, law: int | None = None, set_: str | None = None, *, construction: str | None = None,
            trend_ok: bool | None = None, missing: str | None = None, note: str = "") -> dict[str, Any]:
    return {"law": LAW_NAMES[law] if law is not None else ANY, "set": set_ or ANY,
            "value": float(value) if value is not None else math.nan, "construction": construction,
            "trend_ok": trend_ok, "missing": missing, "note": note}


def _dedupe(readings: list[dict]) -> list[dict]:
    """Drop a reading whose value equals an earlier one's with the same law (phi does not enter it)."""
    out: list[dict] = []
    for r in readings:
        same = [o for o in out if o["law"] == r["law"] and (
                (not _finite(o["value"]) and not _finite(r["value"]))
                or (_finite(o["value"]) and _finite(r["value"])
                    and abs(o["value"] - r["value"]) <= 1e-12 * max(1.0, abs(o["value"]))))]
        if not same:
            out.append(r)
    return out


def make_claim(id_: str, source: str, quantity: str, paper, unit: str, method: str,
               readings: Sequence[Mapping[str, Any]], kind: str = "value", reason: str = "",
               cosim: bool = False) -> dict[str, Any]:
    """One claims-table entry: every reading classified, the best one gives the verdict."""
    rs = _dedupe([dict(r) for r in readings])
    for r in rs:
        r["verdict"] = classify(paper, r["value"], kind, construction=r["construction"], trend_ok=r["trend_ok"],
                                missing=r["missing"])
    k = best_reading(paper, kind, rs)
    b = rs[k]
    why = [reason] if reason else []
    if b["construction"] and b["verdict"] == "consistent by construction":
        why.insert(0, f"by construction: {b['construction']}")
    elif b["construction"]:
        why.insert(0, f"would agree by construction ({b['construction']}), yet the value misses the claim")
    if b["missing"]:
        why.insert(0, f"input missing: {b['missing']}")
    if b["note"]:
        why.append(b["note"])
    return {"id": id_, "source": source, "quantity": quantity,
            "paper_value": list(paper) if kind == "range" else paper, "kind": kind, "unit": unit,
            "our_value": b["value"], "law": b["law"], "set": b["set"], "verdict": b["verdict"],
            "method": method, "reason": "; ".join(why),
            "readings": [{k_: r[k_] for k_ in ("law", "set", "value", "verdict")} for r in rs],
            "cosim": cosim}


def verdict_counts(entries) -> dict[str, int]:
    out = {c: 0 for c in CLASSES}
    for e in entries:
        out[e["verdict"]] += 1
    return out


def _matches(r: Mapping[str, Any], law: str, phi63: bool) -> bool:
    return r["law"] in (law, ANY) and (r["set"] in PHI63_SETS) == phi63


def fixed_reading_counts(entries) -> dict[str, dict[str, int]]:
    """The verdict counts with one reading (law, phi as printed or 6.3 deg) held for every
    claim: a claim without that reading keeps its reading of the same law with phi as printed,
    or its only reading."""
    out = {}
    for law in LAW_NAMES.values():
        for phi63 in (False, True):
            counts = {c: 0 for c in CLASSES}
            for e in entries:
                rs = e["readings"]
                pick = ([r for r in rs if _matches(r, law, phi63)] or [r for r in rs if _matches(r, law, False)]
                        or [r for r in rs if r["set"] not in PHI63_SETS] or rs)
                counts[pick[0]["verdict"]] += 1
            out[f"{law}, phi {'6.3 deg' if phi63 else 'as printed'}"] = counts
    return out


# ----------------------------------------------------------------------------------------
# the claims
# ----------------------------------------------------------------------------------------
def _pct(x: float) -> float:
    return 100.0 * x


def claims(sl: Mapping[str, dict], ds: Mapping[str, dict], ds_sar: dict, st: Mapping[str, Mapping[str, dict]],
           pr: dict) -> list[dict]:
    """The claims table (see :func:`make_claim`); ``sl``/``ds`` are keyed by :func:`reading_key`
    (P1 sets under both laws, and Sarawak for P2's TC), ``st`` by co-simulation reading and case."""
    C: list[dict] = []

    def add(*a, **kw):
        C.append(make_claim(*a, **kw))

    def qs(src: Mapping[str, dict], sets: Sequence[str], fn: Callable[[dict, int, str], dict | float],
           laws: Sequence[int] = (0, 1)) -> list[dict]:
        out = []
        for law in laws:
            for set_ in sets:
                v = fn(src[reading_key(law, set_)], law, set_)
                out.append(v if isinstance(v, dict) else reading(v, law, set_))
        return out

    def cs(case: str, fn: Callable[[dict], float], **kw) -> list[dict]:
        return [reading(fn(st[reading_key(law, set_)][case]), law, set_, **kw) for law, set_ in COSIM_READINGS]

    base = reading_key(*COSIM_READINGS[0])
    s10 = st[base]["3.43@10"]
    p1 = P1_SETS[0]
    sl_p1 = sl[reading_key(0, p1)]
    L_p1 = sl_p1["op"]["L"]

    # ---- P1 Figs. 7-8: slip (delta = 0.2, P1 terrain) ---------------------------------
    where = "terrain FMU (memoryless Eq. 5), delta 0.2, both laws on P1's Sarawak terrain"
    add("p1_te_peak", "P1 Fig. 7 / text / concl. (iii)", "peak tractive efficiency", 62.0, "%",
        f"max of TE(i) = (F-R)/F (1-i); {where}",
        qs(sl, P1_SETS, lambda d, law, s: reading(_pct(d["te_peak"]), law, s, trend_ok=d["te_interior"])),
        reason="TE = (F - R)/F (1 - i) with R = R_c + R_in + R_drag (P1 Eqs. 6-9): computed from the terrain")
    add("p1_te_peak_slip", "P1 Fig. 7 / text", "slip at peak TE", 8.5, "%", f"argmax of TE(i); {where}",
        qs(sl, P1_SETS, lambda d, law, s: _pct(d["te_peak_slip"])),
        reason="under the peak-type law TE peaks below the traction peak i* = 1.793 K_w / L "
        f"({_pct(sl_p1['i_star_closed_form']):.2f} % with K_w = {100 * P1_SARAWAK.K_w:g} cm); Janosi-Hanamoto "
        "has no traction peak, so TE peaks where the falling (1 - i) meets the rising F")
    tc_how = "TC(i) = F / (A_t c + W_t tan phi) (mobilised shear)"
    sl_jh = sl[reading_key(1, p1)]
    i_71 = float(np.interp(0.71, sl_jh["tc"], sl_jh["slip"]))   # TC rises monotonically under J-H
    add("p1_tc_peak", "P1 Fig. 8 / text", "peak traction coefficient", 87.0, "%",
        f"max over slip of {tc_how}; {where}",
        qs(sl, P1_SETS, lambda d, law, s: reading(
            _pct(d["tc_peak"]), law, s,
            construction=(f"law constant: the peak-type bracket's maximum {d['tc_peak']:.4f}, the same on any soil"
                          if d["tc_interior"] else
                          f"law limit: Janosi-Hanamoto TC rises monotonically to {d['tc_peak']:.3f} (no peak)"))),
        reason="TC does not depend on phi (it cancels in F / (A_t c + W_t tan phi))")
    add("p1_tc_peak_slip", "P1 Fig. 8 / text", "slip at peak TC", 4.5, "%",
        "argmax of TC(i): i* = 1.793 K_w / L (peak-type); none (Janosi-Hanamoto)",
        qs(sl, P1_SETS, lambda d, law, s: _pct(d["tc_peak_slip"])),
        reason=f"a peak at 4.5 % needs K_w = 0.045 L / 1.793 = {100 * 0.045 * L_p1 / ter.PEAK_BRACKET_ARGMAX:.2f} cm "
        f"(Sarawak {100 * P1_SARAWAK.K_w:g} cm, Sepang {100 * ter.SEPANG.K_w:g} cm); Janosi-Hanamoto has no peak")
    add("p1_tc_at_4_5", "P1 Fig. 8 / text", "TC at 4.5 % slip (the paper's peak)", 87.0, "%",
        f"{tc_how} at i = 4.5 %; {where}", qs(sl, P1_SETS, lambda d, law, s: _pct(d["tc_at_4_5"])),
        reason="TC at a named slip is i L / K_w through the law's bracket: soil (K_w) and contact length L(z)")
    add("p1_tc_at_8_5", "P1 text / abstract / concl. (iii)", "TC at 8.5 % slip", 71.0, "%",
        f"{tc_how} at i = 8.5 %; {where}", qs(sl, P1_SETS, lambda d, law, s: _pct(d["tc_at_8_5"])),
        reason=f"the paper's TC falls from 87 % (4.5 %) to 71 % (8.5 %): past a peak, as the peak-type law "
        f"does, but our peak-type peak is at {_pct(sl_p1['i_star_closed_form']):.1f} %; Janosi-Hanamoto "
        f"rises monotonically and reaches 71 % at {_pct(i_71):.1f} % slip")

    # ---- P1 Fig. 9: tractive effort against delta ----------------------------------------
    def at(d, delta, key="F_plus_drag"):
        return float(np.interp(delta, d["delta"], d[key]))

    ds_p1 = ds[reading_key(0, p1)]
    cap_msg = (f"the soil's shear capacity A_t c + W_t tan phi is {ds_p1['cap'][0] / 1e3:.2f} kN at delta = 0 "
               f"({ds[reading_key(0, P1_SETS[1])]['cap'][0] / 1e3:.2f} kN with phi 6.3 deg): no slip and no law "
               "gives more than the capacity (+ R_drag)")
    fig9 = "P1 Eq. 5 as printed, F + R_drag, at the TE-optimal slip of each law; P1's Sarawak terrain"
    add("p1_te_delta_0", "P1 Fig. 9 / text", "tractive effort at delta = 0 (paper: the largest)", 3.9, "kN",
        fig9, qs(ds, P1_SETS, lambda d, law, s: at(d, 0.0) / 1e3),
        reason=f"3.9 kN > W = 3.43 kN; {cap_msg}")
    add("p1_te_delta_02", "P1 Fig. 9 / text", "tractive effort at delta = 0.2", 2.5, "kN", fig9,
        qs(ds, P1_SETS, lambda d, law, s: at(d, DELTA_P1) / 1e3),
        reason=f"at delta = 0.2 the capacity is {at(ds_p1, DELTA_P1, 'cap') / 1e3:.2f} kN and R_drag "
        f"{at(ds_p1, DELTA_P1, 'R_drag') / 1e3:.2f} kN (phi 20 deg): 2.5 kN would need "
        f"tan phi = {(2500 - at(ds_p1, DELTA_P1, 'R_drag')) / (0.8 * W_LOADED):.2f} with c = 0")
    add("p1_te_delta_08", "P1 Fig. 9 / text", "tractive effort at delta = 0.8 (paper: the smallest)", 1.87, "kN",
        fig9 + " (delta range 0..0.8 assumed)", qs(ds, P1_SETS, lambda d, law, s: at(d, 0.8) / 1e3),
        reason=f"with + R_drag (P1 Eq. 5 as printed) the cushion drag 0.8 W tan phi = "
        f"{at(ds_p1, 0.8, 'R_drag') / 1e3:.2f} kN is most of our effort at delta = 0.8 (phi 20 deg)")
    add("p1_te_trend", "P1 Fig. 9", "gross traction falls with delta (ratio delta=0.8 / delta=0)", 1.87 / 3.9, "1",
        "F (Eq. 5 without +R_drag) at the TE-optimal slip",
        qs(ds, P1_SETS, lambda d, law, s: reading(float(d["F"][-1] / d["F"][0]), law, s,
                                                  trend_ok=bool(d["F"][-1] < d["F"][0]))), kind="trend",
        reason="only the trend is compared: the ratio depends on the assumed delta range")

    # ---- P1 Figs. 10-11: resistance, power, optimum (law-independent) --------------------
    def sets_only(fn, sets=P1_SETS, src=ds):
        return [fn(src[reading_key(0, s)], s) for s in sets]

    def rd(d, s, v, trend_ok=None):
        return reading(v, None, s, trend_ok=trend_ok)

    r_up = {s: bool(ds[reading_key(0, s)]["R"][-1] > ds[reading_key(0, s)]["R"][0]) for s in P1_SETS}
    p_up = {s: bool(ds[reading_key(0, s)]["P"][-1] > ds[reading_key(0, s)]["P"][0]) for s in P1_SETS}
    add("p1_R_min", "P1 Fig. 10 / text", "smallest motion resistance", 0.45, "kN",
        "R = R_c + R_in + R_drag (P1 Eqs. 6-9) at v_t, min over delta 0..0.8",
        sets_only(lambda d, s: rd(d, s, float(np.min(d["R"])) / 1e3, r_up[s])),
        reason="the resistance does not depend on the traction law; rises with delta (drag) as in Fig. 10")
    add("p1_R_max", "P1 Fig. 10 / text", "largest motion resistance", 1.32, "kN", "as above, max over delta",
        sets_only(lambda d, s: rd(d, s, float(np.max(d["R"])) / 1e3, r_up[s])),
        reason=f"R_drag = delta W tan phi: 1.32 kN at delta 0.8 would need tan phi ~ "
        f"{(1320 - float(ds_p1['R'][-1] - ds_p1['R_drag'][-1])) / (0.8 * W_LOADED):.2f}")
    add("p1_P_min", "P1 Fig. 11 / text", "smallest total power", 1.25, "kW",
        "P1 Eqs. 11-13: p Q + R v_t, h_c 3 mm, D_c 0.6, eta 1",
        sets_only(lambda d, s: rd(d, s, float(np.min(d["P"])) / 1e3, p_up[s])),
        reason="cushion air power depends on the assumed skirt clearance (not in the papers)")
    add("p1_P_max", "P1 Fig. 11 / text", "largest total power", 8.3, "kW", "as above",
        sets_only(lambda d, s: rd(d, s, float(np.max(d["P"])) / 1e3, p_up[s])),
        reason="increasing with delta as in Fig. 11")
    opt_reason = ("P1 Eq. 14 has no interior zero: dP/d delta > 0 at delta = 0 "
                  f"({ds_p1['dPdd_at_0']:.0f} W per unit delta), so the unconstrained optimum is delta = 0; "
                  "constrained (z <= 70 mm, p_track <= bearing capacity) optimum: "
                  f"delta = {ds_p1['delta_con']:.2f} on P1's terrain (the tracks alone sink "
                  f"{1e3 * ds_p1['z'][0]:.1f} mm there), {ds_sar['delta_con']:.2f} on Sarawak"
                  ) if not ds_p1["interior_optimum"] else "interior optimum of Eq. 14"
    add("p1_delta_opt", "P1 Fig. 11 / text, Eq. 14", "optimum load distribution ratio", 0.2, "1",
        "argmin P subject to z <= 70 mm, p_track <= bearing (P1's terrain)",
        sets_only(lambda d, s: rd(d, s, d["delta_con"])), reason=opt_reason)
    add("p1_P_opt", "P1 Fig. 11 / text", "power at the optimum", 3.5, "kW", "P at the constrained optimum",
        sets_only(lambda d, s: rd(d, s, d["P_con"] / 1e3)),
        reason="the paper's 3.5 kW exceeds the 3.4 kW battery supply P2 states; our power is the "
        "quasi-static P1 Eq. 12 with eta = 1")
    add("p1_delta_sarawak", "P1 abstract", "share of the weight on the cushion (Sarawak)", 25.0, "%",
        "smallest delta with static track sinkage <= 70 mm (quasi-static)",
        [reading(_pct(ds_sar["delta_con"]), None, "sarawak"), reading(_pct(ds_p1["delta_con"]), None, p1)],
        reason=f"the co-simulation's steady load ratio is {_pct(s10['vehicle.load_ratio']):.1f} %, but that is "
        "the fan controller's sinkage set point at work, not a prediction")
    zref = ControllerParams().z_ref if "z_ref" in _fields(ControllerParams) else None
    add("p1_sinkage_70", "P1 concl. (ii), P2 concl. 4(iv)", "largest sinkage with cushion below 70 mm (3.43 kN)",
        70.0, "mm", "co-simulation, max over the steady window (firm ground)",
        cs("3.43@10", lambda m: 1e3 * m["max_z"],
           construction=(f"set point: the fan controller holds the sinkage at z_ref = {1e3 * zref:g} mm"
                         if zref is not None and zref <= Z_LIMIT else None)),
        kind="upper", cosim=True,
        reason=f"the start from the tracks-alone static sinkage ({1e3 * s10['max_z_run']:.1f} mm) before the "
        "cushion inflates is excluded")
    tp = TerrainParams()
    z_nc = ter.static_track_sinkage(W_LOADED)
    p_nc = W_LOADED / float(ter.track_area(z_nc, tp.B, tp.L_YZ, tp.theta, tp.R_rs))
    add("p1_gcp_7", "P1 abstract, concl. (ii)", "track ground pressure with cushion below 7 kPa", 7.0, "kPa",
        "co-simulation, F_support / A_t",
        cs("3.43@10", lambda m: m["terrain.F_support"] / m["terrain.A_t"] / 1e3,
           construction=(f"trivial bound: without any cushion the tracks already press {p_nc / 1e3:.2f} kPa "
                         f"(W / A_t(z), Sarawak), and W / 0.508 m2 = {W_LOADED / A_TRACKS / 1e3:.2f} kPa"
                         if p_nc < 7000.0 else None)),
        kind="upper", cosim=True)

    # ---- P2 Fig. 8: ground pressures -------------------------------------------------------
    for W, paper, key in ((W_DRY, 2.33, "2.45"), (W_LOADED, 3.26, "3.43")):
        add(f"p2_vgp_{key}", "P2 Fig. 8 / text", f"vehicle ground pressure with cushion, {key} kN", paper, "kPa",
            "W / (A_t + A_C), 0.508 + 0.544 m2",
            [reading(ter.vehicle_ground_pressure(W) / 1e3,
                     construction="arithmetic of the paper's inputs (W over the papers' 1.052 m2)")])
    sar = ter.SARAWAK
    gnp = ground_nominal_pressure(Z_LIMIT, sar)
    gnp_how = f"GNP = k_p z + 4 m_m z^2 / (D_ht + D_hc) at z = 70 mm, Sarawak (P2 text, Fig. 8) = {gnp / 1e3:.2f} kPa"
    add("p2_gnp_below_5", "P2 Fig. 8 / text", "ground nominal pressure below 5 kPa", 5.0, "kPa", gnp_how,
        [reading(gnp / 1e3, None, "sarawak")], kind="upper",
        reason=f"with the track D_h alone it is {float(ter.pressure(Z_LIMIT, sar.k_p, sar.m_m, tp.D_h)) / 1e3:.2f} kPa")
    for W, key in ((W_DRY, "2.45"), (W_LOADED, "3.43")):
        vgp = W / A_TRACKS
        add(f"p2_vgp_no_cushion_{key}", "P2 Fig. 8 / text", f"VGP without cushion above the GNP, {key} kN "
            f"(VGP = {vgp / 1e3:.2f} kPa)", 1.0, "1", f"VGP / GNP, VGP = W / 0.508 m2; {gnp_how}",
            [reading(vgp / gnp, None, "sarawak"),
             reading(vgp / 5000.0, None, "GNP read as the 5 kPa bearing capacity")], kind="lower",
            reason="P2 defines the GNP by the pressure-sinkage law (Sarawak, Table 1), and says it is below "
            "the 5 kPa bearing capacity")
    add("p2_vgp_cushion_below_gnp", "P2 Fig. 8 / text", "VGP with cushion below the GNP (3.43 kN, the larger)", 1.0,
        "1", f"W / 1.052 m2 over the GNP; {gnp_how}",
        [reading(ter.vehicle_ground_pressure(W_LOADED) / gnp, None, "sarawak")], kind="upper")
    add("p2_tracks_12kpa", "P2 text (moderate peat)", "0.508 m2 tracks: ground pressure below 12 kPa (3.43 kN)",
        12.0, "kPa", "W / 0.508 m2", [reading(W_LOADED / A_TRACKS / 1e3, None, "sepang",
                                               construction="arithmetic of the paper's inputs (trivial bound)")],
        kind="upper")
    sep = ter.SEPANG
    z_sep = ter.static_track_sinkage(W_LOADED, k_p=sep.k_p, m_m=sep.m_m)
    add("p2_tracks_sepang_sinkage", "P2 text (moderate peat)", "0.508 m2 tracks carry 3.43 kN on moderate peat "
        "without the cushion (sinkage below 70 mm)", 70.0, "mm", "static track sinkage A_t(z) p(z) = W (Sepang)",
        [reading(1e3 * z_sep, None, "sepang")], kind="upper")
    add("p2_sinkage_no_cushion", "P2 concl. 4(iv)", "sinkage without cushion (3.43 kN) above 70 mm", 70.0, "mm",
        "static track sinkage A_t(z) p(z) = W (Sarawak)", [reading(1e3 * z_nc, None, "sarawak")], kind="lower")
    add("p2_need_1.4", "P2 concl. 2(i), Eqs. 12-13", "force the vehicle must develop", 1.4, "kN",
        "W tan phi + R_in (10 km/h): P2 Eqs. 12-13 read as friction + R_in",
        [reading((W_LOADED * math.tan(math.radians(TERRAINS[s].phi)) + float(ter.internal_resistance(W_LOADED, V_T)))
                 / 1e3, None, s) for s in P2_SETS])
    sl_sar = sl[reading_key(0, "sarawak")]
    add("p2_tc_77_85", "P2 concl. 4(iii)", "traction coefficient in the range 77-85 %", (77.0, 85.0), "%",
        f"max over slip of {tc_how} (the one definition; P2 names no slip), Sarawak, delta 0.2",
        qs(sl, P2_SETS, lambda d, law, s: reading(
            _pct(d["tc_peak"]), law, s,
            construction=(f"law constant: the peak-type bracket's maximum {d['tc_peak']:.4f}" if d["tc_interior"]
                          else f"law limit: Janosi-Hanamoto TC rises monotonically to {d['tc_peak']:.3f}"))),
        kind="range", reason=f"at the co-simulation's steady operating slip the tracks mobilise only "
        f"{_pct(s10['mobilised']):.1f} % of the capacity (3.43 kN, 10 km/h); the peak-type maximum "
        f"({_pct(sl_sar['tc_peak']):.1f} %) is the same on every soil")

    # ---- P2 Figs. 6-7, 9: forces and powers (co-simulation) -------------------------------
    cosim_how = "co-simulation, steady 10 km/h, firm ground, 3.43 kN"
    add("p2_track_force", "P2 Fig. 6 / text", "tractive effort of the tracks (3.43 kN)", 0.49, "kN", cosim_how,
        cs("3.43@10", lambda m: m["terrain.F_traction"] / 1e3), cosim=True,
        reason="in steady motion the tracks carry the resistance minus the propeller thrust (M a = F + T - R)")
    add("p2_prop_thrust", "P2 Fig. 6 / text", "propeller thrust (3.43 kN)", 0.54, "kN",
        cosim_how, cs("3.43@10", lambda m: m["propeller.thrust"] / 1e3), cosim=True,
        reason=f"the thrust is what the controller commands in steady driving ({s10['propeller.thrust']:.0f} N "
        f"against a resistance of {s10['terrain.R_motion']:.0f} N, of it {s10['terrain.R_drag']:.0f} N cushion drag)")
    add("p2_motor_power", "P2 Fig. 7 / text", "electric power per track motor", 0.90, "kW",
        cosim_how + ", P_track_electric / 2", cs("3.43@10", lambda m: m["electrical.P_track_electric"] / 2e3),
        cosim=True, reason=f"follows our smaller track force: F v / P = "
        f"{100 * s10['terrain.F_traction'] * s10['vehicle.v'] / s10['electrical.P_track_electric']:.0f} % drive "
        f"efficiency vs the paper's 490 N x 2.78 m/s / 1.8 kW = {100 * 490 * V_T / 1800:.0f} %")
    add("p2_prop_power", "P2 Fig. 7 / text", "propeller power for 0.54 kN", 1.80, "kW",
        "momentum theory, D 1.1 m, FM 0.72, V = 2.78 m/s", [reading(pr["P_540"] / 1e3)],
        reason=f"momentum theory needs {pr['P_540'] / 1e3:.1f} kW for 540 N; 1.8 kW buys "
        f"{pr['T_1800']:.0f} N (D = 1.1 m); 0.54 kN at 1.8 kW would need D = {pr['D_540_1800']:.1f} m")
    st245 = st[base]["2.45@10"]
    add("p2_prop_2.45", "P2 Fig. 9 / text", "propeller power, 2.45 kN vehicle", 1.28, "kW",
        "co-simulation, steady 10 km/h, 2.45 kN", cs("2.45@10", lambda m: m["propeller.P_electric"] / 1e3),
        cosim=True, reason=f"the lighter vehicle sinks {1e3 * st245['vehicle.z']:.1f} mm at steady speed "
        f"(tracks alone at rest: {1e3 * ter.static_track_sinkage(W_DRY):.1f} mm): little or no cushion load, "
        "so little drag for the propeller to cancel")
    add("p2_prop_3.43", "P2 Fig. 9 / text", "propeller power, 3.43 kN vehicle", 2.2, "kW", cosim_how,
        cs("3.43@10", lambda m: m["propeller.P_electric"] / 1e3), cosim=True,
        reason=f"steady thrust {s10['propeller.thrust']:.0f} N (see p2_prop_thrust); the power follows momentum "
        "theory for that thrust")

    def ratio(key):
        a, b = st[key]["3.43@10"]["propeller.P_electric"], st[key]["2.45@10"]["propeller.P_electric"]
        return a / b if b > 1.0 else math.nan

    add("p2_prop_ratio", "P2 Fig. 9", "propeller power ratio 3.43 kN / 2.45 kN", 2.2 / 1.28, "1",
        "co-simulation, steady 10 km/h",
        [reading(ratio(reading_key(law, s)), law, s) for law, s in COSIM_READINGS], cosim=True,
        reason="n/a where the 2.45 kN vehicle's propeller idles (< 1 W)")
    add("p2_prop_share", "P2 Fig. 9 / text", "propeller share of the battery power", (50.0, 64.0), "%",
        cosim_how + ", P_propeller / P_battery (terminal)",
        cs("3.43@10", lambda m: _pct(m["propeller.P_electric"] / m["electrical.P_battery"])), kind="range",
        cosim=True, reason=f"of {s10['electrical.P_battery']:.0f} W from the battery the track motors take "
        f"{s10['electrical.P_track_electric']:.0f} W, the fan {s10['plenum.P_fan_electric']:.0f} W, the propeller "
        f"{s10['propeller.P_electric']:.0f} W (3.43 kN, 10 km/h, default reading)")
    add("p2_battery_power", "P2 Fig. 7 / text", "battery power the vehicle draws (3.43 kN)", 3.40, "kW",
        cosim_how + ", battery terminal power", cs("3.43@10", lambda m: m["electrical.P_battery"] / 1e3),
        cosim=True, reason="the paper's 3.40 kW = 2 x 0.90 kW (tracks) + 1.80 kW (propeller); ours includes the fan")
    ep = ElectricalParams()
    E_Wh = ep.capacity_C * 0.5 * (ep.v_oc_empty + ep.v_oc_full) / 3600.0
    cap_missing = f"the papers give no battery capacity ({ep.n_batt} x {ep.C_Ah:g} Ah is our assumption)"
    need_Ah = 3400.0 * 2.0 / (ep.n_batt * 0.5 * (ep.v_oc_empty + ep.v_oc_full))
    add("p2_battery_2h", "P2 text (Fig. 7)", "battery pack supplies 3.40 kW for 2 h", 2.0, "h",
        "pack energy (SOC 1 -> 0, mean OCV) / 3.40 kW",
        [reading(E_Wh / 3400.0, missing=cap_missing)],
        reason=f"our pack holds {E_Wh:.0f} Wh; 3.40 kW for 2 h needs {need_Ah:.0f} Ah per battery")
    for v in (10, 15):
        case = f"3.43@{v}"
        sv = st[base][case]
        slow = sv["vehicle.v"] * 3.6 < 0.95 * v
        add(f"p2_range_{v}", "P2 text", f"range on one charge at {v} km/h (3.43 kN)", 24.0, "km",
            "pack energy (SOC 1 -> 0, mean OCV) / steady OCV power x speed",
            cs(case, lambda m: m["range_km"], missing=cap_missing), cosim=True,
            reason=(f"24 km needs {ep.C_Ah * 24.0 / sv['range_km']:.0f} Ah per battery at our steady power"
                    + (f"; the 12 V drive (G = {ep.G:g}) reaches only {sv['vehicle.v'] * 3.6:.1f} km/h" if slow else "")))
    add("p2_range_15km", "P2 concl. 3", "range at least 15 km on one charge", 15.0, "km",
        "smaller of the two ranges above",
        [reading(min(st[reading_key(law, s)]["3.43@10"]["range_km"], st[reading_key(law, s)]["3.43@15"]["range_km"]),
                 law, s, missing=cap_missing) for law, s in COSIM_READINGS], kind="lower", cosim=True)

    # ---- P2 Section 3: laboratory and field tests -------------------------------------------
    def total(m):
        return m["terrain.F_traction"] + m["propeller.thrust"]

    for W_key, tr, rs in (("2.45", 10.21, -12.63), ("3.43", 6.47, -24.81)):
        on, off = f"{W_key}@10", f"{W_key}@10 no prop"

        def pair(fn, on=on, off=off):
            return [reading(fn(st[reading_key(law, s)][on], st[reading_key(law, s)][off]), law, s)
                    for law, s in COSIM_READINGS]

        m_on, m_off = st[base][on], st[base][off]
        add(f"p2_test_traction_{W_key}", "P2 3.1 (Figs. 11-12)", f"traction with propeller over without, {W_key} kN",
            tr, "%", "co-simulations with and without the propeller, steady 10 km/h, firm ground: "
            "(F_tracks + T)_with / (F_tracks)_without - 1",
            pair(lambda a, b: _pct(total(a) / b["terrain.F_traction"] - 1.0)), cosim=True,
            reason="in steady motion the total tractive effort equals the resistance with or without the "
            "propeller: the propeller shifts effort from the tracks, it adds none")
        add(f"p2_test_resistance_{W_key}", "P2 3.1 (Figs. 11-12)", f"motion resistance with propeller over "
            f"without (towing test), {W_key} kN", rs, "%",
            "towing force R - T with the propeller over R without, steady 10 km/h",
            pair(lambda a, b: _pct((a["terrain.R_motion"] - a["propeller.thrust"]) / b["terrain.R_motion"] - 1.0)),
            cosim=True, reason=f"the towing vehicle feels the resistance less the propeller thrust: "
            f"R = {m_on['terrain.R_motion']:.0f} N, T = {m_on['propeller.thrust']:.0f} N with the propeller, "
            f"R = {m_off['terrain.R_motion']:.0f} N without (default reading)")
    field = {("2.45", 10): 0.62, ("2.45", 15): 0.72, ("3.43", 10): 0.90, ("3.43", 15): 1.06}
    def reached(case):
        v_got = 3.6 * st[base][case]["vehicle.v"]
        v_set = COSIM_CASES[case][1]
        return (f"; the {case} run reaches {v_got:.1f} km/h, not {v_set} (the 12 V drive)"
                if v_got < 0.95 * v_set else "")

    for (W_key, v), paper in field.items():
        add(f"p2_field_{W_key}@{v}", "P2 3.2 (Figs. 13-14)", f"mean traction in the field, {W_key} kN at {v} km/h",
            paper, "kN", f"co-simulation, steady {v} km/h, firm ground: F_tracks + T",
            cs(f"{W_key}@{v}", lambda m: total(m) / 1e3), cosim=True,
            reason="steady traction equals the motion resistance R_c + R_in + R_drag (P1 Eqs. 6-9)"
            + reached(f"{W_key}@{v}"))
    for W_key, paper in (("2.45", 16.13), ("3.43", 15.09)):
        add(f"p2_field_speed_{W_key}", "P2 3.2", f"field traction increase from 10 to 15 km/h, {W_key} kN", paper, "%",
            "co-simulation: (F_tracks + T) at 15 km/h over 10 km/h - 1",
            [reading(_pct(total(st[reading_key(law, s)][f"{W_key}@15"]) / total(st[reading_key(law, s)][f"{W_key}@10"])
                          - 1.0), law, s) for law, s in COSIM_READINGS], cosim=True,
            reason="only R_in = W_t/(1000 g) (222 + 3 v) grows with speed (P1 Eq. 7)"
            + ("; the paper's own 0.90 -> 1.06 kN is +17.8 %, not 15.09 %" if W_key == "3.43" else "")
            + reached(f"{W_key}@15"))
    for v, paper in ((10, 45.16), (15, 47.22)):
        add(f"p2_field_load_{v}", "P2 3.2", f"field traction increase from 2.45 to 3.43 kN at {v} km/h", paper, "%",
            "co-simulation: (F_tracks + T) at 3.43 kN over 2.45 kN - 1",
            [reading(_pct(total(st[reading_key(law, s)][f"3.43@{v}"]) / total(st[reading_key(law, s)][f"2.45@{v}"])
                          - 1.0), law, s) for law, s in COSIM_READINGS], cosim=True,
            reason="the paper prints 12 km/h for the first; 0.62 -> 0.90 kN is its 10 km/h pair")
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
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for law in (0, 1):
        for set_, ls in zip(P1_SETS, ("-", ":")):
            d = sl[reading_key(law, set_)]
            a1.plot(100 * d["slip"], 100 * d["te"], ls, color=f"C{law}", label=f"{LAW_NAMES[law]}, {set_}")
        d = sl[reading_key(law, P1_SETS[0])]
        a2.plot(100 * d["slip"], 100 * d["tc"], color=f"C{law}", label=f"TC = F/(A c + W_t tan phi), {LAW_NAMES[law]}")
        a2.plot(100 * d["slip"], 100 * d["tc_w"], "--", color=f"C{law}", lw=0.8, label=f"F/W, {LAW_NAMES[law]}")
    a1.plot([8.5], [62], "r*", ms=12, label="P1: 62 % at 8.5 %")
    a1.set_xlabel("slip [%]"); a1.set_ylabel("tractive efficiency [%]"); a1.legend(fontsize=7); a1.grid(alpha=0.3)
    a1.set_title("P1 Fig. 7: TE = (F-R)/F (1-i), delta 0.2", fontsize=9)
    a2.plot([4.5, 8.5], [87, 71], "r*", ms=12, label="P1: 87 % at 4.5 %, 71 % at 8.5 %")
    a2.set_xlabel("slip [%]"); a2.set_ylabel("traction coefficient [%]"); a2.legend(fontsize=7); a2.grid(alpha=0.3)
    a2.set_title(f"P1 Fig. 8 ({P1_SETS[0]}; TC does not depend on phi)", fontsize=9)
    fig.tight_layout(); p = out / f"p1_fig7_8_slip{suffix}.png"; fig.savefig(p, dpi=100); plt.close(fig)
    paths.append(p)
    fig, ax = plt.subplots(1, 3, figsize=(14, 4.2))
    for law in (0, 1):
        for set_, ls in zip(P1_SETS, ("-", ":")):
            d = ds[reading_key(law, set_)]
            ax[0].plot(d["delta"], d["F_plus_drag"] / 1000, ls, color=f"C{law}", label=f"F + R_drag, {LAW_NAMES[law]}, {set_}")
    for set_, ls in zip(P1_SETS, ("-", ":")):
        d = ds[reading_key(0, set_)]
        ax[1].plot(d["delta"], d["R"] / 1000, ls, color="C2", label=set_)
        ax[2].plot(d["delta"], d["P"] / 1000, ls, color="C2", label=set_)
        ax[2].axvline(d["delta_con"], ls=ls, color="gray", lw=0.8)
    ax[1].plot(ds_sar["delta"], ds_sar["R"] / 1000, "--", color="C3", label="sarawak (P2 Table 1 k_p, m_m)")
    ax[2].plot(ds_sar["delta"], ds_sar["P"] / 1000, "--", color="C3", label="sarawak (P2 Table 1 k_p, m_m)")
    ax[0].axhspan(1.87, 3.9, color="r", alpha=0.1, label="P1 1.87-3.9 kN")
    ax[0].plot([0.2], [2.5], "r*", ms=12, label="P1: ~2.5 kN at 0.2")
    ax[1].axhspan(0.45, 1.32, color="r", alpha=0.1, label="P1 0.45-1.32 kN")
    ax[2].axhspan(1.25, 8.3, color="r", alpha=0.1, label="P1 1.25-8.3 kW")
    ax[2].plot([0.2], [3.5], "r*", ms=12, label="P1 optimum 0.2, 3.5 kW")
    for a, t in zip(ax, ("P1 Fig. 9 tractive effort [kN] (TE-optimal slip)", "P1 Fig. 10 motion resistance [kN]",
                         "P1 Fig. 11 total power [kW] (grey: constrained optimum)")):
        a.set_xlabel("load distribution ratio delta"); a.set_title(t, fontsize=9); a.legend(fontsize=6)
        a.grid(alpha=0.3)
    fig.tight_layout(); p = out / f"p1_fig9_11_delta{suffix}.png"; fig.savefig(p, dpi=100); plt.close(fig)
    paths.append(p)
    base = st[reading_key(*COSIM_READINGS[0])]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    labels = ["2.45 kN", "3.43 kN"]
    xs = np.arange(2)
    gnp = ground_nominal_pressure(Z_LIMIT, ter.SARAWAK) / 1e3
    a1.bar(xs - 0.3, [W_DRY / A_TRACKS / 1e3, W_LOADED / A_TRACKS / 1e3], 0.2, label="W / A_t (no cushion)")
    a1.bar(xs - 0.1, [ter.vehicle_ground_pressure(W_DRY) / 1e3, ter.vehicle_ground_pressure(W_LOADED) / 1e3],
           0.2, label="W / (A_t + A_C) (ours)")
    a1.bar(xs + 0.1, [2.33, 3.26], 0.2, label="P2 Fig. 8")
    a1.bar(xs + 0.3, [base["2.45@10"]["terrain.F_support"] / base["2.45@10"]["terrain.A_t"] / 1e3,
                      base["3.43@10"]["terrain.F_support"] / base["3.43@10"]["terrain.A_t"] / 1e3], 0.2,
           label="track pressure, co-sim")
    a1.axhline(gnp, color="k", ls=":", label=f"GNP at 70 mm, Sarawak ({gnp:.2f} kPa)")
    a1.axhline(5.0, color="r", ls="--", lw=0.8, label="5 kPa (P2)")
    a1.set_xticks(xs, labels); a1.set_ylabel("kPa"); a1.legend(fontsize=6); a1.set_title("ground pressure")
    a2.bar(xs - 0.2, [1e3 * ter.static_track_sinkage(W_DRY), 1e3 * ter.static_track_sinkage(W_LOADED)], 0.4,
           label="without cushion (static)")
    a2.bar(xs + 0.2, [1e3 * base["2.45@10"]["vehicle.z"], 1e3 * base["3.43@10"]["vehicle.z"]], 0.4,
           label="with cushion (co-sim, steady)")
    a2.axhline(70, color="r", ls="--", label="70 mm")
    a2.set_xticks(xs, labels); a2.set_ylabel("sinkage [mm]"); a2.legend(fontsize=7)
    a2.set_title("P2 Fig. 8, Sarawak")
    fig.tight_layout(); p = out / f"p2_fig8_pressure{suffix}.png"; fig.savefig(p, dpi=100); plt.close(fig)
    paths.append(p)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    s = base["3.43@10"]
    a1.bar(["tracks F", "propeller T", "R_motion"], [s["terrain.F_traction"], s["propeller.thrust"],
                                                     s["terrain.R_motion"]], label="ours")
    a1.plot([0, 1], [490, 540], "r*", ms=12, label="P2 Fig. 6")
    a1.set_ylabel("N"); a1.legend(); a1.set_title("P2 Fig. 6 (3.43 kN, 10 km/h)")
    a2.bar(["motor (each)", "propeller", "fan", "battery"], [s["electrical.P_track_electric"] / 2,
                                                             s["propeller.P_electric"], s["plenum.P_fan_electric"],
                                                             s["electrical.P_battery"]], label="ours")
    a2.plot([0, 1, 3], [900, 1800, 3400], "r*", ms=12, label="P2 Fig. 7 / text")
    a2.set_ylabel("W"); a2.legend(); a2.set_title("P2 Fig. 7 electric power")
    fig.tight_layout(); p = out / f"p2_fig6_7_forces_power{suffix}.png"; fig.savefig(p, dpi=100); plt.close(fig)
    paths.append(p)
    return paths


def _fmt(v) -> str:
    if isinstance(v, str):
        return v
    if v is None or not math.isfinite(v):
        return "n/a"
    if v == 0:
        return f"{v:g}"
    return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.4g}"


def _fmt_paper(e: Mapping[str, Any]) -> str:
    p, kind = e["paper_value"], e.get("kind", "value")
    if kind == "range":
        return f"{_fmt(p[0])}-{_fmt(p[1])}"
    if kind == "upper":
        return f"< {_fmt(p)}"
    if kind == "lower":
        return f"> {_fmt(p)}"
    if kind == "trend":
        return f"{_fmt(p)} (trend)"
    return _fmt(p)


def _others(e: Mapping[str, Any]) -> str:
    best = (e["law"], e["set"])
    rest = [r for r in e.get("readings", []) if (r["law"], r["set"]) != best]
    return "; ".join(f"{r['law']} / {r['set']}: {_fmt(r['value'])} ({r['verdict']})" for r in rest) or "-"


def render_claims_table(entries: Sequence[Mapping[str, Any]]) -> str:
    rows = ["| id | claim | paper, figure | paper | ours | unit | law / set | verdict | other readings | "
            "equations / interpretation | reason |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in entries:
        rows.append(f"| `{e['id']}` | {e['quantity']} | {e['source']} | {_fmt_paper(e)} | "
                    f"{_fmt(e['our_value'])} | {e['unit']} | {e.get('law', ANY)} / {e.get('set', ANY)} | "
                    f"**{e['verdict']}** | {_others(e)} | {e['method']} | {e['reason'] or '-'} |")
    return "\n".join(rows)


def render_doc(res: dict, figs: Sequence[Path], doc: Path) -> str:
    cu = res["cushion"]
    sl, ds, ds_sar = res["slip_sweep"], res["delta_sweep"], res["delta_sweep_sarawak"]
    counts = verdict_counts(res["claims"])
    fixed = fixed_reading_counts(res["claims"])
    rel = [p.relative_to(doc.parent) if p.is_relative_to(doc.parent) else p for p in figs]
    terr = "\n".join(f"| `{k}` | {s.k_p:g} | {s.m_m:g} | {s.c:g} | {s.phi:g} | {s.K_w:g} | "
                     f"{s.bearing_capacity:g} | {TERRAIN_SOURCE[k]} |" for k, s in TERRAINS.items())
    fixed_rows = "\n".join(f"| {k} | " + " | ".join(str(v[c]) for c in CLASSES) + " |" for k, v in fixed.items())
    base_key = reading_key(*COSIM_READINGS[0])
    st = res["steady"][base_key]
    steady_rows = "\n".join(
        f"| {k} | {v['vehicle.v'] * 3.6:.2f} | {1e3 * v['vehicle.z']:.1f} | {v['vehicle.load_ratio']:.3f} | "
        f"{v['terrain.F_traction']:.0f} | {v['propeller.thrust']:.0f} | {v['terrain.R_motion']:.0f} | "
        f"{v['electrical.P_track_electric']:.0f} | {v['propeller.P_electric']:.0f} | {v['plenum.P_fan_electric']:.0f} | "
        f"{v['electrical.P_battery']:.0f} | {v['range_km']:.1f} | {v['range_km_to_engine_on']:.1f} |"
        for k, v in st.items())
    sw = res.get("swaps")
    if sw:
        keys = list(sw["baseline"])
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
                    cells.append("-" if x is None else str(x))
            lines.append(f"| {q} | {_fmt(b) if isinstance(b, (int, float)) else b} | " + " | ".join(cells) + " |")
        swap_text = "\n".join(lines)
    else:
        swap_text = "(not run: `--fast`)"
    fc = res["fmu_checks"]
    sl0, sl1 = sl[reading_key(0, P1_SETS[0])], sl[reading_key(1, P1_SETS[0])]
    ds0 = ds[reading_key(0, P1_SETS[0])]
    alg = {(v["algorithm"], v["step_s"]) for r in res["steady"].values() for v in r.values()}
    return f"""# Validation against the papers

Generated by `{COMMAND}` (do not edit by hand; a test checks that the claims table below is
the one in `docs/validation/validation.json`, and `--fast` recomputes the FMU-derived
values in CI).

**Summary**: {len(res['claims'])} numeric claims, each with its best reading: {counts['reproduced']} reproduced,
{counts['consistent by construction']} consistent by construction, {counts['trend only']} trend only,
{counts['not reproducible']} not reproducible.

## Verdict classes

* **reproduced**: our model computes the number from its physics (terrain, cushion, propeller,
  drive, battery models; quasi-static FMU evaluations or co-simulations) and it agrees: within
  {100 * TOL:g} % of the paper's value, inside the paper's range widened by {100 * TOL:g} % on each side, or
  on the paper's side of a bound ("below 70 mm"; bounds hold strictly, tolerance {100 * BOUND_TOL:g} %).
* **consistent by construction**: it agrees, but not because of the physics: a set point (the fan
  controller's sinkage reference), a constant of a law (the peak-type bracket's maximum), arithmetic
  of the paper's own inputs (W / A), or a bound that holds without the mechanism the claim credits.
* **trend only**: the value does not agree, the shape the paper describes does (rising, peaked).
* **not reproducible**: neither; the reason says why, including "input missing" when the number
  rests on a value the papers do not give (the battery capacity).

## Readings: traction laws and parameter sets

Every claim is evaluated under each reading that can change it: the traction law (peak-type,
P1 Eq. 5, `traction_law = 0`; Janosi-Hanamoto, `traction_law = 1`) and the parameter set of the
terrain the paper used, with Sarawak's friction angle as printed (20 deg) and as the flagged
6.3 deg reading.  A reading that gives the same value as another of the same law (phi does not
enter it) is dropped, so a claim shows only the readings that differ.  The verdict uses the best
reading (the strongest class, then phi as printed over 6.3 deg, then the closest value, then the
default law, peak-type); the others are in the "other readings" column.  To show that no claim owes its verdict
to a per-claim choice, the verdict counts with one reading held for every claim:

| reading held for every claim | {' | '.join(CLASSES)} |
|---|---|---|---|---|
{fixed_rows}

| set | k_p [N/m3] | m_m [N/m3] | c [Pa] | phi [deg] | K_w [m] | bearing [Pa] | source |
|---|---|---|---|---|---|---|---|
{terr}

P1's claims use P1's terrain, Sarawak (P1: "the study has been focused based on the bearing capacity
of the peat swamps in Sarawak"): P1 Table 1's own k_p and m_m, with Sarawak's c, phi and K_w from
P2 Table 1, since P1 gives no shear data (the component preset `P1_SOIL`).  P1's two claims that come from the co-simulation (sinkage, track
pressure) and all of P2's use the default system's `sarawak`; P2's claim on moderate peat uses
`sepang`.  Vehicle, cushion, propeller and battery: the component defaults (docs/models/*.md).

## Definitions

* slip i = 1 - v / (r omega) (P1); the quasi-static slip sweeps use v = v_t (1 - i), v_t = 10 km/h.
* **tractive efficiency** TE = drawbar power / input power = (F - R)/F (1 - i), 0 when F <= R
  (P1: TE = 0 in uniform motion, F = R), F the gross traction of both tracks (P1 Eq. 5 without
  "+R_drag"), R = R_c + R_in + R_drag (P1 Eq. 9, the drag on the whole cushion force as P1 Eq. 8
  prints it).
* **traction coefficient**, one definition for every TC claim: TC(i) = F(i) / (A_t c + W_t tan phi),
  the mobilised fraction of the soil's shear capacity (the bracket of P1 Eq. 5), at the slip the
  claim names (P1: 4.5 %, 8.5 %); a claim that names no slip (P1's "peak of 87 %", P2's "77-85 %")
  is the largest TC over slip: the interior maximum of the peak-type law
  ({100 * sl0['tc_peak']:.1f} % at i* = 1.793 K_w / L, on every soil: a law constant) or, since
  Janosi-Hanamoto TC rises monotonically, its limit {100 * sl1['tc_peak']:.0f} %.  Never the
  operating slip of a co-simulation (which measures how much of the capacity steady driving uses,
  not the vehicle's traction coefficient).  Why this definition: of the three candidates only it can
  reach the papers' 71-87 %; F/W (dashed in the figure) is at most {100 * sl0['tc_w_peak']:.1f} %
  (peak-type) / {100 * sl1['tc_w_peak']:.1f} % (Janosi-Hanamoto, at 30 % slip) on P1's terrain and
  (F - R)/W less, because A_t c + W tan phi is only a fraction of W on peat.  TC does not depend on phi.
* **tractive effort** (P1 Fig. 9): P1 Eq. 5 as printed, F + R_drag (the propeller's added thrust),
  at the TE-optimal slip of each law at each delta (P1 IV.B: the slip "needs to be controlled at
  this theoretical value"); `p1_te_trend` compares the gross F (without R_drag).
* **load distribution ratio** delta = W_v(ac) / W (P1 Eq. 3): the tracks carry (1 - delta) W at their
  static sinkage (A_t(z) p(z) = (1 - delta) W), the cushion delta W at p'_o = delta W / A_C.
* **total power** (P1 Eqs. 11-13): P = p'_o Q + R_t v_t, Q = h_c L_c D_c sqrt(2 p'_o / rho) with
  the plenum defaults h_c, D_c (not given by the papers), fan efficiency 1; R_t at the theoretical
  speed v_t (P1 Eq. 7), so R and P do not depend on the traction law.
* **ground nominal pressure** (P2 Fig. 8): GNP = k_p z + 4 m_m z^2 / D_h, D_h = D_ht + D_hc (P2), at the
  sinkage limit z = 70 mm on Sarawak.
* **tests** (P2 3.1-3.2): traction = tracks + propeller thrust (the paper credits the propeller's
  "additional tractive effort"); the towing test's resistance = R - T (the propeller pushes while the
  vehicle is towed).

## Claims

{render_claims_table(res['claims'])}

## Figures

![P1 Figs. 7-8]({rel[0]})

P1 Figs. 7-8 from the terrain FMU (memoryless Eq. 5, P1's Sarawak terrain, delta = 0.2, sinkage
{1e3 * sl0['op']['z']:.1f} mm, L = {sl0['op']['L']:.3f} m).  Peak-type: TE peak {100 * sl0['te_peak']:.1f} % at
{100 * sl0['te_peak_slip']:.2f} % slip, TC peak {100 * sl0['tc_peak']:.1f} % at {100 * sl0['tc_peak_slip']:.2f} %
(closed form i* = 1.793 K_w / L = {100 * sl0['i_star_closed_form']:.2f} %).  Janosi-Hanamoto: TE peak
{100 * sl1['te_peak']:.1f} % at {100 * sl1['te_peak_slip']:.2f} % slip, TC {100 * sl1['tc_at_4_5']:.1f} % at 4.5 % and
{100 * sl1['tc_at_8_5']:.1f} % at 8.5 %, no peak.

![P1 Figs. 9-11]({rel[1]})

P1 Eq. 14: dP/d delta at delta = 0 is {ds0['dPdd_at_0']:.0f} W (P1's terrain) and
{ds_sar['dPdd_at_0']:.0f} W (Sarawak, P2 Table 1 stiffness); interior zero: {ds0['interior_optimum']} /
{ds_sar['interior_optimum']}.  The constrained optimum (sinkage <= 70 mm, track pressure <= bearing
capacity) is delta = {ds0['delta_con']:.2f} with {ds0['P_con'] / 1e3:.2f} kW on P1's terrain (the tracks alone sink
{1e3 * ds0['z'][0]:.1f} mm there) and delta = {ds_sar['delta_con']:.2f} with {ds_sar['P_con'] / 1e3:.2f} kW on Sarawak
(sinkage {1e3 * ds_sar['z'][0]:.1f} mm without cushion).

![P2 Fig. 8]({rel[2]})

![P2 Figs. 6-7]({rel[3]})

## Co-simulation steady values (plain default system, firm ground, after the ramp)

The system's own experiment ({', '.join(f'{a} at {1e3 * h:g} ms' for a, h in sorted(alg))}); soft patch disabled;
mean over the samples with t >= v_target / ramp_rate + 1 s ({'2' if res['fast'] else '6'} s after that point).
Default reading ({base_key}); the claims table has every reading of {', '.join(reading_key(*r) for r in COSIM_READINGS)}
(the controller's copies of W, c, phi and K_w follow the vehicle and the terrain).  "no prop": `controller.prop_enable = false`.

| case (W kN @ km/h) | v [km/h] | z [mm] | load ratio | F_tracks [N] | T_prop [N] | R [N] | P_tracks [W] | P_prop [W] | P_fan [W] | P_batt [W] | range [km] | to SOC 0.3 [km] |
|---|---|---|---|---|---|---|---|---|---|---|---|---|
{steady_rows}

**Battery range** method: pack energy E = n_batt C_Ah 3600 s/h x mean open-circuit voltage
({st['3.43@10']['E_pack_Wh']:.0f} Wh from SOC 1 to 0; C_Ah is our assumption, the papers give none),
drawn at the steady power v_oc i_batt (includes the internal losses, fan, propeller and track motors),
so range = E / P x v.  The last column stops at the recharger threshold SOC 0.3.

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

Largest relative difference of every output (terrain FMU, slip sweeps {fc['slip_sweep']:.1e}, delta sweeps
{fc['delta_sweep']:.1e}; plenum_qs FMU vs component {fc['cushion']:.1e}).
"""


# ----------------------------------------------------------------------------------------
# the command
# ----------------------------------------------------------------------------------------
def validate(fast: bool = False, build_dir=None, log=print) -> dict[str, Any]:
    log("validate: terrain FMU sweeps (both laws)")
    sl = {reading_key(law, s): slip_sweep(TERRAINS[s], law=law, build_dir=build_dir)
          for law in (0, 1) for s in (*P1_SETS, *P2_SETS)}
    ds = {reading_key(law, s): delta_sweep(TERRAINS[s], law=law, build_dir=build_dir)
          for law in (0, 1) for s in P1_SETS}
    ds_sar = delta_sweep(ter.SARAWAK, build_dir=build_dir)
    log("validate: cushion (plenum_qs FMU)")
    cu = cushion_table(build_dir=build_dir)
    pr = propeller_numbers()
    system = plain_system(build_dir)
    steady = steady_runs(fast, build_dir, system, log)
    entries = claims(sl, ds, ds_sar, steady, pr)
    res = {"fast": fast, "step_s": system.experiment.step, "algorithm": system.experiment.algorithm,
           "claims": entries, "counts": verdict_counts(entries), "fixed_reading_counts": fixed_reading_counts(entries),
           "slip_sweep": sl, "delta_sweep": ds, "delta_sweep_sarawak": ds_sar, "cushion": cu,
           "propeller": pr, "steady": steady,
           "fmu_checks": {"slip_sweep": max(d["fmu_vs_component"] for d in sl.values()),
                          "delta_sweep": max(d["fmu_vs_component"] for d in (*ds.values(), ds_sar)),
                          "cushion": cu["fmu_vs_component"]}}
    if not fast:
        log("validate: swap runs")
        res["swaps"] = swap_study(build_dir)
        zmax = res["swaps"]["baseline"].get("max_sinkage_m")
        for e in entries:
            if e["id"] == "p1_sinkage_70" and zmax is not None:
                e["reason"] += (f"; the 50 m default run with the soft patch (k_p, m_m halved) reaches "
                                f"{1e3 * zmax:.0f} mm there") + _soft_patch_fan(Z_LIMIT)
    return res


def _soft_patch_fan(z: float) -> str:
    """The fan that would hold ``z`` in the default scenario's soft patch (:func:`fan_power_to_hold`)."""
    from ..vehicle.scenario import SCENARIO
    soil, patch = ter.SARAWAK, SCENARIO["patch1"]
    f = fan_power_to_hold(z, soil.k_p * float(patch["factor_k_p"]), soil.m_m * float(patch["factor_m_m"]))
    return (f"; holding {1e3 * z:.0f} mm there with the air alone needs {f['p_Pa'] / 1e3:.2f} kPa across a "
            f"{1e3 * f['gap_m']:.0f} mm gap to the ground, which sinks {1e3 * f['z_ground_m']:.0f} mm under that "
            f"pressure: {f['Q_m3s']:.1f} m3/s, {f['P_air_W'] / 1e3:.1f} kW of air power, "
            f"{f['P_electric_W'] / 1e3:.0f} kW electrical (our fan gives {f['Q_fan_max_m3s']:.2f} m3/s at that "
            "pressure)")


def _jsonable(o):
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items() if k not in ("fmu", "component")}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


CLAIM_KEYS = ("id", "source", "quantity", "paper_value", "kind", "our_value", "unit", "law", "set", "verdict",
              "method", "reason", "readings", "cosim")


def json_payload(res: dict) -> dict:
    return {"fast": res["fast"], "counts": res["counts"],
            "fixed_reading_counts": res.get("fixed_reading_counts"),
            "claims": [_jsonable({k: e[k] for k in CLAIM_KEYS}) for e in res["claims"]],
            "fmu_checks": res["fmu_checks"], "steady": _jsonable(res["steady"]),
            "cushion": _jsonable(res["cushion"]), "propeller": res["propeller"],
            "delta_optimum": {t: {k: _jsonable(d[k]) for k in ("interior_optimum", "dPdd_at_0", "delta_con", "P_con",
                                                                "delta_opt", "P_opt")}
                              for t, d in (("p1_sarawak", res["delta_sweep"][reading_key(0, P1_SETS[0])]),
                                           ("sarawak", res["delta_sweep_sarawak"]))},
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
    print(f"{len(res['claims'])} claims: {c.get('reproduced', 0)} reproduced, "
          f"{c.get('consistent by construction', 0)} consistent by construction, {c.get('trend only', 0)} trend only, "
          f"{c.get('not reproducible', 0)} not reproducible")
    return 0
