"""``heactv validate``: FMU-derived numbers against the components and closed forms; the page.

The fast validation runs once per module (terrain and plenum_qs FMUs with fmpy, three short
co-simulations); its FMU curves are compared with the component functions called directly
(relative 1e-9) and with the closed forms of P1 Eqs. 5-9, 11-13 and 15-24.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from heactv.components import terrain as ter
from heactv.components.plenum import PlenumParams
from heactv.system.studies import validation as V

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "validation.md"
DOC_JSON = ROOT / "docs" / "validation" / "validation.json"
VERDICTS = {"reproduced", "trend only", "not reproducible"}


@pytest.fixture(scope="module")
def res():
    return V.validate(fast=True, log=lambda m: None)


def test_slip_sweep_equals_the_component_and_eq5(res):
    sl = res["slip_sweep"]
    assert sl["fmu_vs_component"] <= 1e-9
    soil, op = ter.P1_SOIL, sl["op"]
    tp = ter.TerrainParams(soil=soil)
    # P1 Eq. 5 (no +R_drag) with A_t(z), W_t = A_t p(z)
    A_t = float(ter.track_area(op["z"], tp.B, tp.L_YZ, tp.theta, tp.R_rs))
    W_t = A_t * float(ter.pressure(op["z"], soil.k_p, soil.m_m, tp.D_h))
    np.testing.assert_allclose(W_t, op["W_t"], rtol=1e-9, err_msg="static sinkage carries (1 - delta) W")
    cap = A_t * soil.c + W_t * math.tan(math.radians(soil.phi))
    F = cap * ter.traction_bracket_peak(sl["slip"] * op["L"] / soil.K_w)
    np.testing.assert_allclose(sl["F"], F, rtol=1e-9, atol=1e-9, err_msg="FMU traction vs P1 Eq. 5")
    # P1 Eqs. 6-9
    R = (ter.compaction_resistance(op["z"], tp.B, soil.k_p, soil.m_m, tp.D_h)
         + ter.internal_resistance(W_t, V.V_T * (1 - sl["slip"]))
         + op["W_c"] * math.tan(math.radians(soil.phi)))
    np.testing.assert_allclose(sl["R"], R, rtol=1e-9, err_msg="FMU resistance vs P1 Eqs. 6-9")
    te = np.where(F > R, (F - R) / np.where(F > 0, F, 1.0) * (1 - sl["slip"]), 0.0)
    np.testing.assert_allclose(sl["te"], te, rtol=1e-9, atol=1e-12, err_msg="TE = (F-R)/F (1-i)")
    # the TC peak is the bracket maximum at i* = 1.7933 K_w / L (grid spacing 0.075 %)
    assert abs(sl["tc_peak"] - ter.PEAK_BRACKET_MAX) < 1e-4
    assert abs(sl["tc_peak_slip"] - sl["i_star_closed_form"]) <= 0.3 / 400
    # TE peaks below the traction peak (the contradiction the report states)
    assert sl["te_peak_slip"] <= sl["tc_peak_slip"]


def test_delta_sweep_power_and_optimum(res):
    ds, pp = res["delta_sweep"], PlenumParams()
    assert ds["fmu_vs_component"] <= 1e-9
    p = ds["delta"] * V.W_LOADED / pp.A_C
    # P1 Eq. 11 above the regularisation pressure: Q = h_c L_c D_c sqrt(2 p / rho)
    ok = p > pp.p_reg
    Q = pp.h_c * pp.L_c * pp.D_c * np.sqrt(2 * p[ok] / pp.rho)
    np.testing.assert_allclose(ds["Q"][ok], Q, rtol=1e-12, err_msg="P1 Eq. 11")
    np.testing.assert_allclose(ds["P"], ds["P_c"] + ds["R"] * V.V_T, rtol=1e-12, err_msg="P1 Eq. 12")
    np.testing.assert_allclose(ds["P_c"][ok], p[ok] * Q, rtol=1e-12, err_msg="P_c = p Q")
    # no interior optimum of Eq. 14 on either terrain: P increases from delta = 0
    sar = res["delta_sweep_sarawak"]
    for d in (ds, sar):
        assert d["dPdd_at_0"] > 0 and not d["interior_optimum"]
        assert np.all(np.diff(d["P"]) > 0)
    # constrained optimum on Sarawak: the first delta whose static sinkage is <= 70 mm
    k = int(np.argmin(np.abs(sar["delta"] - sar["delta_con"])))
    assert sar["z"][k] <= V.Z_LIMIT < sar["z"][k - 1]
    z_chk = ter.static_track_sinkage((1 - sar["delta_con"]) * V.W_LOADED)
    np.testing.assert_allclose(sar["z"][k], z_chk, rtol=1e-12)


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
    # the plenum_qs FMU at the holding fan speed: same pressure, k_C and f (Eqs. 18, 20)
    assert cu["fmu_vs_closed_form"] <= 1e-9 and cu["fmu_vs_component"] <= 1e-9
    assert cu["k_C"] > 10 * cu["k_F"]


def test_closed_form_claims(res):
    c = {e["id"]: e for e in res["claims"]}
    np.testing.assert_allclose(c["p2_vgp_2.45"]["our_value"], 2450 / 1.052 / 1000, rtol=1e-12)
    np.testing.assert_allclose(c["p2_vgp_3.43"]["our_value"], 3433.5 / 1.052 / 1000, rtol=1e-12)
    need = 3433.5 * math.tan(math.radians(20.0)) + 3433.5 / 9810 * (222 + 30)
    np.testing.assert_allclose(c["p2_need_1.4"]["our_value"], need / 1000, rtol=1e-9)
    pr = res["propeller"]
    from heactv.components.propeller import PropellerParams, shaft_power
    pa = PropellerParams()
    np.testing.assert_allclose(shaft_power(pr["T_1800"], V.V_T, pa.rho, pa.area, pa.FM), 1800.0, rtol=1e-9)
    # battery range: E / P x v with E = 8 x 75 Ah x 12.3 V
    s = res["steady"]["3.43@10"]
    np.testing.assert_allclose(s["range_km"], 8 * 75 * 3600 * 12.3 / s["P_ocv"] * s["vehicle.v"] / 1000,
                               rtol=1e-12)


def test_claim_entries(res):
    ids = [e["id"] for e in res["claims"]]
    assert len(ids) == len(set(ids)) >= 25
    for e in res["claims"]:
        assert e["verdict"] in VERDICTS, e
        assert {"id", "source", "quantity", "paper_value", "our_value", "unit", "verdict"} <= set(e)
        if e["verdict"] == "reproduced" and e["id"] not in (
                "p1_sinkage_70", "p2_sinkage_no_cushion", "p1_gcp_7", "p2_range_15km"):
            assert abs(e["our_value"] - e["paper_value"]) <= 0.1 * abs(e["paper_value"]), e
        if e["verdict"] != "reproduced":
            assert e["reason"], f"{e['id']}: a verdict other than reproduced needs a reason"
    payload = json.loads(json.dumps(V.json_payload(res)))
    assert len(payload["claims"]) == len(ids)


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
