"""``heactv validate``: the verdict logic, FMU-derived numbers against closed forms, the page.

The verdict logic (:func:`classify`, :func:`best_reading`, :func:`make_claim`) is tested on
synthetic inputs.  The fast validation runs once per module (terrain and plenum_qs FMUs with
fmpy under both traction laws, short co-simulations); its FMU curves are compared with the
component functions called directly (relative 1e-9) and each claim's number with a closed form
written out here (P1 Eqs. 5-9, 11-13, 15-24, the two brackets, W / A, P2's GNP).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from heactv.components import terrain as ter
from heactv.components.plenum import PlenumParams
from heactv.system.studies import validation as V
from heactv.system.vehicle.scenario import SCENARIO

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "validation.md"
DOC_JSON = ROOT / "docs" / "validation" / "validation.json"
G = 9.81
TAN20, TAN63 = math.tan(math.radians(20.0)), math.tan(math.radians(6.3))
#: the traction claims: each must be evaluated under both laws
TRACTION = ("p1_te_peak", "p1_te_peak_slip", "p1_tc_peak", "p1_tc_peak_slip", "p1_tc_at_4_5", "p1_tc_at_8_5",
            "p1_te_delta_0", "p1_te_delta_02", "p1_te_delta_08", "p1_te_trend", "p2_tc_77_85",
            "p2_track_force", "p2_field_3.43@10", "p2_test_traction_3.43")


def peak_bracket(x):
    """P1 Eq. 5 bracket, written out: K/(iL) e - (1 + K/(iL)) exp(1 - iL/K)."""
    return math.e / x - (1.0 + 1.0 / x) * np.exp(1.0 - x)


def janosi_bracket(x):
    """Janosi-Hanamoto, written out: 1 - K/(iL) (1 - exp(-iL/K))."""
    return 1.0 - (1.0 - np.exp(-x)) / x


BRACKETS = {0: peak_bracket, 1: janosi_bracket}


# ----------------------------------------------------------------------------------------
# the verdict logic on synthetic inputs
# ----------------------------------------------------------------------------------------
def test_classify_from_tolerance_and_flags():
    c = V.classify
    assert V.TOL == 0.10 and V.BOUND_TOL == 0.0
    assert c(10.0, 10.99) == "reproduced" and c(10.0, 9.01) == "reproduced"
    assert c(10.0, 11.01) == "not reproducible" and c(-10.0, -11.01) == "not reproducible"
    assert c(10.0, 11.01, trend_ok=True) == "trend only"
    assert c(10.0, 10.5, construction="set point") == "consistent by construction"
    assert c(10.0, 20.0, construction="set point") == "not reproducible"     # by construction but wrong
    assert c(10.0, 10.0, missing="no capacity") == "not reproducible"       # an input the papers lack
    assert c(10.0, math.nan) == "not reproducible" and c(10.0, math.nan, trend_ok=True) == "trend only"
    # a range widened by TOL on each side
    assert c((50.0, 64.0), 45.01, "range") == "reproduced" and c((50.0, 64.0), 44.99, "range") != "reproduced"
    assert c((50.0, 64.0), 70.39, "range") == "reproduced" and c((50.0, 64.0), 70.41, "range") != "reproduced"
    # bounds hold strictly
    assert c(70.0, 69.99, "upper") == "reproduced" and c(70.0, 70.0, "upper") == "not reproducible"
    assert c(70.0, 70.01, "lower") == "reproduced" and c(70.0, 70.0, "lower") == "not reproducible"
    assert c(7.0, 4.0, "upper", construction="trivial bound") == "consistent by construction"
    # a trend claim is never "reproduced", however close the number
    assert c(0.5, 0.5, "trend", trend_ok=True) == "trend only"
    assert c(0.5, 0.5, "trend", trend_ok=False) == "not reproducible"
    with pytest.raises(ValueError):
        V.agrees(1.0, 1.0, "sideways")


def test_best_reading_and_make_claim():
    r = V.reading
    rs = [r(5.0, 0, "sarawak"), r(9.6, 1, "sarawak"), r(10.1, 1, "sarawak_phi6.3"), r(10.0, 0, "sarawak_phi6.3",
                                                                                    construction="law constant")]
    e = V.make_claim("x", "P9 Fig. 1", "q", 10.0, "1", "m", rs, reason="why")
    # the strongest class wins (reproduced over by construction), then phi as printed over 6.3 deg
    assert (e["verdict"], e["law"], e["set"], e["our_value"]) == ("reproduced", "Janosi-Hanamoto", "sarawak", 9.6)
    assert [x["verdict"] for x in e["readings"]] == ["not reproducible", "reproduced", "reproduced",
                                                     "consistent by construction"]
    assert "peak-type / sarawak: 5 (not reproducible)" in V.render_claims_table([e])
    # by construction only: the verdict says so and the reason names the construction
    e = V.make_claim("y", "s", "q", 10.0, "1", "m", [r(10.0, 0, "sarawak", construction="law constant"),
                                                     r(3.0, 1, "sarawak")])
    assert e["verdict"] == "consistent by construction" and e["reason"].startswith("by construction: law constant")
    # equal classes: the closest value; a reading equal to an earlier one of the same law is dropped
    e = V.make_claim("z", "s", "q", 10.0, "1", "m", [r(1.0, 0, "p1_sarawak"), r(1.0, 0, "p1_sarawak_phi6.3"),
                                                     r(2.0, 1, "p1_sarawak"), r(math.nan, 1, "p1_sarawak_phi6.3")])
    assert [(x["law"], x["set"]) for x in e["readings"]] == [("peak-type", "p1_sarawak"),
                                                             ("Janosi-Hanamoto", "p1_sarawak"),
                                                             ("Janosi-Hanamoto", "p1_sarawak_phi6.3")]
    assert e["our_value"] == 2.0 and e["verdict"] == "not reproducible"
    e = V.make_claim("w", "s", "q", 2.0, "h", "m", [r(2.1, missing="no capacity")])
    assert e["verdict"] == "not reproducible" and e["reason"].startswith("input missing: no capacity")
    # counts with one reading held for every claim
    a = V.make_claim("a", "s", "q", 10.0, "1", "m", [r(10.0, 0, "sarawak"), r(1.0, 1, "sarawak"),
                                                     r(1.0, 0, "sarawak_phi6.3"), r(10.0, 1, "sarawak_phi6.3")])
    b = V.make_claim("b", "s", "q", 10.0, "1", "m", [r(10.0)])
    f = V.fixed_reading_counts([a, b])
    assert f["peak-type, phi as printed"]["reproduced"] == 2
    assert f["Janosi-Hanamoto, phi as printed"] == {**{k: 0 for k in V.CLASSES}, "reproduced": 1,
                                                    "not reproducible": 1}
    assert f["Janosi-Hanamoto, phi 6.3 deg"]["reproduced"] == 2 and f["peak-type, phi 6.3 deg"]["reproduced"] == 1
    assert V.verdict_counts([a, b]) == {**{k: 0 for k in V.CLASSES}, "reproduced": 2}


# ----------------------------------------------------------------------------------------
# the fast validation (once per module)
# ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def res():
    return V.validate(fast=True, log=lambda m: None)


@pytest.fixture(scope="module")
def claims(res):
    return {e["id"]: e for e in res["claims"]}


def _reading(e, law, set_):
    (r,) = [r for r in e["readings"] if r["law"] == law and r["set"] == set_]
    return r["value"]


def test_parameter_sets_are_the_papers_terrains():
    p1, sar = V.TERRAINS["p1_sarawak"], ter.SARAWAK
    assert (p1.k_p, p1.m_m) == (171540.0, 13590.0)                              # P1 Table 1
    assert (p1.c, p1.phi, p1.K_w) == (380.0, 20.0, 0.0124) == (sar.c, sar.phi, sar.K_w)   # Sarawak shear data
    assert V.TERRAINS["p1_sarawak_phi6.3"].phi == V.TERRAINS["sarawak_phi6.3"].phi == 6.3
    assert (sar.k_p, sar.m_m) == (59650.0, 7420.0)


@pytest.mark.parametrize("law", [0, 1])
def test_slip_sweep_equals_the_component_and_eq5(res, law):
    for set_ in (*V.P1_SETS, *V.P2_SETS):
        sl = res["slip_sweep"][V.reading_key(law, set_)]
        assert sl["fmu_vs_component"] <= 1e-9
        soil, op = V.TERRAINS[set_], sl["op"]
        tp = ter.TerrainParams(soil=soil)
        A_t = float(ter.track_area(op["z"], tp.B, tp.L_YZ, tp.theta, tp.R_rs))
        W_t = A_t * float(ter.pressure(op["z"], soil.k_p, soil.m_m, tp.D_h))
        np.testing.assert_allclose(W_t, op["W_t"], rtol=1e-9, err_msg="static sinkage carries (1 - delta) W")
        cap = A_t * soil.c + W_t * math.tan(math.radians(soil.phi))
        s = sl["slip"][1:]
        x = s * op["L"] / soil.K_w
        np.testing.assert_allclose(sl["F"][1:], cap * BRACKETS[law](x), rtol=1e-9, err_msg="FMU traction vs Eq. 5")
        R = (ter.compaction_resistance(op["z"], tp.B, soil.k_p, soil.m_m, tp.D_h)
             + W_t / (1000 * G) * (222 + 3 * 3.6 * V.V_T * (1 - sl["slip"]))
             + op["W_c"] * math.tan(math.radians(soil.phi)))
        np.testing.assert_allclose(sl["R"], R, rtol=1e-9, err_msg="FMU resistance vs P1 Eqs. 6-9")
        F = sl["F"]
        te = np.where(F > R, (F - R) / np.where(F > 0, F, 1.0) * (1 - sl["slip"]), 0.0)
        np.testing.assert_allclose(sl["te"], te, rtol=1e-9, atol=1e-12, err_msg="TE = (F-R)/F (1-i)")
        # TC(i) = F / (A_t c + W_t tan phi) is the bracket: the same for phi = 20 and 6.3 deg
        np.testing.assert_allclose(sl["tc"][1:], BRACKETS[law](x), rtol=1e-9)
        for i, key in ((0.045, "tc_at_4_5"), (0.085, "tc_at_8_5")):
            assert abs(sl[key] - BRACKETS[law](i * op["L"] / soil.K_w)) < 2e-3, key   # grid interpolation
    sl = res["slip_sweep"][V.reading_key(law, V.P1_SETS[0])]
    if law == 0:
        # the peak-type TC peak is the bracket maximum at i* = x* K_w / L (grid spacing 0.075 %)
        opt = minimize_scalar(lambda x: -peak_bracket(x), bounds=(0.5, 5.0), method="bounded", options={"xatol": 1e-10})
        assert abs(sl["tc_peak"] - (-opt.fun)) < 1e-4 and sl["tc_interior"]
        assert abs(sl["tc_peak_slip"] - opt.x * ter.SARAWAK.K_w / sl["op"]["L"]) <= 0.3 / 400
        assert sl["te_peak_slip"] <= sl["tc_peak_slip"]      # TE peaks below the traction peak
    else:
        # Janosi-Hanamoto: TC rises monotonically, no peak; its limit is 1
        assert np.all(np.diff(sl["tc"]) > 0) and not sl["tc_interior"] and math.isnan(sl["tc_peak_slip"])
        assert sl["tc_peak"] == pytest.approx(1.0, abs=1e-8)


def test_traction_claims_against_closed_forms(res, claims):
    for law in (0, 1):
        sl = res["slip_sweep"][V.reading_key(law, "p1_sarawak")]
        L, K = sl["op"]["L"], ter.SARAWAK.K_w
        for cid, i in (("p1_tc_at_4_5", 0.045), ("p1_tc_at_8_5", 0.085)):
            v = _reading(claims[cid], V.LAW_NAMES[law], "p1_sarawak")
            assert v == pytest.approx(100 * BRACKETS[law](i * L / K), abs=0.2), (cid, law)
        # TE peak from the closed forms on a fine grid
        op, soil = sl["op"], V.TERRAINS["p1_sarawak"]
        s = np.linspace(1e-5, 0.3, 30001)
        F = op["cap"] * BRACKETS[law](s * L / K)
        tp = ter.TerrainParams()
        R = (ter.compaction_resistance(op["z"], tp.B, soil.k_p, soil.m_m, tp.D_h)
             + op["W_t"] / (1000 * G) * (222 + 3 * 3.6 * V.V_T * (1 - s)) + op["W_c"] * TAN20)
        te = np.where(F > R, (F - R) / F * (1 - s), 0.0)
        v = _reading(claims["p1_te_peak"], V.LAW_NAMES[law], "p1_sarawak")
        assert v == pytest.approx(100 * te.max(), abs=0.05)
        assert _reading(claims["p1_te_peak_slip"], V.LAW_NAMES[law], "p1_sarawak") == pytest.approx(
            100 * s[np.argmax(te)], abs=0.1)
    # one TC definition: P1's peak and P2's range are the same law constant, not an operating point
    assert _reading(claims["p1_tc_peak"], "peak-type", "p1_sarawak") == pytest.approx(
        _reading(claims["p2_tc_77_85"], "peak-type", "sarawak"), rel=1e-4)
    assert claims["p1_tc_peak"]["verdict"] == claims["p2_tc_77_85"]["verdict"] == "consistent by construction"
    assert _reading(claims["p2_tc_77_85"], "Janosi-Hanamoto", "sarawak") == pytest.approx(100.0, abs=1e-6)


def test_delta_sweep_power_and_tractive_effort(res, claims):
    pp = PlenumParams()
    for law in (0, 1):
        for set_ in V.P1_SETS:
            ds = res["delta_sweep"][V.reading_key(law, set_)]
            soil = V.TERRAINS[set_]
            assert ds["fmu_vs_component"] <= 1e-9
            p = ds["delta"] * V.W_LOADED / pp.A_C
            ok = p > pp.p_reg
            Q = pp.h_c * pp.L_c * pp.D_c * np.sqrt(2 * p[ok] / pp.rho)
            np.testing.assert_allclose(ds["Q"][ok], Q, rtol=1e-12, err_msg="P1 Eq. 11")
            np.testing.assert_allclose(ds["P"], ds["P_c"] + ds["R"] * V.V_T, rtol=1e-12, err_msg="P1 Eq. 12")
            # F + R_drag (P1 Eq. 5 as printed) at the TE-optimal slip, in closed form
            tp = ter.TerrainParams()
            for k in (0, 20, 80):
                d, i = ds["delta"][k], ds["slip"][k]
                z = ter.static_track_sinkage((1 - d) * V.W_LOADED, k_p=soil.k_p, m_m=soil.m_m)
                L = float(ter.contact_length(z, tp.L_YZ, tp.theta, tp.R_rs))
                cap = 2 * tp.B * L * soil.c + (1 - d) * V.W_LOADED * math.tan(math.radians(soil.phi))
                drag = d * V.W_LOADED * math.tan(math.radians(soil.phi))
                assert ds["F_plus_drag"][k] == pytest.approx(cap * BRACKETS[law](i * L / soil.K_w) + drag, rel=1e-9)

                def F_R(s):
                    F = cap * BRACKETS[law](s * L / soil.K_w)
                    R = (float(ter.compaction_resistance(z, tp.B, soil.k_p, soil.m_m, tp.D_h))
                         + (1 - d) * V.W_LOADED / (1000 * G) * (222 + 3 * 3.6 * V.V_T * (1 - s)) + drag)
                    return F, R

                grid = np.linspace(1e-4, 0.3, 3000)
                F, R = F_R(grid)
                if np.any(F > R):    # the TE maximum
                    obj = (lambda s: -(F_R(s)[0] - F_R(s)[1]) / F_R(s)[0] * (1 - s))
                else:                # TE = 0 everywhere: the traction maximum
                    obj = (lambda s: -F_R(s)[0])
                best = minimize_scalar(obj, bounds=(1e-4, 0.3), method="bounded", options={"xatol": 1e-9})
                assert i == pytest.approx(best.x, abs=2e-4), (law, set_, d)
            # resistance and power do not depend on the law (R at the theoretical speed)
            ds0 = res["delta_sweep"][V.reading_key(0, set_)]
            np.testing.assert_allclose(ds["R"], ds0["R"], rtol=1e-12)
            # the constrained optimum is the feasible argmin of P
            k = int(np.argmin(np.where(ds["feasible"], ds["P"], np.inf)))
            assert ds["delta_con"] == ds["delta"][k]
    c = claims["p1_te_delta_02"]
    assert {r["law"] for r in c["readings"]} == {"peak-type", "Janosi-Hanamoto"}
    assert {r["set"] for r in c["readings"]} == set(V.P1_SETS)
    for r in c["readings"]:
        ds = res["delta_sweep"][V.reading_key({"peak-type": 0, "Janosi-Hanamoto": 1}[r["law"]], r["set"])]
        assert r["value"] == pytest.approx(ds["F_plus_drag"][20] / 1e3, rel=1e-12)


def test_cushion_closed_forms_eqs_15_24(res):
    cu = res["cushion"]
    W = cu["W_ac"]
    p_f = 101325.0 + W / 0.544                                   # Eq. 17
    k_C = p_f * 1.4 * 0.544 / 0.3                                # Eq. 18
    M = W / 9.80665
    np.testing.assert_allclose(cu["k_C"], k_C, rtol=1e-12, err_msg="Eq. 18")
    np.testing.assert_allclose(cu["dz"], W / k_C, rtol=1e-12, err_msg="Eq. 19")
    np.testing.assert_allclose(cu["f_fixed"], math.sqrt(k_C / M) / (2 * math.pi), rtol=1e-12, err_msg="Eq. 20")
    k_F = 1000.0 * 9.80665 * 0.544
    np.testing.assert_allclose(cu["k_F"], k_F, rtol=1e-12, err_msg="Eq. 21")
    k_T = 1 / (1 / k_C + 1 / k_F)
    np.testing.assert_allclose(cu["k_T"], k_T, rtol=1e-12, err_msg="Eq. 22")
    np.testing.assert_allclose(cu["dz_T"], W / k_C + W / k_F, rtol=1e-12, err_msg="Eq. 23")
    np.testing.assert_allclose(cu["f_free"], math.sqrt(k_T / (2 * M)) / (2 * math.pi), rtol=1e-12,
                               err_msg="Eq. 24")
    assert cu["fmu_vs_closed_form"] <= 1e-9 and cu["fmu_vs_component"] <= 1e-9
    assert cu["k_C"] > 10 * cu["k_F"]


def test_closed_form_claims(res, claims):
    c = {k: e["our_value"] for k, e in claims.items()}
    assert c["p2_vgp_2.45"] == pytest.approx(2450 / 1.052 / 1000, rel=1e-12)
    assert c["p2_vgp_3.43"] == pytest.approx(3433.5 / 1.052 / 1000, rel=1e-12)
    assert c["p2_tracks_12kpa"] == pytest.approx(3433.5 / 0.508 / 1000, rel=1e-12)
    # P2's GNP at 70 mm on Sarawak with D_h = D_ht + D_hc
    D_h = 4 * 0.254 * 1.0 / (2 * 1.254) + 4 * 0.68 * 0.80 / (2 * 1.48)
    gnp = 59650 * 0.07 + 4 * 7420 * 0.07 ** 2 / D_h
    assert c["p2_gnp_below_5"] == pytest.approx(gnp / 1000, rel=1e-12)
    assert c["p2_vgp_no_cushion_2.45"] == pytest.approx(2450 / 0.508 / gnp, rel=1e-12)
    assert c["p2_vgp_no_cushion_3.43"] == pytest.approx(3433.5 / 0.508 / gnp, rel=1e-12)
    assert _reading(claims["p2_vgp_no_cushion_2.45"], "-", "GNP read as the 5 kPa bearing capacity") == \
        pytest.approx(2450 / 0.508 / 5000, rel=1e-12)
    assert c["p2_vgp_cushion_below_gnp"] == pytest.approx(3433.5 / 1.052 / gnp, rel=1e-12)
    # static sinkage A_t(z) p(z) = W with A_t = 2 B (1 + z cot 30 + 0.1 sin 30), one-track D_h

    def z_static(k_p, m_m):
        D = 4 * 0.254 / (2 * 1.254)
        return brentq(lambda z: 2 * 0.254 * (1 + z / math.tan(math.radians(30)) + 0.05)
                      * (k_p * z + 4 * m_m * z * z / D) - 3433.5, 0, 1, xtol=1e-14)
    assert c["p2_tracks_sepang_sinkage"] == pytest.approx(1e3 * z_static(119650, 14420), rel=1e-9)
    assert c["p2_sinkage_no_cushion"] == pytest.approx(1e3 * z_static(59650, 7420), rel=1e-9)
    e = claims["p2_need_1.4"]
    r_in = 3433.5 / (1000 * G) * (222 + 30)
    assert _reading(e, "-", "sarawak") == pytest.approx((3433.5 * TAN20 + r_in) / 1000, rel=1e-9)
    assert _reading(e, "-", "sarawak_phi6.3") == pytest.approx((3433.5 * TAN63 + r_in) / 1000, rel=1e-9)
    assert c["p2_battery_2h"] == pytest.approx(8 * 75 * 12.3 / 3400, rel=1e-12)
    pr = res["propeller"]
    from heactv.components.propeller import PropellerParams, shaft_power
    pa = PropellerParams()
    np.testing.assert_allclose(shaft_power(pr["T_1800"], V.V_T, pa.rho, pa.area, pa.FM), 1800.0, rtol=1e-9)
    s = res["steady"][V.reading_key(0, "sarawak")]["3.43@10"]
    np.testing.assert_allclose(s["range_km"], 8 * 75 * 3600 * 12.3 / s["P_ocv"] * s["vehicle.v"] / 1000,
                               rtol=1e-12)


def test_cosim_claims_from_the_runs(res, claims):
    st = res["steady"]
    for law, set_ in V.COSIM_READINGS:
        m = st[V.reading_key(law, set_)]
        ln = V.LAW_NAMES[law]
        assert _reading(claims["p2_prop_share"], ln, set_) == pytest.approx(
            100 * m["3.43@10"]["propeller.P_electric"] / m["3.43@10"]["electrical.P_battery"], rel=1e-12)
        on, off = m["3.43@10"], m["3.43@10 no prop"]
        assert _reading(claims["p2_test_resistance_3.43"], ln, set_) == pytest.approx(
            100 * ((on["terrain.R_motion"] - on["propeller.thrust"]) / off["terrain.R_motion"] - 1), rel=1e-12)
        assert _reading(claims["p2_field_2.45@15"], ln, set_) == pytest.approx(
            (m["2.45@15"]["terrain.F_traction"] + m["2.45@15"]["propeller.thrust"]) / 1e3, rel=1e-12)
        for case, mean in m.items():
            assert mean["status"] == "completed", (law, set_, case)


def test_cosim_runs_use_the_systems_own_algorithm(res):
    """Issue 16 item 7: every validation co-simulation runs the default scenario's experiment."""
    seen = {(m["algorithm"], m["step_s"]) for r in res["steady"].values() for m in r.values()}
    assert seen == {(SCENARIO["algorithm"], SCENARIO["step_s"])} == {("gauss-seidel", SCENARIO["step_s"])}


def test_claim_entries(res, claims):
    entries = res["claims"]
    ids = [e["id"] for e in entries]
    assert len(ids) == len(set(ids)) >= 40
    for e in entries:
        assert e["verdict"] in V.CLASSES, e
        assert {"id", "source", "quantity", "paper_value", "our_value", "unit", "law", "set", "verdict",
                "readings", "method", "reason"} <= set(e)
        assert e["readings"] and e["source"].startswith(("P1", "P2"))
        # the verdict is the best reading's, and every reading's class follows from its value
        best = [r for r in e["readings"] if (r["law"], r["set"]) == (e["law"], e["set"])]
        assert len(best) == 1 and best[0]["verdict"] == e["verdict"]
        assert max(V.RANK[r["verdict"]] for r in e["readings"]) == V.RANK[e["verdict"]]
        for r in e["readings"]:
            if r["verdict"] in ("reproduced", "consistent by construction"):
                assert V.agrees(e["paper_value"], r["value"], e["kind"]), (e["id"], r)
        if e["verdict"] != "reproduced":
            assert e["reason"], f"{e['id']}: a verdict other than reproduced needs a reason"
    for cid in TRACTION:
        assert {r["law"] for r in claims[cid]["readings"]} == {"peak-type", "Janosi-Hanamoto"}, cid
    # the phi = 6.3 deg reading appears where it changes the value, not where phi cancels
    for cid in ("p1_te_peak", "p1_te_delta_02", "p1_R_max", "p2_need_1.4", "p2_track_force"):
        assert any(r["set"] in V.PHI63_SETS for r in claims[cid]["readings"]), cid
    for cid in ("p1_tc_peak", "p1_tc_at_8_5", "p2_tc_77_85", "p2_gnp_below_5"):
        assert not any(r["set"] in V.PHI63_SETS for r in claims[cid]["readings"]), cid
    # the circular verdicts of the past are classed as such
    assert claims["p1_gcp_7"]["verdict"] == "consistent by construction"
    assert claims["p2_vgp_3.43"]["verdict"] == "consistent by construction"
    # the sinkage limit is the fan controller's set point: never "reproduced"
    assert all(r["verdict"] != "reproduced" for r in claims["p1_sinkage_70"]["readings"])
    for cid in ("p2_range_10", "p2_range_15", "p2_range_15km", "p2_battery_2h"):
        assert claims[cid]["verdict"] == "not reproducible" and "input missing" in claims[cid]["reason"]
    payload = json.loads(json.dumps(V.json_payload(res)))
    assert len(payload["claims"]) == len(ids)
    assert sum(payload["counts"].values()) == len(ids)


def test_doc_table_is_the_generated_one(res):
    """docs/validation.md holds the table of docs/validation/validation.json, and every
    claim that does not depend on the co-simulation has the value the fast run recomputes."""
    doc = DOC.read_text()
    data = json.loads(DOC_JSON.read_text())
    assert V.render_claims_table(data["claims"]) in doc
    assert doc.splitlines()[2].startswith("Generated by `heactv validate")
    fast = {e["id"]: e for e in res["claims"]}
    assert set(fast) == {e["id"] for e in data["claims"]}
    for e in data["claims"]:
        if not e["cosim"]:
            f = fast[e["id"]]
            assert e["verdict"] == f["verdict"], e["id"]
            if e["our_value"] is not None and math.isfinite(e["our_value"]):
                np.testing.assert_allclose(f["our_value"], e["our_value"], rtol=1e-9, err_msg=e["id"])


def test_swaps_run_and_differ():
    out = V.swap_study(stop_time=0.5)
    assert set(out) == {"baseline", *V.swap_variants()}
    base = out["baseline"]
    for k, s in out.items():
        assert s["status"] == "completed", k
    for k, s in out.items():
        if k == "baseline":
            continue
        diffs = [abs(s[q] - base[q]) for q in ("mean_slip", "energy_used_Wh", "distance_m")]
        assert max(diffs) > 0, f"{k}: no difference from the baseline"


def test_cli_registers_validate_and_accuracy():
    from heactv.system import cli
    p = cli.build_parser()
    a = p.parse_args(["validate", "--fast", "--json", "x.json"])
    assert a.command == "validate" and a.fast and a.json == "x.json"
    a = p.parse_args(["accuracy", "--fast"])
    assert a.command == "accuracy" and a.fast
    assert {"validate", "accuracy"} <= set(cli.COMMANDS)


def test_fan_power_to_hold_balances_the_load():
    """The fan that would hold a sinkage: the air carries what the tracks do not (p A_C + A_t(z) p(z)
    = W), the leak is P1 Eq. 11 through the gap to the sunk ground, and at the tracks-alone static
    sinkage nothing is left for the air."""
    from heactv.components import plenum as plm
    from heactv.components import terrain as ter
    from heactv.components.plenum import PlenumParams
    from heactv.components.terrain import TerrainParams
    from heactv.system.studies.validation import W_LOADED, fan_power_to_hold
    tp, pp, soil = TerrainParams(), PlenumParams(), ter.SARAWAK
    f = fan_power_to_hold(0.07, soil.k_p, soil.m_m)
    F_t = float(ter.track_area(0.07, tp.B, tp.L_YZ, tp.theta, tp.R_rs)) * float(ter.pressure(0.07, soil.k_p, soil.m_m, tp.D_h))
    assert f["p_Pa"] * pp.A_C + F_t == pytest.approx(W_LOADED, rel=1e-12)
    # the ground's sinkage is the inverse of Wong's law on the cushion footprint at p
    assert float(ter.pressure(f["z_ground_m"], soil.k_p, soil.m_m, tp.D_hc)) == pytest.approx(f["p_Pa"], rel=1e-10)
    assert f["Q_m3s"] == pytest.approx(plm.leakage_flow(f["p_Pa"], plm.leak_gap(f["gap_m"], pp), pp), rel=1e-12)
    assert f["P_electric_W"] == pytest.approx(f["p_Pa"] * f["Q_m3s"] / (pp.eta_fan * pp.eta_motor), rel=1e-12)
    z_alone = ter.static_track_sinkage(W_LOADED)
    none = fan_power_to_hold(z_alone, soil.k_p, soil.m_m)
    assert abs(none["p_Pa"]) < 1e-6 * W_LOADED and none["P_air_W"] < 1e-6
