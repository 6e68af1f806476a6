"""Peat terramechanics of the tracks and the cushion plate (P1 Eqs. 5-9, P2 Table 1).

The terrain has one state, the soil shear displacement j (see :class:`Terrain`): from the
vehicle's position, sinkage, sinkage rate, slip, speed, track speed and the cushion force it
returns the
vertical ground force on the tracks, the gross tractive effort of both tracks and
the motion resistances.

Pressure-sinkage is Wong's law for muskeg/peat (surface mat over underlying peat),

.. math::

    p(z) = k_p z + \\frac{4 m_m}{D_h} z^2 ,\\qquad
    D_h = \\frac{4 B L_{YZ}}{2 (L_{YZ} + B)}

(P1 Eq. 6, the hydraulic diameter :math:`D_{htc}` of one track, 0.405 m).  The
track contact length includes the entry segment (P1 Eq. 5),

.. math::

    L(z) = L_{XY}\\cos\\theta + L_{YZ} + R_{rs}\\sin\\theta,\\quad L_{XY} = z/\\sin\\theta,
    \\qquad A_t = 2 B L(z),

the vertical ground force is :math:`F_{support} = A_t(z) p(z) + c_z \\dot z` (0 out of
contact), the gross traction of both tracks (P1 Eq. 5 without its "+R_drag", which is
the propeller's job) is

.. math::

    F_t = \\operatorname{sgn}(i)\\,(A_t c + W_t \\tan\\varphi)\\,
          \\beta\\!\\left(\\frac{|i| L}{K_w}\\right),

with :math:`W_t = F_{support}` and the bracket :math:`\\beta` of the peak-type shear law
(P1 Eq. 5) or of Janosi-Hanamoto, and the resistance is
:math:`R_t = R_c + R_{in} + R_{drag}` (P1 Eqs. 6-9) plus the cushion plate's compaction.
The cushion plate meets the ground under the cushion, which sinks under the cushion pressure
(:func:`cushion_ground_sinkage`, :func:`plate_contact`, :func:`plate_compaction_resistance`;
docs/models/terrain.md, "Cushion plate and the ground under the cushion"): the drag acts on the
plate's soil-contact load only (P2 Eq. 9).

All functions take SI units; angles in degrees (as the parameters); speeds in m/s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ._params import Parameters, param
from ._subsystem import Signal, Subsystem
from .errors import ModelError, ParameterError

__all__ = [
    "G", "SoilParams", "TerrainPatch", "TerrainParams", "Terrain",
    "SARAWAK", "SARAWAK_PHI_6_3", "SEPANG", "P1_SOIL",
    "pressure", "sinkage", "hydraulic_diameter", "compaction_resistance",
    "traction_bracket_peak", "traction_bracket_janosi", "traction_bracket",
    "internal_resistance", "cushion_drag", "contact_length", "track_area",
    "cushion_ground_sinkage", "plate_contact", "plate_compaction_resistance",
    "static_track_sinkage", "vehicle_ground_pressure", "gross_traction",
]

#: gravitational acceleration [m/s2]; 3433.5 N / 9.81 = 350 kg (P1 Table 1)
G = 9.81

#: peak of the P1 Eq. 5 bracket (for documentation; the tests recompute it)
PEAK_BRACKET_MAX = 0.8112
PEAK_BRACKET_ARGMAX = 1.793

TRACTION_LAWS = {0: "peak-type, P1 Eq. 5", 1: "Janosi-Hanamoto"}
CUSHION_GROUNDS = {0: "rigid (no sinkage under the cushion pressure)",
                   1: "Wong's law on the cushion footprint (peat variant of P1 Eq. 21)"}
DRAG_LAWS = {0: "plate soil-contact load (P2 Eq. 9)", 1: "whole cushion force (P1 Eq. 8 as printed)"}


# --------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SoilParams(Parameters):
    """One peat terrain: Wong's muskeg parameters, Mohr-Coulomb shear and damping.

    Defaults are Sarawak swamp peat (P2 Table 1, friction angle as printed).
    """
    k_p: float = param(59650.0, "N/m3", "P2 Table 1 (Sarawak)", low=0.0, low_open=True,
                       doc="underlying peat stiffness")
    m_m: float = param(7420.0, "N/m3", "P2 Table 1 (Sarawak)", low=0.0,
                       doc="surface mat stiffness")
    c: float = param(380.0, "Pa", "P2 Table 1 (Sarawak)", low=0.0, doc="cohesion")
    phi: float = param(20.0, "deg", "P2 Table 1 (Sarawak, as printed; 6.3 deg may be meant)",
                       low=0.0, high=90.0, high_open=True, doc="internal friction angle")
    K_w: float = param(0.0124, "m", "P2 Table 1 (Sarawak, 1.24 cm)", low=0.0, low_open=True,
                       doc="shear deformation modulus")
    c_z: float = param(3500.0, "N.s/m", "assumption: peat is highly damped; gives a heave "
                       "damping ratio of about 0.42 (11.8 rad/s) for the 350 kg vehicle on Sarawak peat",
                       low=0.0, doc="vertical soil damping under the tracks")
    bearing_capacity: float = param(7700.0, "Pa", "P1 text (Sarawak 7.7 kN/m2; P2 says 5 kN/m2)",
                                    low=0.0, low_open=True, doc="bearing capacity of the peat")


#: Sarawak swamp peat, P2 Table 1, phi = 20 deg as printed (the default)
SARAWAK = SoilParams()
#: Sarawak with phi = 6.3 deg (half of Sepang's, like every other Sarawak value): flagged variant
SARAWAK_PHI_6_3 = SoilParams(phi=6.3)
#: Sepang moderate peat, P2 Table 1; bearing capacity 12 kN/m2 (P1/P2 text)
SEPANG = SoilParams(k_p=119650.0, m_m=14420.0, c=780.0, phi=12.64, K_w=0.00635,
                    bearing_capacity=12000.0)
#: P1 Table 1 k_p, m_m; P1 gives no shear data and studies Sarawak ("the study has been focused
#: based on the bearing capacity of the peat swamps in Sarawak"), so c, phi, K_w are Sarawak's
#: (P2 Table 1; phi as printed, 20 deg) and the bearing capacity is 7.7 kN/m2 (P1 text)
P1_SOIL = SoilParams(k_p=171540.0, m_m=13590.0, c=SARAWAK.c, phi=SARAWAK.phi, K_w=SARAWAK.K_w,
                     bearing_capacity=7700.0)


@dataclass(frozen=True)
class TerrainPatch(Parameters):
    """A stretch ``x_start <= x < x_end`` of different soil (disabled by default).

    The damping ``c_z`` and the bearing capacity stay those of the base soil.
    """
    enabled: bool = param(False, "1", "assumption: no patch unless the scenario sets one",
                          doc="whether this patch is active")
    x_start: float = param(15.0, "m", "assumption: scenario value", doc="start of the patch")
    x_end: float = param(35.0, "m", "assumption: scenario value", doc="end of the patch (excluded)")
    k_p: float = param(59650.0, "N/m3", "P2 Table 1 (Sarawak); the scenario sets its own",
                       low=0.0, low_open=True, doc="underlying peat stiffness in the patch")
    m_m: float = param(7420.0, "N/m3", "P2 Table 1 (Sarawak); the scenario sets its own",
                       low=0.0, doc="surface mat stiffness in the patch")
    c: float = param(380.0, "Pa", "P2 Table 1 (Sarawak)", low=0.0, doc="cohesion in the patch")
    phi: float = param(20.0, "deg", "P2 Table 1 (Sarawak, as printed)", low=0.0, high=90.0,
                       high_open=True, doc="friction angle in the patch")
    K_w: float = param(0.0124, "m", "P2 Table 1 (Sarawak)", low=0.0, low_open=True,
                       doc="shear deformation modulus in the patch")

    def validate(self) -> None:
        if not self.x_end > self.x_start:
            raise ParameterError(f"{type(self).__name__}.x_end", self.x_end,
                                 f"greater than x_start = {self.x_start!r} m")


@dataclass(frozen=True)
class TerrainParams(Parameters):
    """Soil, track geometry, traction law and up to three soil patches."""
    soil: SoilParams = param(SARAWAK, "", "P2 Table 1 (Sarawak)", doc="base soil")
    B: float = param(0.254, "m", "P1 Table 1", low=0.0, low_open=True, doc="width of one track")
    L_YZ: float = param(1.00, "m", "P1 Table 1", low=0.0, low_open=True,
                        doc="track length on the ground between first road wheel and sprocket")
    theta: float = param(30.0, "deg", "assumption: not given; typical track approach angle",
                         low=0.0, high=90.0, low_open=True, high_open=True,
                         doc="approach angle of the track entry segment")
    R_rs: float = param(0.1, "m", "assumption: not given; must equal the vehicle's r_sprocket",
                        low=0.0, doc="rear sprocket radius")
    traction_law: int = param(0, "1", "P1 Eq. 5 (0); Janosi-Hanamoto alternative (1)",
                              choices=TRACTION_LAWS, doc="shear-displacement law of the traction")
    shear_transient: bool = param(True, "1", "Wong: shear stress follows the shear displacement j; "
                                  "j builds up while the track traverses the contact length",
                                  doc="true: traction from the transient shear displacement state j "
                                      "(steady state j = i L, P1 Eq. 5); false: memoryless Eq. 5 from "
                                      "the slip input")
    L_ac: float = param(0.80, "m", "P1 Table 1 (cushion plate 0.80 x 0.68 m; must equal the plenum's L_C_len)",
                        low=0.0, low_open=True, doc="length of the cushion plate (along the path)")
    B_ac: float = param(0.68, "m", "P1 Table 1 (cushion plate 0.80 x 0.68 m; must equal the plenum's B_C)",
                        low=0.0, low_open=True, doc="width of the cushion plate (across the path)")
    cushion_ground: int = param(1, "1", "P1 Eqs. 21-24 (the surface under the cushion yields to its pressure); "
                                "1 is the peat variant of Eq. 21 (model notes): Wong's law on the cushion footprint",
                                choices=CUSHION_GROUNDS,
                                doc="ground under the cushion: 0 rigid, 1 sinks under the cushion pressure")
    drag_law: int = param(0, "1", "P2 Eq. 9 (no contact, no drag): Coulomb friction on the plate's soil "
                          "contact load (0); P1 Eq. 8 as printed, on the whole cushion force (1)",
                          choices=DRAG_LAWS, doc="normal load of the cushion drag R_drag")
    patch1: TerrainPatch = param(TerrainPatch(), "", "assumption: disabled", doc="soil patch 1")
    patch2: TerrainPatch = param(TerrainPatch(), "", "assumption: disabled", doc="soil patch 2")
    patch3: TerrainPatch = param(TerrainPatch(), "", "assumption: disabled", doc="soil patch 3")

    @property
    def D_h(self) -> float:
        """Hydraulic diameter of one track [m] (P1 Eq. 6)."""
        return hydraulic_diameter(self.B, self.L_YZ)

    @property
    def D_hc(self) -> float:
        """Hydraulic diameter of the cushion plate [m] (P1 Eq. 6 form on 0.80 x 0.68 m: 0.735 m)."""
        return hydraulic_diameter(self.B_ac, self.L_ac)

    @property
    def A_ac(self) -> float:
        """Cushion plate (footprint) area L_ac B_ac [m2] (0.544 m2, P1 Table 1)."""
        return self.L_ac * self.B_ac

    def soil_at(self, x: float) -> tuple[float, float, float, float, float]:
        """``(k_p, m_m, c, phi, K_w)`` at position ``x``.

        The first enabled patch (1, 2, 3) with ``x_start <= x < x_end`` wins; else the base soil.
        """
        for patch in (self.patch1, self.patch2, self.patch3):
            if patch.enabled and patch.x_start <= x < patch.x_end:
                return patch.k_p, patch.m_m, patch.c, patch.phi, patch.K_w
        s = self.soil
        return s.k_p, s.m_m, s.c, s.phi, s.K_w


# --------------------------------------------------------------------------------------
# pure functions
# --------------------------------------------------------------------------------------
def hydraulic_diameter(B: float, L: float) -> float:
    """Hydraulic diameter of a rectangular contact patch (P1 Eq. 6, :math:`D_{htc}`).

    .. math:: D_h = \\frac{4 B L}{2 (L + B)}

    0.405 m for one track (B = 0.254 m, L = 1.00 m).
    """
    # P1 Eq. 6: D_htc = 4 B L / (2 (L + B))
    return 4.0 * B * L / (2.0 * (L + B))


def pressure(z, k_p: float, m_m: float, D_h: float):
    """Wong's muskeg pressure-sinkage law (P1 Eq. 6).

    .. math:: p = k_p z + \\frac{4 m_m}{D_h} z^2

    Parameters
    ----------
    z : float or array
        Sinkage [m] (>= 0 for a physical result).
    k_p, m_m : float
        Underlying peat and surface mat stiffness [N/m3].
    D_h : float
        Hydraulic diameter [m].

    Returns
    -------
    Pressure [Pa].
    """
    # P1 Eq. 6 (Wong): p = k_p z + 4 m_m z^2 / D_h
    return k_p * z + (4.0 * m_m / D_h) * z * z


def sinkage(p, k_p: float, m_m: float, D_h: float):
    """Sinkage under pressure ``p``: the + root of :func:`pressure` (P1 Eq. 6).

    .. math:: z = \\frac{2 p}{k_p + \\sqrt{k_p^2 + 16 m_m p / D_h}}

    (the + root of the quadratic, written without cancellation; also valid for m_m = 0).
    """
    a = 4.0 * m_m / D_h
    # P1 Eq. 6, + root of a z^2 + k_p z - p = 0, rationalised: z = 2p / (k_p + sqrt(k_p^2 + 4 a p))
    return 2.0 * p / (k_p + np.sqrt(k_p * k_p + 4.0 * a * p))


def compaction_resistance(z, B: float, k_p: float, m_m: float, D_h: float):
    """Compaction resistance of both tracks (P1 Eq. 6).

    .. math:: R_c = 2B\\left(\\frac{k_p z^2}{2} + \\frac{4 m_m z^3}{3 D_h}\\right)
              = 2B \\int_0^z p\\,dz

    Negative sinkage gives 0.
    """
    z = max(float(z), 0.0) if isinstance(z, (float, int)) else np.maximum(z, 0.0)
    # P1 Eq. 6: R_c = 2B (k_p z^2/2 + 4 m_m z^3 / (3 D_htc))
    return 2.0 * B * (0.5 * k_p * z * z + 4.0 * m_m * z ** 3 / (3.0 * D_h))


def _series(x, coeffs):
    out = np.zeros_like(x)
    for cf in reversed(coeffs):
        out = out * x + cf
    return out


def _series_scalar(x: float, coeffs) -> float:
    out = 0.0
    for cf in reversed(coeffs):
        out = out * x + cf
    return out


# 1 - (1+x) e^-x = sum_{n>=2} (-1)^n (n-1) x^n / n!; bracket = (e/x) * that
_PEAK_SERIES = [(-1) ** n * (n - 1) / math.factorial(n) for n in range(2, 10)]  # times x^(n-1)
# 1 - (1 - e^-x)/x = sum_{n>=1} (-1)^(n+1) x^n / (n+1)!
_JANOSI_SERIES = [(-1) ** (n + 1) / math.factorial(n + 1) for n in range(1, 10)]  # times x^n
_X_SMALL = 1e-2


def traction_bracket_peak(x):
    """Bracket of P1 Eq. 5: the peak-type shear law of peat integrated along the track.

    .. math::

        \\beta(x) = \\frac{e}{x} - \\left(1 + \\frac{1}{x}\\right) e^{1 - x}
                 = \\frac{e}{x}\\left(1 - (1 + x) e^{-x}\\right),\\qquad x = \\frac{i L}{K_w}

    Maximum 0.8112 at x = 1.793 (the notes print 0.8105); :math:`\\beta \\approx e x / 2` for small x (a series is used for
    x < 0.01, so x = 0 gives 0 without a division by zero).  Defined for x >= 0.
    """
    if isinstance(x, (float, int)):  # scalar fast path (the FMU's once-per-step call)
        x = float(x)
        if x < _X_SMALL:
            # series: e * (x/2 - x^2/3 + x^3/8 - ...)
            return math.e * x * _series_scalar(x, _PEAK_SERIES)
        # P1 Eq. 5 bracket: K_w/(iL) e - (1 + K_w/(iL)) exp(1 - iL/K_w)
        return (math.e / x) * (-math.expm1(-x) - x * math.exp(-x))
    x = np.asarray(x, dtype=float)
    small = x < _X_SMALL
    xs = np.where(small, 1.0, x)
    # P1 Eq. 5 bracket: K_w/(iL) e - (1 + K_w/(iL)) exp(1 - iL/K_w)
    full = (math.e / xs) * (-np.expm1(-xs) - xs * np.exp(-xs))
    # series: e * (x/2 - x^2/3 + x^3/8 - ...)
    ser = math.e * x * _series(x, _PEAK_SERIES)
    out = np.where(small, ser, full)
    return out if out.ndim else float(out)


def traction_bracket_janosi(x):
    """Janosi-Hanamoto bracket (alternative to P1 Eq. 5).

    .. math:: \\beta(x) = 1 - \\frac{1}{x}\\left(1 - e^{-x}\\right),\\qquad x = \\frac{i L}{K_w}

    0 at x = 0 (series x/2 - x^2/6 + ... for x < 0.01), tends to 1 for x -> infinity.
    """
    if isinstance(x, (float, int)):  # scalar fast path
        x = float(x)
        if x < _X_SMALL:
            return x * _series_scalar(x, _JANOSI_SERIES)
        # Janosi-Hanamoto: 1 - (K/(iL)) (1 - exp(-iL/K))
        return 1.0 + math.expm1(-x) / x
    x = np.asarray(x, dtype=float)
    small = x < _X_SMALL
    xs = np.where(small, 1.0, x)
    # Janosi-Hanamoto: 1 - (K/(iL)) (1 - exp(-iL/K))
    full = 1.0 + np.expm1(-xs) / xs
    ser = x * _series(x, _JANOSI_SERIES)
    out = np.where(small, ser, full)
    return out if out.ndim else float(out)


def traction_bracket(x, law: int = 0):
    """Bracket of the selected law: 0 peak-type (P1 Eq. 5), 1 Janosi-Hanamoto."""
    if law == 0:
        return traction_bracket_peak(x)
    if law == 1:
        return traction_bracket_janosi(x)
    raise ParameterError("TerrainParams.traction_law", law, "one of 0, 1")


def contact_length(z, L_YZ: float, theta: float, R_rs: float):
    """Track contact length including the entry segment (P1 Eq. 5).

    .. math:: L = L_{XY}\\cos\\theta + L_{YZ} + R_{rs}\\sin\\theta,\\qquad L_{XY} = z/\\sin\\theta

    ``theta`` in degrees; negative sinkage counts as 0 (then L = L_YZ + R_rs sin theta).
    """
    th = math.radians(theta)
    z = max(float(z), 0.0) if isinstance(z, (float, int)) else np.maximum(z, 0.0)
    # P1 Eq. 5: L_XY = z / sin(theta)
    L_XY = z / math.sin(th)
    # P1 Eq. 5: L = L_XY cos(theta) + L_YZ + R_rs sin(theta)
    return L_XY * math.cos(th) + L_YZ + R_rs * math.sin(th)


def track_area(z, B: float, L_YZ: float, theta: float, R_rs: float):
    """Contact area of both tracks (P1 Eq. 5): :math:`A_t = 2 B L(z)`."""
    # P1 Eq. 5: A_t = (L_XY cos theta + L_YZ + R_rs sin theta)(2B)
    return 2.0 * B * contact_length(z, L_YZ, theta, R_rs)


def internal_resistance(W_t, v):
    """Internal (running-gear) resistance of the tracks (P1 Eq. 7).

    .. math:: R_{in} = \\frac{W_t}{1000 g}\\,(222 + 3 v_{km/h}),\\qquad v_{km/h} = 3.6 |v|

    Parameters
    ----------
    W_t : float
        Load carried by the tracks, W - W_v(ac) [N] (negative counts as 0).
    v : float
        Ground speed [m/s] (its magnitude is used).
    """
    if isinstance(W_t, (float, int)) and isinstance(v, (float, int)):
        W_t, v = max(float(W_t), 0.0), abs(float(v))
    else:
        W_t, v = np.maximum(W_t, 0.0), np.abs(v)
    # P1 Eq. 7: R_in = (W - W_v(ac)) / (1000 g) * (222 + 3 v), v in km/h
    return W_t / (1000.0 * G) * (222.0 + 3.0 * 3.6 * v)


def cushion_drag(F_normal, phi: float):
    """Sliding drag of the cushion plate: Coulomb friction :math:`R_{drag} = N \\tan\\varphi` [N].

    ``F_normal`` is the normal load of the sliding contact [N] (negative counts as 0), ``phi`` in
    degrees.  P1 Eq. 8 as printed takes :math:`N = p'_o A_C`, the whole cushion force; the terrain
    (``drag_law = 0``, P2 Eq. 9: no contact, no drag) passes the plate's soil-contact load
    :func:`plate_contact` ``F_plate_soil``, which is 0 while the plate hovers.
    """
    F = max(float(F_normal), 0.0) if isinstance(F_normal, (float, int)) else np.maximum(F_normal, 0.0)
    # P1 Eq. 8 (with N = p'_o A_C as printed; P2 Eq. 9: N = the contact load): R_drag = N tan(phi)
    return F * math.tan(math.radians(phi))


def cushion_ground_sinkage(p_cushion, k_p: float, m_m: float, D_hc: float, mode: int = 1):
    """Sinkage of the ground surface under the cushion pressure alone (quasi-static) [m].

    mode 1 (default): the cushion footprint is a uniformly loaded plate on peat, Wong's law
    with the cushion's hydraulic diameter: :math:`z_g = p^{-1}(p_{cushion})`, the + root of
    :math:`p_{cushion} = k_p z_g + 4 m_m z_g^2 / D_{hc}` (:func:`sinkage`).  This is the
    peat variant of P1 Eq. 21 (model notes): its tangent stiffness is
    :math:`k_F = A_C (k_p + 8 m_m z_g / D_{hc})` in place of :math:`\\rho_w g A` (Eqs. 22-23
    then put it in series with the cushion spring).  mode 0: rigid ground, :math:`z_g = 0`.
    Negative pressure counts as 0.
    """
    if mode == 0:
        return 0.0 if isinstance(p_cushion, (float, int)) else np.zeros_like(np.asarray(p_cushion, dtype=float))
    if mode != 1:
        raise ParameterError("TerrainParams.cushion_ground", mode, "one of 0, 1")
    pc = max(float(p_cushion), 0.0) if isinstance(p_cushion, (float, int)) else np.maximum(p_cushion, 0.0)
    # P1 Eq. 21, peat variant: the ground under the cushion sinks as a plate of the cushion's
    # footprint under p_cushion (Eq. 6 law, D_hc of the plate): z_g = p^-1(p_cushion)
    return sinkage(pc, k_p, m_m, D_hc)


def plate_contact(plate_clearance, p_cushion, k_p: float, m_m: float, D_hc: float, A_ac: float,
                  mode: int = 1):
    """Cushion plate against the ground: ``(F_plate_soil, gap, z_g, depth)``.

    ``plate_clearance`` g_0 is the height of the plate/skirt bottom above the *undisturbed*
    surface (the vehicle's H0 - z + s; < 0 below it); ``p_cushion`` the gauge cushion pressure.

    .. math::

        z_g &= z_g(p_{cushion}) \\quad\\text{(ground under the air alone, } p(z_g) = p_{cushion})\\\\
        g &= g_0 + z_g \\quad\\text{(gap above the deformed ground: the plenum's plate gap)}\\\\
        d &= \\max(-g_0, z_g) \\quad\\text{(depth of the ground surface under the footprint)}\\\\
        F_{plate,soil} &= A_{ac}\\,\\big(p(d) - p(z_g)\\big) \\;\\ge 0

    The footprint's soil carries the air pressure everywhere under the cushion; where the
    plate/skirt bottom reaches below the air-loaded surface (g < 0) it presses the soil down to
    its own depth d, and the soil's Wong pressure p(d) (P1 Eq. 6 on the plate's hydraulic
    diameter) exceeds the air pressure by what the plate carries: P2 Eqs. 3-5,
    :math:`W_{v(ac)} = (P' - P) A_{BC}` read for the plate.  Continuous at g = 0 (0 there,
    as while hovering); with the rigid ground (mode 0) z_g = 0 and
    :math:`F = A_{ac}\\,p(\\max(-g_0, 0))`.  ``depth`` d is the rut the cushion footprint leaves.
    Scalars only.
    """
    g0 = float(plate_clearance)
    pc = max(float(p_cushion), 0.0)
    z_g = float(cushion_ground_sinkage(pc, k_p, m_m, D_hc, mode))
    # gap above the air-loaded ground surface (the surface the plenum's leakage sees)
    gap = g0 + z_g
    if gap >= 0.0:
        return 0.0, gap, z_g, z_g
    depth = -g0
    # P2 Eqs. 3-5 read for the plate: F = (p(d) - p(z_g)) A_ac, p the Wong law (P1 Eq. 6, D_hc)
    F = A_ac * (float(pressure(depth, k_p, m_m, D_hc)) - float(pressure(z_g, k_p, m_m, D_hc)))
    return max(F, 0.0), gap, z_g, depth


def plate_compaction_resistance(z_g: float, depth: float, B_ac: float, k_p: float, m_m: float,
                                D_hc: float) -> float:
    """Compaction (bulldozing) resistance of the cushion plate in contact [N].

    P1 Eq. 6 for one plate of width B_ac: the work per unit travel of pressing the soil from the
    air-loaded surface z_g down to the plate's depth d,

    .. math:: R_{c,plate} = B_{ac} \\int_{z_g}^{d} p\\,dz
              = B_{ac}\\left[\\frac{k_p z^2}{2} + \\frac{4 m_m z^3}{3 D_{hc}}\\right]_{z_g}^{d}

    0 for d <= z_g (hovering: P2 Eq. 9, the air cushion passes over the surface without a
    plate rut; the depression z_g under the air alone is not charged, see docs/models/terrain.md).
    """
    if depth <= z_g:
        return 0.0

    def prim(z: float) -> float:
        return 0.5 * k_p * z * z + 4.0 * m_m * z ** 3 / (3.0 * D_hc)

    # P1 Eq. 6 form on the plate: R = B_ac int_{z_g}^{d} p dz
    return B_ac * (prim(depth) - prim(max(z_g, 0.0)))


def vehicle_ground_pressure(W: float, A_t: float = 0.508, A_C: float = 0.544) -> float:
    """Mean ground pressure of the whole vehicle, W / (A_t + A_C) [Pa] (P1/P2 text).

    3.26 kPa for W = 3433.5 N and 2.33 kPa for 2450 N on 1.052 m2.
    """
    # P1/P2 text: nominal ground pressure over the total contact area (tracks + cushion)
    return W / (A_t + A_C)


def gross_traction(slip, shear_cap, L, K_w: float, law: int = 0):
    """Gross traction of both tracks (P1 Eq. 5 without "+R_drag"), odd in the slip.

    .. math:: F_t = \\operatorname{sgn}(i)\\,(A_t c + W_t\\tan\\varphi)\\,\\beta(|i| L / K_w)
    """
    if isinstance(slip, (float, int)) and isinstance(shear_cap, (float, int)) and isinstance(L, (float, int)):
        slip = float(slip)
        if math.isnan(slip):
            return math.nan
        sgn = (slip > 0.0) - (slip < 0.0)
        # P1 Eq. 5 with x = i L / K_w; sgn(i) makes braking (i < 0) give a retarding force
        return sgn * shear_cap * traction_bracket(abs(slip) * L / K_w, law)
    # P1 Eq. 5 with x = i L / K_w; sgn(i) makes braking (i < 0) give a retarding force
    return np.sign(slip) * shear_cap * traction_bracket(np.abs(slip) * L / K_w, law)


def static_track_sinkage(W_t: float, B: float = 0.254, L_YZ: float = 1.0, theta: float = 30.0,
                         R_rs: float = 0.1, k_p: float = SARAWAK.k_p, m_m: float = SARAWAK.m_m,
                         D_h: float | None = None) -> float:
    """Sinkage at which the tracks carry ``W_t`` at rest: solves :math:`A_t(z) p(z) = W_t`.

    Defaults: the default terrain (Sarawak, one-track D_h from B and L_YZ).  Used for initial
    conditions and validation.  0.0856 m for W_t = 3433.5 N on Sarawak with the entry segment
    (0.1007 m if the contact area were fixed at 2 B L_YZ = 0.508 m2).

    Raises
    ------
    ModelError
        If ``W_t`` is negative or not finite.
    """
    if not (math.isfinite(W_t) and W_t >= 0.0):
        raise ModelError(f"static_track_sinkage: load must be finite and >= 0, got {W_t!r}")
    if W_t == 0.0:
        return 0.0
    if D_h is None:
        D_h = hydraulic_diameter(B, L_YZ)

    def residual(z):
        return float(track_area(z, B, L_YZ, theta, R_rs) * pressure(z, k_p, m_m, D_h)) - W_t

    # upper bracket: the sinkage under W_t spread over the smallest area (A_t(0))
    hi = float(sinkage(W_t / float(track_area(0.0, B, L_YZ, theta, R_rs)), k_p, m_m, D_h))
    return brentq(residual, 0.0, hi * (1.0 + 1e-9) + 1e-15, xtol=1e-15, rtol=4 * np.finfo(float).eps,
                  maxiter=200)


# --------------------------------------------------------------------------------------
# subsystem
# --------------------------------------------------------------------------------------
class Terrain(Subsystem):
    """Track-terrain and cushion-terrain interaction on peat.

    The only state is the shear displacement ``j`` of the soil at the rear of the
    track contact.  A track element enters the contact at the front and is sheared at
    the slip velocity :math:`v_{track} - v` while it travels the contact length ``L`` at
    the track speed, so

    .. math:: \\dot j = (v_{track} - v) - \\frac{|v_{track}|}{L} j ,

    whose steady state is :math:`j = i L` with :math:`i = 1 - v / v_{track}`: P1 Eq. 5
    evaluated with :math:`i L / K_w = j / K_w`.  In transients (a start from rest, a
    change of slip) the shear takes the time :math:`L / |v_{track}|` to develop, as in
    Wong's shear-displacement theory; this also removes the stiff algebraic coupling
    between slip and traction at low speed that makes an explicit co-simulation spin
    the tracks out (with ``shear_transient = False`` the memoryless Eq. 5 is used).

    Inputs: ``x, z, z_dot, slip, v, F_cushion, v_track, plate_clearance``.  Outputs: ground forces
    (tracks and cushion plate), resistances (magnitudes, >= 0), contact geometry, the ground under
    the cushion and the local soil.  See docs/models/terrain.md.

    Cushion plate (issue 16): the ground under the cushion sinks by :math:`z_g = p^{-1}(p_c)` under
    the cushion pressure (P1 Eq. 21, peat variant); a plate below that surface carries
    :math:`F_{plate,soil} = A_{ac}(p(d) - p(z_g))`, :math:`d = -g_0` (P2 Eqs. 3-5), with the drag
    :math:`R_{drag} = F_{plate,soil}\\tan\\varphi` (P2 Eq. 9) and the compaction
    :math:`B_{ac}\\int_{z_g}^{d} p\\,dz` (P1 Eq. 6 on the plate).

    .. math::

        F_{support} &= \\max\\!\\left(0,\\ A_t(z) p(z) + c_z \\dot z\\right)\\ (z > 0),\\ 0\\ (z \\le 0) \\\\
        F_{traction} &= \\operatorname{sgn}(i)(A_t c + F_{support}\\tan\\varphi)\\,\\beta(|i|L/K_w)
            \\quad \\text{(P1 Eq. 5)} \\\\
        R_{motion} &= R_c + R_{in} + R_{drag} + R_{c,plate} \\quad \\text{(P1 Eqs. 6-9)}
    """

    params_class = TerrainParams
    states = (Signal("j", "m", "soil shear displacement at the rear of the track contact"),)
    inputs = (
        Signal("x", "m", "vehicle position along the path (selects the soil patch)"),
        Signal("z", "m", "track sinkage, positive down"),
        Signal("z_dot", "m/s", "sinkage rate"),
        Signal("slip", "1", "track slip i (negative when braking)"),
        Signal("v", "m/s", "ground speed"),
        Signal("F_cushion", "N", "cushion force on the ground p'_o A_C"),
        Signal("v_track", "m/s", "track speed r omega of the sprockets"),
        Signal("plate_clearance", "m", "height of the cushion plate/skirt bottom above the undisturbed "
               "surface (the vehicle's H0 - z + s; < 0 below it)", 1.0),
    )
    outputs = (
        Signal("F_traction", "N", "gross tractive effort of both tracks (P1 Eq. 5, no +R_drag)"),
        Signal("F_support", "N", "vertical ground force on the tracks, W_t"),
        Signal("R_c", "N", "compaction resistance (P1 Eq. 6)"),
        Signal("R_in", "N", "internal resistance (P1 Eq. 7)"),
        Signal("R_drag", "N", "cushion drag tan(phi) x plate contact load (P1 Eq. 8, P2 Eq. 9)"),
        Signal("R_motion", "N", "total motion resistance R_c + R_in + R_drag + R_c_plate (P1 Eq. 9)"),
        Signal("p_ground", "Pa", "track ground pressure p(z) (Wong)"),
        Signal("contact_length", "m", "track contact length L incl. entry segment (P1 Eq. 5)"),
        Signal("A_t", "m2", "contact area of both tracks 2 B L"),
        Signal("shear_cap", "N", "shear capacity A_t c + W_t tan(phi)"),
        Signal("k_p_local", "N/m3", "underlying peat stiffness at x"),
        Signal("m_m_local", "N/m3", "surface mat stiffness at x"),
        Signal("phi_local", "deg", "friction angle at x"),
        Signal("c_local", "Pa", "cohesion at x"),
        Signal("K_w_local", "m", "shear deformation modulus at x"),
        Signal("j", "m", "soil shear displacement at the rear of the contact (state)"),
        Signal("slip_effective", "1", "developed slip j / L that the traction sees"),
        Signal("F_plate_soil", "N", "soil reaction on the cushion plate A_ac (p(d) - p(z_g)) (0 hovering)"),
        Signal("R_c_plate", "N", "compaction resistance of the plate in contact (P1 Eq. 6 on the plate)"),
        Signal("plate_gap", "m", "gap between plate/skirt bottom and the ground under the cushion "
               "g0 + z_g (the plenum's leakage gap input; < 0 in contact)"),
        Signal("z_ground_cushion", "m", "sinkage of the ground under the cushion pressure alone z_g "
               "(P1 Eq. 21, peat variant)"),
        Signal("cushion_rut_depth", "m", "depth of the ground surface under the cushion footprint max(-g0, z_g)"),
        Signal("ground_k_p", "N/m3", "k_p of the ground under the cushion for the plenum's gap (0: rigid, "
               "cushion_ground 0)"),
        Signal("ground_m_m", "N/m3", "m_m of the ground under the cushion for the plenum's gap"),
    )
    feedthrough = {
        "F_traction": ("x", "z", "z_dot", "slip"),
        "F_support": ("x", "z", "z_dot"),
        "R_c": ("x", "z"),
        "R_in": ("x", "z", "z_dot", "v"),
        "R_drag": ("x", "F_cushion", "plate_clearance"),
        "R_motion": ("x", "z", "z_dot", "v", "F_cushion", "plate_clearance"),
        "p_ground": ("x", "z"),
        "contact_length": ("z",),
        "A_t": ("z",),
        "shear_cap": ("x", "z", "z_dot"),
        "k_p_local": ("x",),
        "m_m_local": ("x",),
        "phi_local": ("x",),
        "c_local": ("x",),
        "K_w_local": ("x",),
        "slip_effective": ("z", "slip"),  # z: transient mode; slip: memoryless mode
        "F_plate_soil": ("x", "F_cushion", "plate_clearance"),
        "R_c_plate": ("x", "F_cushion", "plate_clearance"),
        "plate_gap": ("x", "F_cushion", "plate_clearance"),
        "z_ground_cushion": ("x", "F_cushion"),
        "cushion_rut_depth": ("x", "F_cushion", "plate_clearance"),
        "ground_k_p": ("x",),
        "ground_m_m": ("x",),
    }
    #: the shear state relaxes with L/|v_track| >= 0.3 s (|lambda| <= 3.3 1/s; 2.4 1/s
    #: measured on the default run): RK4 at 10 ms has |lambda| dt <= 0.033
    max_step = 1e-2
    scalar_state = True  # derivatives index x and u element-wise

    def __init__(self, params: TerrainParams | None = None):
        super().__init__(params)
        self._D_h = self.params.D_h
        self._D_hc = self.params.D_hc
        self._A_ac = self.params.A_ac

    def derivatives(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        if not self.params.shear_transient:
            return np.zeros(1)
        z, v, v_track = float(u[1]), float(u[4]), float(u[6])
        L = float(contact_length(z, self.params.L_YZ, self.params.theta, self.params.R_rs))
        # shear displacement: dj/dt = (v_track - v) - |v_track| j / L  (steady state j = i L)
        return np.array([(v_track - v) - abs(v_track) * float(x[0]) / L])

    def outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        pos, z, z_dot, slip, v, F_cushion, _v_track, clearance = (float(val) for val in u)
        k_p, m_m, c, phi, K_w = p.soil_at(pos)
        L = float(contact_length(z, p.L_YZ, p.theta, p.R_rs))
        A_t = 2.0 * p.B * L
        zc = max(z, 0.0)
        p_ground = float(pressure(zc, k_p, m_m, self._D_h))
        if z > 0.0:
            # vertical ground force: Wong pressure on the contact area plus soil damping, >= 0
            F_support = max(0.0, A_t * p_ground + p.soil.c_z * z_dot)
            A_shear = A_t
        else:
            F_support = 0.0  # track out of contact
            A_shear = 0.0
        W_t = F_support
        # shear capacity (P1 Eq. 5 prefactor): A_t c + W_t tan(phi)
        shear_cap = A_shear * c + W_t * math.tan(math.radians(phi))
        # P1 Eq. 5 (gross, both tracks): F_t = sgn(i) cap * bracket(|i| L / K_w)
        if p.shear_transient:
            # developed slip seen by the soil: j / L (= i in steady state)
            slip_eff = float(x[0]) / L
        else:
            slip_eff = slip
        F_traction = float(gross_traction(slip_eff, shear_cap, L, K_w, p.traction_law))
        # P1 Eq. 6: compaction resistance
        R_c = float(compaction_resistance(zc, p.B, k_p, m_m, self._D_h))
        # P1 Eq. 7: internal resistance with the track load W_t = W - W_v(ac)
        R_in = float(internal_resistance(W_t, v))
        # cushion plate against the ground under the cushion (P1 Eq. 21 peat variant, P2 Eqs. 3-5):
        # z_g = p^-1(p_c), gap = g0 + z_g, F_plate_soil = A_ac (p(max(-g0, z_g)) - p(z_g))
        p_c = max(F_cushion, 0.0) / self._A_ac
        F_plate_soil, plate_gap, z_g, depth = plate_contact(clearance, p_c, k_p, m_m, self._D_hc, self._A_ac,
                                                            p.cushion_ground)
        # P1 Eq. 6 on the plate (width B_ac): R_c,plate = B_ac int_{z_g}^{d} p dz
        R_c_plate = plate_compaction_resistance(z_g, depth, p.B_ac, k_p, m_m, self._D_hc)
        # P1 Eq. 8 / P2 Eq. 9: R_drag = N tan(phi), N = the plate's contact load (0 hovering) or,
        # drag_law 1, the whole cushion force p'_o A_C as printed
        R_drag = float(cushion_drag(F_plate_soil if p.drag_law == 0 else F_cushion, phi))
        # P1 Eq. 9: R_t = R_c + R_in + R_drag, plus the plate's compaction resistance
        R_motion = R_c + R_in + R_drag + R_c_plate
        return np.array([F_traction, F_support, R_c, R_in, R_drag, R_motion, p_ground, L, A_t,
                         shear_cap, k_p, m_m, phi, c, K_w, float(x[0]), slip_eff,
                         F_plate_soil, R_c_plate, plate_gap, z_g, depth,
                         k_p if p.cushion_ground == 1 else 0.0, m_m if p.cushion_ground == 1 else 0.0])
