"""Cushion-ground contact (issue 16): the plate's soil reaction, its drag and compaction, and the
ground under the cushion that sinks under the cushion pressure (components/terrain.py,
components/vehicle.py, components/plenum.py; docs/models/terrain.md, "Cushion plate and the
ground under the cushion").

Closed forms are written out here (textbook quadratic roots, brentq on the static balances),
not taken from the components' own helpers.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import brentq

from heactv.components import terrain as T
from heactv.components import vehicle as V
from heactv.components.plenum import Plenum, PlenumParams

W = 3433.5
A_AC = 0.80 * 0.68
D_HC = 4 * 0.80 * 0.68 / (2 * (0.80 + 0.68))     # P1 Eq. 6 form on the cushion plate: 0.735 m
D_HT = 4 * 0.254 * 1.00 / (2 * (1.00 + 0.254))   # one track: 0.405 m
FIRM = (59650.0, 7420.0)                          # P2 Table 1, Sarawak
SOFT = (59650.0 / 2, 7420.0 / 2)                  # the default scenario's soft patch
STEADY = {"shear_transient": False}
IDX = {s.name: i for i, s in enumerate(T.Terrain.inputs)}


def wong(z, k_p, m_m, D):
    """Wong's law written out: p = k_p z + 4 m_m z^2 / D."""
    return k_p * z + 4.0 * m_m * z * z / D


def wong_root(p, k_p, m_m, D):
    """Textbook + root of (4 m_m / D) z^2 + k_p z - p = 0."""
    a = 4.0 * m_m / D
    return (-k_p + math.sqrt(k_p * k_p + 4.0 * a * p)) / (2.0 * a)


def terrain_out(model, clearance, F_cushion, x=1.0, z=0.08, v=1.0):
    u = np.array([x, z, 0.0, 0.01, v, F_cushion, v / 0.99, clearance])
    return model.output_dict(0.0, np.zeros(1), u)


# ----------------------------------------------------------------------------- the contact law
@pytest.mark.parametrize("soil", [FIRM, SOFT])
def test_plate_reaction_closed_form(soil):
    k_p, m_m = soil
    m = T.Terrain(T.TerrainParams.from_flat({"soil.k_p": k_p, "soil.m_m": m_m, **STEADY}))
    p_c = 1200.0
    z_g = wong_root(p_c, k_p, m_m, D_HC)
    for g0 in (-0.08, -0.05, -z_g - 1e-3):
        y = terrain_out(m, g0, p_c * A_AC)
        d = -g0
        F = A_AC * (wong(d, k_p, m_m, D_HC) - p_c)
        assert_allclose(y["z_ground_cushion"], z_g, rtol=1e-12, err_msg="P1 Eq. 21 peat variant: p(z_g) = p_c")
        assert_allclose(y["plate_gap"], g0 + z_g, rtol=1e-12, atol=1e-15, err_msg="gap to the deformed ground")
        assert_allclose(y["F_plate_soil"], F, rtol=1e-9, err_msg="A_ac (p(d) - p(z_g)), P2 Eqs. 3-5")
        prim = lambda z: 0.5 * k_p * z * z + 4 * m_m * z ** 3 / (3 * D_HC)   # noqa: E731
        assert_allclose(y["R_c_plate"], 0.68 * (prim(d) - prim(z_g)), rtol=1e-9,
                        err_msg="P1 Eq. 6 on the plate: B_ac int_{z_g}^{d} p dz")
        assert_allclose(y["R_drag"], F * math.tan(math.radians(20.0)), rtol=1e-9,
                        err_msg="Coulomb drag on the contact load")
        assert_allclose(y["R_motion"], y["R_c"] + y["R_in"] + y["R_drag"] + y["R_c_plate"], rtol=1e-14)


def test_zero_drag_when_hovering():
    """P2 Eq. 9: no contact, no drag; seeded random hovering states."""
    rng = np.random.default_rng(16)
    m = T.Terrain(T.TerrainParams(**STEADY))
    n_hover = 0
    for _ in range(300):
        F_c = rng.uniform(0.0, 3000.0)
        z_g = wong_root(F_c / A_AC, *FIRM, D_HC) if F_c > 0 else 0.0
        g0 = -z_g + rng.uniform(1e-9, 0.1)     # above the air-loaded surface
        y = terrain_out(m, g0, F_c, z=rng.uniform(0.0, 0.15), v=rng.uniform(0.0, 3.0))
        assert y["plate_gap"] > 0.0
        assert y["F_plate_soil"] == 0.0 and y["R_drag"] == 0.0 and y["R_c_plate"] == 0.0
        n_hover += 1
    assert n_hover == 300
    # ... while P1 Eq. 8 as printed (drag_law 1) charges the whole cushion force
    y = terrain_out(T.Terrain(T.TerrainParams(drag_law=1, **STEADY)), 0.5, 1000.0)
    assert_allclose(y["R_drag"], 1000.0 * math.tan(math.radians(20.0)), rtol=1e-15)


@pytest.mark.parametrize("mode", [0, 1])
def test_forces_continuous_at_zero_gap(mode):
    """F_plate_soil, R_drag, R_c_plate vanish at gap = 0 and grow with the tangent stiffness."""
    m = T.Terrain(T.TerrainParams(cushion_ground=mode, **STEADY))
    F_c = 900.0
    p_c = F_c / A_AC
    z_g = wong_root(p_c, *FIRM, D_HC) if mode == 1 else 0.0
    k_tan = A_AC * (FIRM[0] + 8 * FIRM[1] * z_g / D_HC)    # A_ac dp/dz at z_g
    at = terrain_out(m, -z_g, F_c)   # z_g of the closed form: equal to the component's to a few ulp
    assert at["F_plate_soil"] < 1e-9 and at["R_drag"] < 1e-9 and at["R_c_plate"] < 1e-12
    for eps in (1e-3, 1e-5, 1e-7):
        below = terrain_out(m, -z_g - eps, F_c)
        above = terrain_out(m, -z_g + eps, F_c)
        assert above["F_plate_soil"] == 0.0 and above["R_drag"] == 0.0
        # one-sided: F = k_tan eps + O(eps^2)
        assert_allclose(below["F_plate_soil"], k_tan * eps, rtol=2e-2 * eps / 1e-3 + 1e-6)
        assert below["R_c_plate"] <= 0.68 * (p_c + 2 * k_tan / A_AC * eps) * eps
        assert_allclose(below["plate_gap"], -eps, rtol=1e-6, atol=1e-15)


def test_rigid_ground_mode():
    """cushion_ground = 0: the air leaves the ground where it is; the plate bears p(d) on its footprint."""
    m = T.Terrain(T.TerrainParams(cushion_ground=0, **STEADY))
    y = terrain_out(m, -0.02, 1500.0)
    assert y["z_ground_cushion"] == 0.0 and y["plate_gap"] == -0.02
    assert_allclose(y["F_plate_soil"], A_AC * wong(0.02, *FIRM, D_HC), rtol=1e-12)


# ----------------------------------------------------------------------------- static heave
def track_support(z, k_p, m_m):
    L = 1.0 + z / math.tan(math.radians(30.0)) + 0.1 * math.sin(math.radians(30.0))
    return 2 * 0.254 * L * wong(z, k_p, m_m, D_HT)


def static_heave(H0, k_s, p_c, soil, mode=1):
    """Independent static balance with the cushion pressure p_c held: brentq on z of

    W = F_t(z) + F_plate,  F_plate = 4 k_s s = A_ac max(p_c, p(d)),  d = max(z - H0 - s, 0)

    (mode 1; mode 0: F_plate = A_ac p_c + A_ac p(max(z - H0 - s, 0)))."""
    k_p, m_m = soil

    def cushion(z):
        s = (W - track_support(z, k_p, m_m)) / (4 * k_s)
        d = max(z - H0 - s, 0.0)
        if mode == 1:
            return A_AC * max(p_c, wong(d, k_p, m_m, D_HC))
        return A_AC * (p_c + wong(d, k_p, m_m, D_HC))

    z = brentq(lambda z: W - track_support(z, k_p, m_m) - cushion(z), 0.0, 0.3, xtol=1e-14)
    return z, (W - track_support(z, k_p, m_m)) / (4 * k_s)


def settle(H0, p_c, soil, mode=1, t_end=8.0, dt=2e-3):
    """Vehicle + terrain components, the terrain's forces fed back every dt, F_lift held."""
    k_p, m_m = soil
    veh = V.VehicleBody(V.VehicleParams(H0=H0))
    ter = T.Terrain(T.TerrainParams.from_flat({"soil.k_p": k_p, "soil.m_m": m_m, "cushion_ground": mode,
                                               **STEADY}))
    x = veh.initial_state()
    F_lift = p_c * A_AC
    u_v = veh.inputs_vector({"F_lift": F_lift})
    for k in range(int(round(t_end / dt))):
        yv = veh.output_dict(k * dt, x, u_v)
        yt = ter.output_dict(k * dt, np.zeros(1), np.array(
            [yv["x"], yv["z"], yv["z_dot"], 0.0, 0.0, F_lift, 0.0, yv["plate_clearance"]]))
        u_v = veh.inputs_vector({"F_lift": F_lift, "F_support": yt["F_support"], "R_motion": yt["R_motion"],
                                 "F_plate_soil": yt["F_plate_soil"]})
        x = veh.advance(k * dt, dt, x, u_v)
    return x, yt


@pytest.mark.parametrize("H0, p_c, soil, mode", [
    (0.05, 0.0, FIRM, 1),      # fan off: the plate alone on the ground (73.9 mm)
    (0.05, 600.0, FIRM, 1),    # air and plate share the footprint: same sinkage, less plate load
    (0.05, 800.0, SOFT, 1),    # soft patch (116 mm)
    (0.0, 2500.0, FIRM, 1),    # the cushion lifts the plate off: hovering
    (0.05, 600.0, FIRM, 0),    # rigid ground under the cushion (the pre-issue-16 reading)
])
def test_static_heave_equilibrium_matches_brentq(H0, p_c, soil, mode):
    z_ref, s_ref = static_heave(H0, 20000.0, p_c, soil, mode)
    x, yt = settle(H0, p_c, soil, mode)
    assert_allclose(x[2], z_ref, rtol=0, atol=2e-6, err_msg="steady sinkage vs brentq")
    assert_allclose(x[4], s_ref, rtol=0, atol=2e-6, err_msg="steady plate compression vs brentq")
    assert abs(x[3]) < 1e-5, "at rest"
    hovering = yt["plate_gap"] > 0.0
    if mode == 1 and p_c * A_AC >= W - track_support(z_ref, *soil) - 1e-6:
        assert hovering and yt["F_plate_soil"] == 0.0 and yt["R_drag"] == 0.0
    else:
        assert not hovering and yt["F_plate_soil"] > 0.0 and yt["R_drag"] > 0.0


def test_air_pressure_does_not_lower_a_sunk_plate():
    """In contact the footprint's soil carries air + plate: the sinkage is that of the fan off
    (mode 1), only the plate's share (and its drag) falls with the cushion pressure."""
    z0, _ = static_heave(0.05, 20000.0, 0.0, FIRM)
    for p_c in (200.0, 600.0, 1000.0):
        z, _ = static_heave(0.05, 20000.0, p_c, FIRM)
        assert_allclose(z, z0, rtol=0, atol=1e-12)
    x0, y0 = settle(0.05, 200.0, FIRM)
    x1, y1 = settle(0.05, 1000.0, FIRM)
    assert_allclose(x1[2], x0[2], atol=2e-6)
    assert y1["R_drag"] < y0["R_drag"] - 50.0


# ----------------------------------------------------------------------------- with the plenum
def plenum_equilibrium(omega, H0, soil):
    """Independent steady state of fan + skirt + plate + ground: brentq on p of
    Q_fan(p, omega) = Q_leak(p, h(g(p))), g = H0 - z(p) + s(p) + z_g(p), with z(p), s(p) from
    :func:`static_heave`, Q's written out (parabolic fan, P1 Eq. 11)."""
    pp = PlenumParams()
    k_p, m_m = soil

    def resid(p):
        z, s = static_heave(H0, 20000.0, p, soil)
        g = H0 - z + s + wong_root(p, k_p, m_m, D_HC)
        h = pp.h_c + 0.5 * (g + math.hypot(g, pp.gap_smooth))
        q_fan = pp.Q_max * math.sqrt((omega / pp.omega_ref) ** 2 - p / pp.dp_max)
        q_leak = h * pp.L_c * pp.D_c * math.sqrt(2 * p / pp.rho)
        return q_fan - q_leak

    # below the fan's shut-off pressure and below the pressure that would lift the whole vehicle
    grid = np.linspace(10.0, min(pp.dp_max * (omega / pp.omega_ref) ** 2 - 1.0, 0.99 * W / A_AC), 400)
    r = np.array([resid(p) for p in grid])
    k = int(np.flatnonzero(np.diff(np.sign(r)))[0])    # the fan-leakage balance crosses once
    assert np.sum(np.diff(np.sign(r)) != 0) == 1
    p = brentq(resid, grid[k], grid[k + 1], xtol=1e-9)
    z, s = static_heave(H0, 20000.0, p, soil)
    return p, z, s


@pytest.mark.parametrize("omega, hovering", [(100.0, False), (200.0, True), (300.0, True)])
def test_plenum_sees_the_terrain_surface(omega, hovering):
    """Vehicle, terrain and plenum components coupled as in the default system (the plenum adds
    the ground's sinkage to the plate clearance with the terrain's soil): the steady state matches
    the independent balance, and plenum and terrain see the same ground."""
    H0, soil = 0.05, FIRM
    p_ref, z_ref, s_ref = plenum_equilibrium(omega, H0, soil)
    veh = V.VehicleBody(V.VehicleParams(H0=H0))
    ter = T.Terrain(T.TerrainParams(**STEADY))
    pl = Plenum(PlenumParams(omega_fan0=omega))
    xv, xp = veh.initial_state(), pl.initial_state()
    dt = 2e-3
    uv = veh.inputs_vector({})
    for k in range(int(8.0 / dt)):
        t = k * dt
        yv = veh.output_dict(t, xv, uv)
        yp = pl.output_dict(t, xp, pl.inputs_vector({"fan_speed_cmd": omega}))
        yt = ter.output_dict(t, np.zeros(1), np.array(
            [yv["x"], yv["z"], yv["z_dot"], 0.0, 0.0, yp["F_lift"], 0.0, yv["plate_clearance"]]))
        uv = veh.inputs_vector({"F_lift": yp["F_lift"], "F_support": yt["F_support"], "R_motion": yt["R_motion"],
                                "F_plate_soil": yt["F_plate_soil"]})
        # the default system's wiring: the plate's clearance and the terrain's soil under the cushion
        up = pl.inputs_vector({"fan_speed_cmd": omega, "plate_gap": yv["plate_clearance"],
                               "plate_gap_rate": yv["plate_gap_rate"], "ground_k_p": yt["ground_k_p"],
                               "ground_m_m": yt["ground_m_m"]})
        xv = veh.advance(t, dt, xv, uv)
        xp = pl.advance(t, dt, xp, up)
    assert_allclose(xp[0], p_ref, rtol=2e-4, err_msg="cushion pressure vs the independent balance")
    assert_allclose(xv[2], z_ref, rtol=0, atol=5e-6, err_msg="sinkage vs the independent balance")
    assert_allclose(xv[4], s_ref, rtol=0, atol=5e-6)
    # the same surface: the terrain's gap is the clearance plus the air-loaded ground's sinkage,
    # and the plenum's gap to the ground (its leakage) is the same
    assert_allclose(yt["plate_gap"], yv["plate_clearance"] + wong_root(yp["p_cushion"], *soil, D_HC),
                    rtol=1e-9, atol=1e-12)
    yp = pl.output_dict(0.0, xp, up)
    assert_allclose(yp["gap_to_ground"], yt["plate_gap"], rtol=1e-9, atol=1e-12)
    # 100 rad/s: the plate stays in contact (footprint sinkage, less plate load); faster: it lifts off
    assert (yt["plate_gap"] > 0.0) == hovering and (yt["F_plate_soil"] == 0.0) == hovering
    assert_allclose(yp["z_ground"], yt["z_ground_cushion"], rtol=1e-12)


def test_feedthrough_no_loop_with_dynamic_plenum():
    """terrain.F_plate_soil feeds through from F_cushion and plate_clearance, which the dynamic
    plenum and the vehicle compute from their states: no algebraic loop in the default system."""
    assert set(T.Terrain.feedthrough["F_plate_soil"]) == {"x", "F_cushion", "plate_clearance"}
    assert set(T.Terrain.feedthrough["ground_k_p"]) == {"x"}
    assert "F_lift" not in Plenum.feedthrough
    assert "plate_clearance" not in V.VehicleBody.feedthrough
    assert set(V.VehicleBody.feedthrough["F_plate"]) == {"F_lift", "F_plate_soil"}
