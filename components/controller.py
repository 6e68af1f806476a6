"""Vehicle controller: track speed/slip control, cushion (fan) control, propeller feed-forward.

Three independent laws (see docs/control.md for the design and docs/control_design.py,
which computes the gains and writes :mod:`heactv.components._gains`):

* **Track drive** (``track_voltage_cmd``).  A PI speed loop with back-calculation
  anti-windup follows a ramped reference ``v_ref(t) = min(v_target, ramp_rate (t - t_ramp))``
  with a back-EMF feed-forward.  A slip limiter computes the voltage that holds the
  sprocket at the reference slip ``slip_ref`` at the current ground speed (back-EMF plus
  the armature drop of the current that gives the traction ``F(slip_ref)``, plus a
  proportional slip correction), and the
  command is the smaller of the two (select-low).  ``slip_ref`` comes from the plant's traction
  law (Wong's peak-type bracket of P1 Eq. 5 with ``K_w`` and the contact length ``L(z)`` at the
  current sinkage, terrain.contact_length): mode 0 is the traction peak ``i* = 1.793 K_w / L(z)``
  times ``slip_ref_factor``; mode 1 the maximum of the tractive efficiency
  ``TE(i) = (1 - R_est/F(i)) (1 - i)``.  ``F(slip_ref)`` uses the traction cap with the cushion's
  share of the load off the tracks, ``(2 B L(z) c + (W - A_C p_cushion) tan(phi)) 0.8112``.
* **Cushion** (``fan_speed_cmd``).  PI on ``z - z_ref`` (``z_ref`` below the 70 mm
  limit), clipped to ``[0, omega_fan_max]`` with back-calculation anti-windup: when the
  sinkage is well below ``z_ref`` the PI output is negative and the fan is off (0).
* **Propeller** (``prop_voltage_cmd``).  Thrust where the tracks approach their traction limit
  (``prop_mode`` 0: a ramp to ``prop_T_max`` as the slip goes from ``prop_slip_on slip_ref`` to
  ``slip_ref``), or (``prop_mode`` 1) the cushion drag estimate
  ``R_drag = p_cushion A_C tan(phi)`` (P1 Eq. 8, P2 Eq. 22), turned into a voltage by the
  steady-state inverse of the propeller model (propeller.py's: ``T = k_T w^2``, momentum
  theory torque ``Q = k_T w (v + v_i/FM) + b w`` with the inflow ``v`` = ground speed) and
  a DC motor through a gear ``n_p``: ``w_m = n_p w``, ``V = K_e w_m + R_a Q/(n_p K_t)``.

Every output is clipped to its actuator range: voltages to ``[0, v_bus]``, fan speed to
``[0, omega_fan_max]``.  The outputs depend directly on the inputs (``feedthrough``);
the plant outputs the controller reads are plant states, so there is no algebraic loop.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _gains
from ._params import Parameters, param
from ._subsystem import Signal, Subsystem
from .errors import ParameterError
from .terrain import contact_length

__all__ = ["ControllerParams", "Controller", "wong_bracket", "slip_reference", "track_contact_length",
           "traction_cap", "X_PEAK", "F_PEAK"]

#: argmax and maximum of Wong's peak-type bracket f(x) = e/x - (1 + 1/x) e^(1-x), x = i L / K_w
X_PEAK = 1.7932821329007609
F_PEAK = 0.8112049060837967


def wong_bracket(x: float) -> float:
    """Wong's peak-type bracket of P1 Eq. 5, ``f(x) = e/x - (1 + 1/x) e^(1-x)`` (f(0) = 0)."""
    if x <= 1e-6:
        return math.e * x / 2.0  # series: f(x) = e x / 2 + O(x^2)
    return math.e / x - (1.0 + 1.0 / x) * math.exp(1.0 - x)


def track_contact_length(p: "ControllerParams", z: float) -> float:
    """The plant's track contact length at sinkage ``z`` (P1 Eq. 5, terrain.contact_length):
    ``L(z) = z / tan(theta) + L_YZ + R_rs sin(theta)`` (1.163 m at the 65 mm set point)."""
    # P1 Eq. 5: L = L_XY cos(theta) + L_YZ + R_rs sin(theta), L_XY = z / sin(theta)
    return float(contact_length(z, p.L_YZ, p.theta, p.R_rs))


def traction_cap(p: "ControllerParams", z: float, p_cushion: float) -> float:
    """Peak gross traction the tracks can give at sinkage ``z`` with the cushion at ``p_cushion``.

    P1 Eq. 5 at the bracket's peak with the track load the cushion leaves on the tracks:
    ``F_max = (2 B L(z) c + W_t tan(phi)) F_PEAK``, ``W_t = max(W - A_C p_cushion, 0)`` (the
    measured cushion share; a soil reaction on a sunk plate is not measured and is left on the
    tracks, so the cap errs high by its tan(phi) share).
    """
    return _cap_at(p, track_contact_length(p, z), p_cushion, math.tan(math.radians(p.phi)))


def _cap_at(p: "ControllerParams", L: float, p_cushion: float, tan_phi: float) -> float:
    """:func:`traction_cap` at the contact length ``L = L(z)`` with ``tan_phi = tan(phi)`` given."""
    # P1 Eq. 3: W_v(ac) = p'_o A_C; the tracks carry W_t = W - W_v(ac)
    W_t = max(p.W - p.A_C * max(p_cushion, 0.0), 0.0)
    # P1 Eq. 5 prefactor at the peak: (A_t c + W_t tan(phi)) f_max
    return (2.0 * p.B * L * p.c + W_t * tan_phi) * F_PEAK


def _x_te(p: "ControllerParams") -> float:
    """x = i L / K_w of the tractive-efficiency optimum (mode 1) at the design point z_ref, no cushion."""
    from scipy.optimize import minimize_scalar
    L = track_contact_length(p, p.z_ref)
    F_max = traction_cap(p, p.z_ref, 0.0)
    i_peak = X_PEAK * p.K_w / L

    def neg_te(i: float) -> float:
        # TE = (F - R)/F (1 - i), F = F_max f(i L / K_w) / f_max
        F = F_max * wong_bracket(i * L / p.K_w) / F_PEAK
        return -(1.0 - p.R_est / max(F, 1e-9)) * (1.0 - i)

    res = minimize_scalar(neg_te, bounds=(1e-6, i_peak), method="bounded", options={"xatol": 1e-10})
    return float(res.x) * L / p.K_w


def slip_reference(p: "ControllerParams", z: float | None = None) -> float:
    """Reference (limit) slip at sinkage ``z`` (default the set point ``z_ref``) from the plant's
    traction law: the peak of P1 Eq. 5 is at ``i L(z) / K_w = X_PEAK``, with L(z) the contact
    length at the current sinkage (P1 Eq. 5, 1.163 m at 65 mm; not L_YZ = 1.0 m).

    mode 0: ``i_ref = slip_ref_factor * X_PEAK * K_w / L(z)`` (below the traction peak);
    mode 1: the tractive-efficiency optimum ``argmax (1 - R_est / F(i)) (1 - i)`` found at z_ref
    as ``x* = i* L / K_w`` and moved with L(z) at constant x* (the (1 - i) factor shifts it by
    less than 0.1 % over 0-150 mm).
    """
    L = track_contact_length(p, p.z_ref if z is None else z)
    if p.slip_ref_mode == 0:
        return p.slip_ref_factor * X_PEAK * p.K_w / L
    return _x_te(p) * p.K_w / L


@dataclass(frozen=True)
class ControllerParams(Parameters):
    # -- speed reference --------------------------------------------------------------
    v_target: float = param(2.78, "m/s", "P1 Table 1 (theoretical speed 10 km/h)", low=0.0,
                            doc="target ground speed")
    ramp_rate: float = param(0.5, "m/s2", "assumption: gentle start, ~0.05 g, far below the traction limit",
                             low=0.0, low_open=True, doc="slope of the speed reference ramp")
    t_ramp: float = param(0.0, "s", "assumption: ramp starts at t = 0", doc="start time of the ramp")
    # -- track drive knowledge (must match electrical.py / vehicle.py) -----------------
    r_sprocket: float = param(0.1, "m", "assumption: sprocket radius (must equal the vehicle's)",
                              low=0.0, low_open=True, doc="sprocket radius")
    gear: float = param(6.0, "1", "assumption: = electrical.py G (motor : sprocket)",
                        low=0.0, low_open=True, doc="track drive gear ratio")
    n_motors: int = param(2, "1", "P1/P2: two DC track motors", low=1, doc="number of track motors")
    eta_g: float = param(0.9, "1", "assumption: = electrical.py eta_g (chain/spur reduction)", low=0.0,
                         low_open=True, high=1.0, doc="track gear efficiency")
    K_t: float = param(0.065, "N.m/A", "assumption: 0.5 kW @ 2.94 N m, 12 V motor class",
                       low=0.0, low_open=True, doc="track motor torque constant")
    K_e: float = param(0.065, "V.s/rad", "assumption: = K_t (SI)", low=0.0, low_open=True,
                       doc="track motor back-EMF constant")
    R_a: float = param(0.02, "Ohm", "assumption: 12 V 0.5 kW brushed motor class", low=0.0,
                       low_open=True, doc="track motor armature resistance")
    # -- terrain knowledge --------------------------------------------------------------
    K_w: float = param(0.0124, "m", "P2 Table 1 (Sarawak)", low=0.0, low_open=True,
                       doc="shear deformation modulus the controller assumes")
    c: float = param(380.0, "Pa", "P2 Table 1 (Sarawak)", low=0.0, doc="cohesion the controller assumes")
    W: float = param(3433.5, "N", "P1 Table 1 (loaded); = vehicle W", low=0.0, low_open=True,
                     doc="vehicle weight the traction cap splits between tracks and cushion")
    B: float = param(0.254, "m", "P1 Table 1; = terrain B", low=0.0, low_open=True, doc="width of one track")
    L_YZ: float = param(1.0, "m", "P1 Table 1; = terrain L_YZ", low=0.0, low_open=True,
                        doc="track length between first road wheel and sprocket")
    theta: float = param(30.0, "deg", "= terrain theta (assumption there)", low=0.0, high=90.0, low_open=True,
                         high_open=True, doc="approach angle of the track entry segment")
    R_rs: float = param(0.1, "m", "= terrain R_rs (assumption there)", low=0.0, doc="rear sprocket radius")
    R_est: float = param(170.0, "N", "computed: R_c(70 mm) + R_in(10 km/h) on Sarawak, P1 Eqs. 6-7 "
                         "(~80 N + ~90 N)", low=0.0, doc="motion resistance assumed for the TE optimum")
    slip_ref_mode: int = param(0, "1", "docs/control.md", choices={0: "traction peak", 1: "max tractive efficiency"},
                               doc="how slip_ref is computed")
    slip_ref_factor: float = param(0.9, "1", "assumption: stay 10 % below the peak (negative slope beyond it)",
                                   low=0.0, low_open=True, high=1.0, doc="fraction of the peak slip (mode 0)")
    v_slip_min: float = param(0.3, "m/s", "assumption: slip is ill-defined near standstill; the limiter's "
                              "feedback fades in linearly up to this speed", low=0.0, low_open=True,
                              doc="speed above which the slip feedback is fully active")
    # -- gains (GENERATED: docs/control_design.py -> _gains.py) --------------------------
    kp_v: float = param(_gains.KP_V, "V.s/m", "docs/control_design.py (pole placement)", low=0.0,
                        doc="speed loop proportional gain")
    ki_v: float = param(_gains.KI_V, "V/m", "docs/control_design.py (pole placement)", low=0.0,
                        doc="speed loop integral gain")
    k_slip: float = param(_gains.K_SLIP, "V", "docs/control_design.py (static loop gain 0.5)", low=0.0,
                          doc="slip limiter proportional gain [V per unit slip]")
    T_aw_v: float = param(0.5, "s", "assumption: tracking time ~ integral time", low=0.0, low_open=True,
                          doc="speed loop anti-windup tracking time")
    # -- cushion ---------------------------------------------------------------------------
    z_limit: float = param(0.070, "m", "P1/P2: cushion takes load when sinkage approaches 70 mm",
                           low=0.0, low_open=True, doc="sinkage limit")
    z_ref: float = param(0.065, "m", "assumption: 5 mm below the limit", low=0.0, low_open=True,
                         doc="sinkage set point of the cushion loop")
    kp_z: float = param(_gains.KP_Z, "rad/s.m", "docs/control_design.py (pole placement)", low=0.0,
                        doc="cushion loop proportional gain")
    ki_z: float = param(_gains.KI_Z, "rad/s2.m", "docs/control_design.py (pole placement)", low=0.0,
                        doc="cushion loop integral gain")
    T_aw_z: float = param(0.5, "s", "assumption: tracking time ~ integral time", low=0.0, low_open=True,
                          doc="cushion loop anti-windup tracking time")
    omega_fan_max: float = param(300.0, "rad/s", "plenum.py omega_max (assumption there)", low=0.0,
                                 low_open=True, doc="fan speed limit")
    # -- propeller (defaults = propeller.py's) ---------------------------------------------
    A_C: float = param(0.544, "m2", "P1 Table 1", low=0.0, low_open=True, doc="cushion plate area")
    phi: float = param(20.0, "deg", "P2 Table 1 (Sarawak, as printed)", low=0.0, high=90.0, high_open=True,
                       doc="friction angle for the drag estimate")
    k_T: float = param(150.0 / 180.0 ** 2, "N.s2/rad2", "= propeller.py k_T (T = 150 N at 180 rad/s)",
                       low=0.0, low_open=True, doc="thrust coefficient T = k_T w^2")
    prop_D: float = param(1.1, "m", "= propeller.py D", low=0.0, low_open=True, doc="propeller diameter")
    prop_FM: float = param(0.72, "1", "= propeller.py FM", low=0.0, low_open=True, high=1.0,
                           doc="propeller figure of merit")
    rho_air: float = param(1.20, "kg/m3", "P1 Table 1", low=0.0, low_open=True, doc="air density")
    gear_prop: float = param(1.0, "1", "propeller.py: direct drive", low=0.0, low_open=True,
                             doc="propeller gear ratio motor/propeller")
    K_t_prop: float = param(0.058, "N.m/A", "= propeller.py K_e (K_t = K_e in SI)", low=0.0, low_open=True,
                            doc="propeller motor torque constant")
    K_e_prop: float = param(0.058, "V.s/rad", "= propeller.py K_e", low=0.0, low_open=True,
                            doc="propeller motor back-EMF constant")
    R_a_prop: float = param(0.0085, "Ohm", "= propeller.py R_a", low=0.0, doc="propeller motor resistance")
    b_prop: float = param(1e-3, "N.m.s/rad", "= propeller.py b", low=0.0, doc="propeller viscous loss")
    prop_enable: bool = param(True, "1", "P2: the propeller adds thrust", doc="propeller on")
    prop_mode: int = param(0, "1", "issue 16: the propeller pays only where the tracks cannot deliver "
                           "(its 0.2 propulsive efficiency at 10 km/h against ~0.7 of the tracks)",
                           choices={0: "traction limit: thrust as the slip approaches slip_ref",
                                    1: "drag feed-forward T = p A_C tan(phi) (P2 Eq. 22)"},
                           doc="when the propeller is commanded")
    prop_T_max: float = param(150.0, "N", "= the propeller's thrust at 12 V (propeller.py design point, "
                              "~2.0-2.2 kW electrical, P2's 1.8-2.2 kW)", low=0.0,
                              doc="thrust commanded at the traction limit (mode 0)")
    prop_slip_on: float = param(0.7, "1", "assumption: start the thrust at 70 % of slip_ref, full thrust at "
                                "slip_ref (where the slip limiter takes over the track voltage)",
                                low=0.0, high=1.0, high_open=True,
                                doc="fraction of slip_ref where the propeller thrust starts (mode 0)")

    @property
    def L_track(self) -> float:
        """Track contact length at the set point z_ref [m] (P1 Eq. 5; 1.163 m): the design value."""
        return track_contact_length(self, self.z_ref)

    @property
    def F_traction_max(self) -> float:
        """Peak gross traction at z_ref with all weight on the tracks [N] (1196 N): the design value."""
        return traction_cap(self, self.z_ref, 0.0)

    def validate(self) -> None:
        if self.z_ref > self.z_limit:
            raise ParameterError("ControllerParams.z_ref", self.z_ref, f"<= z_limit = {self.z_limit}")


class Controller(Subsystem):
    """Track speed/slip, cushion and propeller control (continuous PI with anti-windup)."""

    params_class = ControllerParams
    #: PI integrators and anti-windup (|lambda| <= 1/T_aw = 2 1/s): RK4 at 10 ms
    max_step = 1e-2
    scalar_state = True  # derivatives index x and u element-wise
    states = (
        Signal("xi_v", "m", "speed loop integrator (integral of v_ref - v)"),
        Signal("xi_z", "m.s", "cushion loop integrator (integral of z - z_ref)"),
        Signal("v_bus_held", "V", "bus voltage sampled at the end of the last sub-step (ADC hold)", 12.0),
    )
    inputs = (
        Signal("v", "m/s", "ground speed"),
        Signal("slip", "1", "track slip"),
        Signal("z", "m", "track sinkage (positive down)"),
        Signal("p_cushion", "Pa", "cushion gauge pressure"),
        Signal("v_bus", "V", "bus voltage", 12.0),
    )
    outputs = (
        Signal("track_voltage_cmd", "V", "track motor terminal voltage command"),
        Signal("fan_speed_cmd", "rad/s", "fan speed command"),
        Signal("prop_voltage_cmd", "V", "propeller motor voltage command"),
        Signal("v_ref", "m/s", "ramped speed reference"),
        Signal("slip_ref", "1", "reference (limit) slip"),
        Signal("slip_limit_active", "1", "1 when the slip limiter sets the track voltage"),
        Signal("thrust_cmd", "N", "propeller thrust command (traction-limit ramp, or the drag estimate in mode 1)"),
        Signal("F_traction_cap", "N", "peak gross traction of the tracks at z with the cushion's share off them"),
        Signal("contact_length", "m", "track contact length L(z) the slip reference uses (P1 Eq. 5)"),
    )
    feedthrough = {
        "track_voltage_cmd": ("v", "slip", "z", "p_cushion"),
        "fan_speed_cmd": ("z",),
        "prop_voltage_cmd": ("v", "slip", "z", "p_cushion"),
        "slip_ref": ("z",),
        "slip_limit_active": ("v", "slip", "z", "p_cushion"),
        "thrust_cmd": ("v", "slip", "z", "p_cushion"),
        "F_traction_cap": ("z", "p_cushion"),
        "contact_length": ("z",),
    }

    def __init__(self, params: ControllerParams | None = None):
        super().__init__(params)
        p = self.params
        #: reference slip at the set point z_ref (the design value; the law uses L(z))
        self.slip_ref = slip_reference(p)
        # x_ref = i_ref L / K_w: constant in z (mode 0: slip_ref_factor X_PEAK; mode 1: the TE optimum)
        self.x_ref = self.slip_ref * p.L_track / p.K_w
        # bracket at the reference: F(i_ref) = F_max f(x_ref) / f_max
        self.f_ref = wong_bracket(self.x_ref) / F_PEAK
        # back-EMF voltage per unit ground speed at zero slip: V = K_e * gear * v / r
        self.emf_per_v = p.K_e * p.gear / p.r_sprocket
        self.tan_phi = math.tan(math.radians(p.phi))
        self.prop_area = math.pi * p.prop_D ** 2 / 4.0
        # armature drop per newton of traction: I = r F / (n N eta_g K_t), V = R_a I
        self.volts_per_N = p.R_a * p.r_sprocket / (p.n_motors * p.gear * p.eta_g * p.K_t)
        # anti-windup divisors ki T_aw of the back-calculation
        self._aw_v = p.ki_v * p.T_aw_v
        self._aw_z = p.ki_z * p.T_aw_z
        # the input-only terms of the laws for the last inputs (see _held)
        self._held_key: tuple | None = None
        self._held_val: tuple = ()

    def plant_slip_ref(self, z: float) -> tuple[float, float]:
        """(slip_ref, L) at sinkage z: i_ref = x_ref K_w / L(z) (P1 Eq. 5 peak moves with L)."""
        L = track_contact_length(self.params, z)
        return self.x_ref * self.params.K_w / L, L

    def _held(self, u: np.ndarray) -> tuple[float, float, float, float, float, float]:
        """The terms of the laws that depend on the inputs ``v, slip, z, p_cushion`` only:
        ``(i_ref, L, F_cap, v_slip, z - z_ref, kp_z (z - z_ref))``.

        The inputs are held over a step, so every Runge-Kutta stage and the outputs at its end
        see the same values: they are computed once per distinct input (a pure function of the
        inputs and the frozen parameters, so the result is the same as recomputing them)."""
        key = (u[0], u[1], u[2], u[3])
        if key == self._held_key:
            return self._held_val
        p = self.params
        v, slip, z = u[0], u[1], float(u[2])
        i_ref, L = self.plant_slip_ref(z)
        # traction at the reference slip with the cushion's share of the load off the tracks:
        # F_ref = F_max(z, p) f(x_ref) / f_max, and the armature drop of its current V_trac = R_a I
        cap = _cap_at(p, L, float(u[3]), self.tan_phi)
        v_trac = self.volts_per_N * cap * self.f_ref
        # slip limiter: back-EMF at the sprocket speed that gives slip_ref at ground speed v,
        # plus the resistive drop of the current that makes the traction F(i_ref),
        # plus a proportional slip correction faded in with speed:
        # V_l = K_e n v / (r (1 - i_ref)) + V_trac + w(v) k_slip (i_ref - i),  w = clip(v / v_slip_min, 0, 1)
        w = min(max(v / p.v_slip_min, 0.0), 1.0)
        v_slip = (self.emf_per_v * max(v, 0.0) / (1.0 - i_ref) + v_trac
                  + w * p.k_slip * (i_ref - slip))
        v_slip = max(v_slip, 0.0)
        z_err = u[2] - p.z_ref
        self._held_val = val = (i_ref, L, cap, v_slip, z_err, p.kp_z * z_err)
        self._held_key = key
        return val

    # -- the laws -------------------------------------------------------------------------
    def v_reference(self, t: float) -> float:
        # v_ref(t) = min(v_target, ramp_rate * (t - t_ramp)), >= 0
        p = self.params
        return min(p.v_target, max(0.0, p.ramp_rate * (t - p.t_ramp)))

    def _track(self, t: float, x: np.ndarray, u: np.ndarray):
        p = self.params
        # the bus voltage acts through its sampled value (a state): no direct feedthrough,
        # so controller -> motors -> battery -> controller is no algebraic loop
        v_bus = max(float(x[2]), 0.0)
        # the slip limiter's voltage V_l (input-only, see _held)
        v_slip = self._held(u)[3]
        v_ref = self.v_reference(t)
        # speed PI: V_s = K_e n v_ref / r + kp (v_ref - v) + ki xi_v
        v_speed = self.emf_per_v * v_ref + p.kp_v * (v_ref - u[0]) + p.ki_v * x[0]
        active = v_slip < v_speed
        v_unsat = min(v_speed, v_slip)
        v_cmd = min(max(v_unsat, 0.0), v_bus)
        return v_ref, v_speed, v_cmd, active

    def _fan(self, x: np.ndarray, u: np.ndarray):
        p = self.params
        # fan PI on the sinkage error: w_unsat = kp_z (z - z_ref) + ki_z xi_z
        w_unsat = self._held(u)[5] + p.ki_z * x[1]
        return w_unsat, min(max(w_unsat, 0.0), p.omega_fan_max)

    def prop_torque(self, w: float, thrust: float, v_air: float) -> float:
        """Steady shaft torque of the propeller at speed ``w``, thrust ``thrust``, inflow ``v_air``."""
        p = self.params
        V = max(v_air, 0.0)
        # momentum theory: v_i = -V/2 + sqrt(V^2/4 + T/(2 rho A))
        v_i = -0.5 * V + math.sqrt(0.25 * V * V + thrust / (2.0 * p.rho_air * self.prop_area))
        # Q = P_shaft / w + b w = k_T w (V + v_i / FM) + b w
        return p.k_T * w * (V + v_i / p.prop_FM) + p.b_prop * w

    def _prop(self, x: np.ndarray, u: np.ndarray):
        p = self.params
        if not p.prop_enable:
            return 0.0, 0.0
        if p.prop_mode == 0:
            # traction limit: thrust ramps from prop_slip_on i_ref to i_ref (faded in with speed as the
            # slip limiter): T = T_max w(v) clip((i - a i_ref) / ((1 - a) i_ref), 0, 1)
            i_ref = self._held(u)[0]
            a = p.prop_slip_on
            ramp = min(max((float(u[1]) - a * i_ref) / ((1.0 - a) * i_ref), 0.0), 1.0)
            w = min(max(float(u[0]) / p.v_slip_min, 0.0), 1.0)
            thrust = p.prop_T_max * w * ramp
        else:
            # R_drag estimate (P1 Eq. 8, P2 Eq. 22): T_cmd = p A_C tan(phi)
            thrust = max(u[3], 0.0) * p.A_C * self.tan_phi
        # inverse of T = k_T w^2: w = sqrt(T / k_T) (propeller shaft)
        w = math.sqrt(thrust / p.k_T)
        # motor: w_m = n_p w, Q_m = Q / n_p, V = K_e w_m + R_a Q_m / K_t
        Q = self.prop_torque(w, thrust, u[0])
        volts = p.K_e_prop * p.gear_prop * w + p.R_a_prop * Q / (p.gear_prop * p.K_t_prop)
        return thrust, min(max(volts, 0.0), max(float(x[2]), 0.0))

    # -- Subsystem interface -----------------------------------------------------------------
    def derivatives(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        v_ref, v_speed, v_cmd, _ = self._track(t, x, u)
        # back-calculation: xi_v' = (v_ref - v) + (V_cmd - V_speed) / (ki_v T_aw)
        dxi_v = (v_ref - u[0])
        if p.ki_v > 0.0:
            dxi_v += (v_cmd - v_speed) / self._aw_v
        w_unsat, w_cmd = self._fan(x, u)
        # xi_z' = (z - z_ref) + (w_cmd - w_unsat) / (ki_z T_aw)
        dxi_z = self._held(u)[4]
        if p.ki_z > 0.0:
            dxi_z += (w_cmd - w_unsat) / self._aw_z
        return np.array([dxi_v, dxi_z, 0.0])

    def update_discrete(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        # sample-and-hold of the bus voltage at the end of each sub-step
        x = x.copy()
        x[2] = float(u[4])
        return x

    def outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        v_ref, _, v_cmd, active = self._track(t, x, u)
        _, w_cmd = self._fan(x, u)
        thrust, v_prop = self._prop(x, u)
        i_ref, L, cap = self._held(u)[:3]
        return np.array([v_cmd, w_cmd, v_prop, v_ref, i_ref, float(active), thrust, cap, L])
