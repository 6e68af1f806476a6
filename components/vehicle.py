"""Longitudinal and heave dynamics of the vehicle body with the sprung cushion plate (P1 Eqs. 1-4, 10; P2 Eq. 14).

States: position ``x``, speed ``v``, sinkage ``z`` (positive down), sinkage rate ``w``
and the compression ``s`` of the four cushion-plate springs.

.. math::

    M \\dot v &= F_{traction} + T_{prop} - R_{motion}\\,\\sigma(v)
        \\quad\\text{(P1 Eq. 4, corrected: no } 2F_t\\text{)} \\\\
    M \\dot w &= W - F_{support} - F_{plate},\\qquad F_{plate} = 4(k_s s + c_s \\dot s) = F_{lift} + F_{plate,soil}
        \\quad\\text{(P1 Eq. 10 / P2 Eq. 14, massless plate)} \\\\
    \\dot s &= \\frac{F_{lift} + F_{plate,soil} - 4 k_s s}{4 c_s}

with :math:`M = W/g` and the stick-slip regularised sign (resistance opposes the motion,
never drives it, and holds a vehicle at rest while the drive is smaller than it)

.. math::

    \\sigma(v) = \\operatorname{clip}\\!\\left(\\frac{F_{traction} + T_{prop}}{R_{motion}}
        + \\frac{v}{v_\\varepsilon},\\ -1,\\ 1\\right).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._params import Parameters, param
from ._subsystem import Signal, Subsystem
from .errors import ParameterError
from .terrain import G

__all__ = ["VehicleParams", "VehicleBody", "slip_ratio", "resistance_sign", "axle_loads"]


@dataclass(frozen=True)
class VehicleParams(Parameters):
    """Mass, geometry, cushion-plate suspension and initial state of the vehicle."""
    W: float = param(3433.5, "N", "P1 Table 1 (loaded; 350 kg with g = 9.81)", low=0.0, low_open=True,
                     doc="total weight")
    M_t: float = param(25.0, "kg", "assumption: not given; rubber track of a 350 kg vehicle",
                       low=0.0, doc="mass of one track")
    h_b: float = param(0.40, "m", "assumption: not given", low=0.0, doc="CG height of the body")
    h_t: float = param(0.15, "m", "assumption: not given (about the road-wheel axis)", low=0.0,
                       doc="CG height of a track")
    a: float = param(0.5, "m", "assumption: CG mid-track, a = L_YZ/2 (model notes)", low=0.0,
                     low_open=True, doc="first road wheel to body CG")
    b: float = param(0.5, "m", "assumption: CG mid-track, b = L_YZ/2 (model notes)", low=0.0,
                     low_open=True, doc="rear sprocket to body CG")
    a_prime: float = param(0.0, "m", "assumption: cushion force acts under the CG (model notes)",
                           doc="cushion force point to body CG (a' of P1 Eqs. 1-2)")
    r_sprocket: float = param(0.1, "m", "assumption: not given; must equal terrain R_rs", low=0.0,
                              low_open=True, doc="sprocket radius")
    k_s: float = param(20000.0, "N/m", "assumption: not given; 1.5 kN cushion load compresses "
                       "the 4 springs by about 19 mm", low=0.0, low_open=True,
                       doc="stiffness of ONE of the 4 cushion-plate springs (P2 Eq. 14)")
    c_s: float = param(1000.0, "N.s/m", "assumption: not given; plate time constant c_s/k_s = 0.05 s",
                       low=0.0, low_open=True, doc="damping of ONE of the 4 cushion-plate dampers")
    H0: float = param(0.070, "m", "P1/P2 text: cushion takes load at 70 mm sinkage", low=0.0,
                      doc="plate clearance at zero sinkage and zero spring compression")
    v_eps: float = param(0.05, "m/s", "assumption: regularisation, small against 2.78 m/s",
                         low=0.0, low_open=True, doc="regularisation speed of slip and resistance")
    x0: float = param(0.0, "m", "assumption: start of the path", doc="initial position")
    v0: float = param(0.0, "m/s", "assumption: start at rest", doc="initial speed")
    z0: float = param(0.08557091924636, "m", "terrain.static_track_sinkage(3433.5 N) on the default "
                      "terrain (Sarawak, theta 30 deg, R_rs 0.1 m): at rest without cushion",
                      doc="initial sinkage")
    s0: float = param(0.0, "m", "assumption: springs relaxed", doc="initial spring compression")

    @property
    def M(self) -> float:
        """Total mass W/g [kg]."""
        return self.W / G

    @property
    def M_b(self) -> float:
        """Body mass M - 2 M_t [kg] (P1 Eqs. 1-2)."""
        return self.M - 2.0 * self.M_t

    @property
    def L_YZ(self) -> float:
        """Wheel base a + b [m] (must equal the terrain L_YZ)."""
        return self.a + self.b

    def validate(self) -> None:
        name = type(self).__name__
        if not self.M_b > 0.0:
            raise ParameterError(f"{name}.M_t", self.M_t, f"less than W/(2g) = {self.M / 2:g} kg")
        if not -self.b <= self.a_prime <= self.a:
            raise ParameterError(f"{name}.a_prime", self.a_prime,
                                 f"[-b, a] = [{-self.b:g}, {self.a:g}] m (cushion force between the axles)")


def slip_ratio(v_track, v, v_eps: float):
    """Regularised track slip.

    .. math:: i = \\frac{r\\omega - v}{\\max(|r\\omega|, |v|, v_\\varepsilon)}

    = 1 - v/(r omega) when driving (r omega >= v > 0), r omega / v - 1 when skidding.
    """
    # slip i = 1 - v/(r omega), regularised for standstill and braking
    return (v_track - v) / max(abs(v_track), abs(v), v_eps)


def resistance_sign(F_drive: float, R: float, v: float, v_eps: float) -> float:
    """Stick-slip regularised sign of the motion resistance.

    .. math:: \\sigma = \\operatorname{clip}(F_{drive}/R + v/v_\\varepsilon, -1, 1)

    For |v| large, sigma = sgn(v) (Coulomb); at rest with |F_drive| <= R, sigma R = F_drive
    (the resistance cancels the drive: the vehicle stays at rest); near rest the
    resistance relaxes v to 0 with time constant M v_eps / R.  R = 0 gives 0.
    """
    if R <= 0.0:
        return 0.0
    return min(1.0, max(-1.0, F_drive / R + v / v_eps))


def axle_loads(p: VehicleParams, a_x: float, F_c: float) -> tuple[float, float]:
    """Front and rear ground contact forces per side, P1 Eqs. 1-2.

    .. math::

        F_{zf} &= \\frac{1}{2L_{YZ}}\\left[M_b g b - M_b a_x h_b - 2M_t a_x h_t + M_t g L_{YZ} - F_c(a'+b)\\right] \\\\
        F_{zr} &= \\frac{1}{2L_{YZ}}\\left[M_b g a + M_b a_x h_b + 2M_t a_x h_t + M_t g L_{YZ} - F_c(a-a')\\right]

    so that 2(F_zf + F_zr) = W - F_c.
    """
    L, Mb, Mt = p.L_YZ, p.M_b, p.M_t
    # P1 Eq. 1
    F_zf = (Mb * G * p.b - Mb * a_x * p.h_b - 2.0 * Mt * a_x * p.h_t + Mt * G * L
            - F_c * (p.a_prime + p.b)) / (2.0 * L)
    # P1 Eq. 2
    F_zr = (Mb * G * p.a + Mb * a_x * p.h_b + 2.0 * Mt * a_x * p.h_t + Mt * G * L
            - F_c * (p.a - p.a_prime)) / (2.0 * L)
    return F_zf, F_zr


class VehicleBody(Subsystem):
    """Rigid vehicle body: longitudinal motion and heave, with the sprung cushion plate.

    See the module docstring and docs/models/vehicle.md.
    """

    params_class = VehicleParams
    states = (
        Signal("x", "m", "position"),
        Signal("v", "m/s", "ground speed"),
        Signal("z", "m", "sinkage, positive down"),
        Signal("w", "m/s", "sinkage rate dz/dt"),
        Signal("s", "m", "compression of the cushion-plate springs"),
    )
    inputs = (
        Signal("F_traction", "N", "gross tractive effort of both tracks"),
        Signal("R_motion", "N", "total motion resistance magnitude (>= 0)"),
        Signal("T_prop", "N", "propeller thrust"),
        Signal("F_support", "N", "vertical ground force on the tracks"),
        Signal("F_lift", "N", "cushion lift on the plate"),
        Signal("omega_sprocket", "rad/s", "sprocket speed"),
        Signal("F_plate_soil", "N", "soil reaction on the cushion plate (terrain; 0 while it hovers)"),
    )
    outputs = (
        Signal("x", "m", "position"),
        Signal("v", "m/s", "ground speed"),
        Signal("a_x", "m/s2", "longitudinal acceleration"),
        Signal("z", "m", "sinkage, positive down"),
        Signal("z_dot", "m/s", "sinkage rate"),
        Signal("s", "m", "compression of the cushion-plate springs"),
        Signal("slip", "1", "track slip (r omega - v) / max(abs(r omega), abs(v), v_eps)"),
        Signal("v_track", "m/s", "track speed r omega"),
        Signal("plate_clearance", "m", "height of the plate/skirt bottom above the undisturbed surface H0 - z + s"),
        Signal("plate_gap_rate", "m/s", "rate of the plate clearance -w + ds/dt (the cushion volume change)"),
        Signal("F_plate", "N", "force the 4 springs/dampers pass to the body (= F_lift + F_plate_soil)"),
        Signal("load_ratio", "1", "load distribution ratio F_plate / W: the cushion unit's share (P1 Eq. 3)"),
        Signal("F_zf", "N", "front ground contact force per side (P1 Eq. 1)"),
        Signal("F_zr", "N", "rear ground contact force per side (P1 Eq. 2)"),
        Signal("R_applied", "N", "resistance force actually applied, R_motion sigma(v)"),
    )
    feedthrough = {
        "a_x": ("F_traction", "R_motion", "T_prop"),
        "slip": ("omega_sprocket",),
        "v_track": ("omega_sprocket",),
        "plate_gap_rate": ("F_lift", "F_plate_soil"),
        "F_plate": ("F_lift", "F_plate_soil"),
        "load_ratio": ("F_lift", "F_plate_soil"),
        "F_zf": ("F_traction", "R_motion", "T_prop", "F_lift", "F_plate_soil"),
        "F_zr": ("F_traction", "R_motion", "T_prop", "F_lift", "F_plate_soil"),
        "R_applied": ("F_traction", "R_motion", "T_prop"),
    }
    #: own-state eigenvalues with the inputs held: -k_s/c_s = -20 1/s (plate) and, near
    #: rest, -R/(M v_eps) (stick regularisation, > -60 1/s for R < 1 kN): RK4 at 10 ms has
    #: |lambda| dt <= 0.6 (stability limit 2.78)
    max_step = 1e-2
    scalar_state = True  # derivatives index x and u element-wise

    def initial_state(self) -> np.ndarray:
        p = self.params
        return np.array([p.x0, p.v0, p.z0, 0.0, p.s0])

    def _rates(self, x: np.ndarray, u: np.ndarray) -> tuple[float, float, float, float]:
        """(a_x, applied resistance, dw/dt, ds/dt)."""
        p = self.params
        v, s = x[1], x[4]
        F_traction, R_motion, T_prop, F_support, F_lift, _omega, F_soil = u
        R = max(float(R_motion), 0.0)
        F_drive = F_traction + T_prop
        # resistance opposes the motion (stick-slip regularised sign)
        R_applied = R * resistance_sign(F_drive, R, v, p.v_eps)
        # P1 Eq. 4 corrected: M a_x = F_tracks + T_prop - R_t sigma(v)
        a_x = (F_drive - R_applied) / p.M
        # P2 Eq. 14 / P1 Eq. 10 corrected, massless plate: 4(k_s s + c_s ds/dt) = F_lift + F_plate_soil
        F_plate = F_lift + F_soil
        s_dot = (F_plate - 4.0 * p.k_s * s) / (4.0 * p.c_s)
        # heave, z down: M dw/dt = W - F_support - F_plate, F_plate = F_lift + F_plate_soil
        w_dot = (p.W - F_support - F_plate) / p.M
        return a_x, R_applied, w_dot, s_dot

    def derivatives(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        a_x, _, w_dot, s_dot = self._rates(x, u)
        return np.array([x[1], a_x, x[3], w_dot, s_dot])

    def outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        pos, v, z, w, s = (float(val) for val in x)
        F_lift, omega, F_soil = float(u[4]), float(u[5]), float(u[6])
        a_x, R_applied, _, s_dot = self._rates(x, u)
        v_track = p.r_sprocket * omega
        slip = slip_ratio(v_track, v, p.v_eps)
        # plate/skirt clearance above the undisturbed surface: H0 - z + s (the terrain adds the
        # sinkage z_g of the ground under the cushion for the plenum's gap)
        plate_clearance = p.H0 - z + s
        plate_gap_rate = -w + s_dot
        # the massless plate passes the air and soil forces on it to the body
        F_plate = F_lift + F_soil
        # P1 Eq. 3: delta = W_v(ac) / W with W_v(ac) = F_c
        load_ratio = F_plate / p.W
        F_zf, F_zr = axle_loads(p, a_x, F_plate)
        return np.array([pos, v, a_x, z, w, s, slip, v_track, plate_clearance, plate_gap_rate, F_plate,
                         load_ratio, F_zf, F_zr, R_applied])
