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
:math:`R_t = R_c + R_{in} + R_{drag}` (P1 Eqs. 6-9).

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
    "static_track_sinkage", "vehicle_ground_pressure", "gross_traction",
]

#: gravitational acceleration [m/s2]; 3433.5 N / 9.81 = 350 kg (P1 Table 1)
G = 9.81

#: peak of the P1 Eq. 5 bracket (for documentation; the tests recompute it)
PEAK_BRACKET_MAX = 0.8112
PEAK_BRACKET_ARGMAX = 1.793

TRACTION_LAWS = {0: "peak-type, P1 Eq. 5", 1: "Janosi-Hanamoto"}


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
#: P1 Table 1 k_p, m_m; P1 gives no shear data, so c, phi, K_w are Sepang's (P2 Table 1);
#: bearing capacity 7.7 kN/m2 (P1 text, the terrain P1 studies)
P1_SOIL = SoilParams(k_p=171540.0, m_m=13590.0, c=780.0, phi=12.64, K_w=0.00635,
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
    patch1: TerrainPatch = param(TerrainPatch(), "", "assumption: disabled", doc="soil patch 1")
    patch2: TerrainPatch = param(TerrainPatch(), "", "assumption: disabled", doc="soil patch 2")
    patch3: TerrainPatch = param(TerrainPatch(), "", "assumption: disabled", doc="soil patch 3")

    @property
    def D_h(self) -> float:
        """Hydraulic diameter of one track [m] (P1 Eq. 6)."""
        return hydraulic_diameter(self.B, self.L_YZ)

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


def cushion_drag(F_cushion, phi: float):
    """Sliding drag of the cushion plate (P1 Eq. 8): :math:`R_{drag} = p'_o A_C \\tan\\varphi`.

    ``F_cushion`` = p'_o A_C [N] (negative counts as 0), ``phi`` in degrees.
    """
    F = max(float(F_cushion), 0.0) if isinstance(F_cushion, (float, int)) else np.maximum(F_cushion, 0.0)
    # P1 Eq. 8: R_drag = p'_o A_C tan(phi)
    return F * math.tan(math.radians(phi))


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

    Inputs: ``x, z, z_dot, slip, v, F_cushion``.  Outputs: ground forces, resistances
    (magnitudes, >= 0), contact geometry and the local soil.  See docs/models/terrain.md.

    .. math::

        F_{support} &= \\max\\!\\left(0,\\ A_t(z) p(z) + c_z \\dot z\\right)\\ (z > 0),\\ 0\\ (z \\le 0) \\\\
        F_{traction} &= \\operatorname{sgn}(i)(A_t c + F_{support}\\tan\\varphi)\\,\\beta(|i|L/K_w)
            \\quad \\text{(P1 Eq. 5)} \\\\
        R_{motion} &= R_c + R_{in} + R_{drag} \\quad \\text{(P1 Eqs. 6-9)}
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
    )
    outputs = (
        Signal("F_traction", "N", "gross tractive effort of both tracks (P1 Eq. 5, no +R_drag)"),
        Signal("F_support", "N", "vertical ground force on the tracks, W_t"),
        Signal("R_c", "N", "compaction resistance (P1 Eq. 6)"),
        Signal("R_in", "N", "internal resistance (P1 Eq. 7)"),
        Signal("R_drag", "N", "cushion drag (P1 Eq. 8)"),
        Signal("R_motion", "N", "total motion resistance R_c + R_in + R_drag (P1 Eq. 9)"),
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
    )
    feedthrough = {
        "F_traction": ("x", "z", "z_dot", "slip"),
        "F_support": ("x", "z", "z_dot"),
        "R_c": ("x", "z"),
        "R_in": ("x", "z", "z_dot", "v"),
        "R_drag": ("x", "F_cushion"),
        "R_motion": ("x", "z", "z_dot", "v", "F_cushion"),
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
    }
    #: the shear state relaxes with L/|v_track| >= 0.3 s (|lambda| <= 3.3 1/s; 2.4 1/s
    #: measured on the default run): RK4 at 10 ms has |lambda| dt <= 0.033
    max_step = 1e-2
    scalar_state = True  # derivatives index x and u element-wise

    def __init__(self, params: TerrainParams | None = None):
        super().__init__(params)
        self._D_h = self.params.D_h

    def derivatives(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        if not self.params.shear_transient:
            return np.zeros(1)
        z, v, v_track = float(u[1]), float(u[4]), float(u[6])
        L = float(contact_length(z, self.params.L_YZ, self.params.theta, self.params.R_rs))
        # shear displacement: dj/dt = (v_track - v) - |v_track| j / L  (steady state j = i L)
        return np.array([(v_track - v) - abs(v_track) * float(x[0]) / L])

    def outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        pos, z, z_dot, slip, v, F_cushion, _v_track = (float(val) for val in u)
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
        # P1 Eq. 8: cushion drag
        R_drag = float(cushion_drag(F_cushion, phi))
        # P1 Eq. 9: R_t = R_c + R_in + R_drag
        R_motion = R_c + R_in + R_drag
        return np.array([F_traction, F_support, R_c, R_in, R_drag, R_motion, p_ground, L, A_t,
                         shear_cap, k_p, m_m, phi, c, K_w, float(x[0]), slip_eff])
