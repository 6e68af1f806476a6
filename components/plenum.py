"""Air cushion (plenum): fan, skirt leakage and compressible cushion volume (P1 Eqs. 11, 12, 15-24).

The cushion is a plenum of volume :math:`V = A_C (h_i + \\max(g, 0))` fed by a
centrifugal fan and drained by the leakage under the skirt.  The gap ``g`` is measured to the
ground under the cushion, which sinks under the cushion pressure (issue 16, P1 Eq. 21 peat
variant): :math:`g = g_0 + z_g(p)` with the plate's clearance ``g_0`` above the undisturbed
surface (input ``plate_gap``) and Wong's law on the footprint with the terrain's soil
(inputs ``ground_k_p``, ``ground_m_m``; ``ground_k_p <= 0`` is rigid ground, z_g = 0).  Two models share the
same parameters and outputs:

* :class:`Plenum` -- the gauge pressure ``p`` is a state (mass balance with air
  compressibility, time constant of a few milliseconds);
* :class:`QuasiStaticPlenum` -- ``p`` solves inflow = leakage + volume change
  algebraically at every instant (for swapping studies); its pressure outputs then
  depend directly on the gap inputs.

The pure functions of P1 Eqs. 15-24 (cushion stiffness, compression, natural
frequencies on firm ground and on a free surface) are module-level functions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ._params import Parameters, param
from ._subsystem import Signal, Subsystem
from .errors import ModelError, ParameterError
from .terrain import hydraulic_diameter

__all__ = ["PlenumParams", "Plenum", "QuasiStaticPlenum", "leakage_flow", "fan_flow",
           "steady_state_pressure", "cushion_stiffness", "compression", "natural_frequency_fixed",
           "free_surface_stiffness", "series_stiffness", "total_heave", "natural_frequency_free",
           "leak_gap", "ground_sinkage", "G"]

#: standard gravity [m/s2]
G = 9.80665


@dataclass(frozen=True)
class PlenumParams(Parameters):
    """Parameters of the air cushion, its skirt and its fan."""
    A_C: float = param(0.544, "m2", "P1 Table 1 (0.80 x 0.68 m plate)", low=0.0, low_open=True,
                       doc="cushion plate area")
    L_c: float = param(2.96, "m", "P1 Table 1 / Eq. 11 (perimeter)", low=0.0, low_open=True,
                       doc="cushion perimeter (leakage length)")
    L_C_len: float = param(0.80, "m", "P1 Table 1, Eqs. 15-18 (cushion length)", low=0.0, low_open=True,
                           doc="cushion length")
    B_C: float = param(0.68, "m", "P1 Table 1, Eqs. 15-18 (cushion width)", low=0.0, low_open=True,
                       doc="cushion width")
    h_i: float = param(0.30, "m", "P1 Table 1 (initial cushion height)", low=0.0, low_open=True,
                       doc="cushion depth (height of the cavity above the plate bottom)")
    h_c: float = param(0.003, "m", "assumption: 3 mm skirt clearance of a sealing skirt on peat",
                       low=0.0, low_open=True, high=0.1, doc="skirt clearance when the plate is on the ground")
    gap_smooth: float = param(0.0005, "m", "assumption: 0.5 mm smoothing of the positive part of the gap",
                              low=0.0, low_open=True, high=0.01,
                              doc="width of the smooth positive part of plate_gap")
    D_c: float = param(0.6, "1", "assumption: skirt discharge coefficient, 0.5-0.65 typical (model notes)",
                       low=0.0, low_open=True, high=1.0, doc="discharge coefficient of the skirt gap")
    rho: float = param(1.20, "kg/m3", "P1 Table 1", low=0.0, low_open=True, doc="air density")
    p_atm: float = param(101325.0, "Pa", "standard atmosphere", low=0.0, low_open=True,
                         doc="ambient (absolute) pressure")
    n_poly: float = param(1.4, "1", "P1 Eqs. 15-18 (gamma = 1.4, adiabatic)", low=1.0, high=1.67,
                          doc="polytropic exponent of the cushion air")
    dp_max: float = param(6500.0, "Pa", "assumption: fan shut-off pressure at omega_ref, sized so the fan "
                          "reaches P1 Figs. 9-11's delta = 0.8 (5.05 kPa): 5.20 kPa (delta 0.82) against the "
                          "leakage of h_c at 5.5 kW electrical (issue 16)", low=0.0, low_open=True,
                          doc="fan shut-off pressure at omega_ref")
    Q_max: float = param(1.2, "m3/s", "assumption: fan free delivery at omega_ref (see dp_max)",
                         low=0.0, low_open=True, doc="fan free delivery at omega_ref")
    omega_ref: float = param(300.0, "rad/s", "assumption: fan reference (rated) speed, ~2860 rpm",
                             low=0.0, low_open=True, doc="reference speed of the fan characteristic")
    omega_max: float = param(300.0, "rad/s", "assumption: fan speed limit = rated speed",
                             low=0.0, low_open=True, doc="upper clip of fan_speed_cmd")
    eta_fan: float = param(0.6, "1", "assumption: small centrifugal fan total efficiency; "
                           "1.0 reproduces P1 Eq. 12", low=0.0, low_open=True, high=1.0,
                           doc="fan (aerodynamic) efficiency")
    eta_motor: float = param(0.85, "1", "assumption: small brushed/BLDC 12 V motor + controller",
                             low=0.0, low_open=True, high=1.0, doc="fan motor efficiency")
    tau_fan: float = param(0.5, "s", "assumption: fan spin-up lag (motor + impeller inertia)",
                           low=0.0, low_open=True, doc="first-order lag of the fan speed to its command")
    p_reg: float = param(5.0, "Pa", "assumption: numerical regularisation; orifice and fan square roots "
                         "linearised within p_reg of their zero (negligible at kPa cushion pressures)",
                         low=0.0, low_open=True, high=100.0, doc="regularisation pressure of the square roots")
    p0: float = param(0.0, "Pa", "assumption: cushion starts at ambient", low=0.0,
                      doc="initial gauge cushion pressure")
    omega_fan0: float = param(0.0, "rad/s", "assumption: fan starts at rest", low=0.0,
                              doc="initial fan speed")

    def validate(self) -> None:
        if self.omega_fan0 > self.omega_max:
            raise ParameterError("PlenumParams.omega_fan0", self.omega_fan0,
                                 f"[0, omega_max = {self.omega_max:g}] rad/s")
        if abs(self.L_C_len * self.B_C - self.A_C) > 0.05 * self.A_C:
            raise ParameterError("PlenumParams.A_C", self.A_C,
                                 f"within 5 % of L_C_len * B_C = {self.L_C_len * self.B_C:g} m2")


# -- helpers ------------------------------------------------------------------------------
def _sqrt_reg(x: float, x_lin: float) -> float:
    """sqrt(x) for x >= x_lin, the chord x / sqrt(x_lin) below, 0 for x <= 0."""
    if x <= 0.0:
        return 0.0
    if x >= x_lin:
        return math.sqrt(x)
    return x / math.sqrt(x_lin)


def leak_gap(plate_gap, params: PlenumParams):
    """Leakage gap :math:`h = h_c + \\tfrac12 (g + \\sqrt{g^2 + \\epsilon^2})` [m].

    The skirt seals down to ``h_c`` when the plate reaches the ground; when the
    vehicle rides higher the gap opens by the (smooth) positive part of ``plate_gap``.
    ``plate_gap`` may be a float or a numpy array (element-wise; the estimator's quadrature).
    """
    eps = params.gap_smooth
    if isinstance(plate_gap, np.ndarray):
        return params.h_c + 0.5 * (plate_gap + np.hypot(plate_gap, eps))
    return params.h_c + 0.5 * (plate_gap + math.hypot(plate_gap, eps))


def leakage_flow(p: float, h_leak: float, params: PlenumParams) -> float:
    """Leakage under the skirt, P1 Eq. 11 [m3/s].

    .. math:: Q = h_c L_c D_c \\sqrt{2 p / \\rho}, \\qquad Q = 0 \\text{ for } p \\le 0

    linearised for ``p < p_reg`` (regularisation, see :class:`PlenumParams`).  ``h_leak`` may be
    a numpy array (``p`` a float).
    """
    # P1 Eq. 11: Q = h L_c D_c sqrt(2 p / rho)
    return h_leak * params.L_c * params.D_c * math.sqrt(2.0 / params.rho) * _sqrt_reg(p, params.p_reg)


def fan_flow(p: float, omega: float, params: PlenumParams) -> float:
    """Fan delivery at gauge pressure ``p`` and speed ``omega`` [m3/s], no backflow.

    Parabolic characteristic scaled by the fan laws:

    .. math:: \\Delta p = \\Delta p_{max} (\\omega/\\omega_{ref})^2 - \\frac{\\Delta p_{max}}{Q_{max}^2} Q^2
              \\;\\Rightarrow\\; Q = Q_{max} \\sqrt{(\\omega/\\omega_{ref})^2 - p/\\Delta p_{max}} \\ge 0
    """
    s = max(omega, 0.0) / params.omega_ref
    x = s * s - max(p, 0.0) / params.dp_max
    return params.Q_max * _sqrt_reg(x, params.p_reg / params.dp_max)


def steady_state_pressure(omega: float, h_leak: float, params: PlenumParams) -> float:
    """Gauge pressure where fan inflow equals the Eq. 11 leakage [Pa] (closed form).

    .. math:: Q_{max}^2 \\left(s^2 - \\frac{p}{\\Delta p_{max}}\\right) = c^2 p,
              \\quad c = h L_c D_c \\sqrt{2/\\rho}
              \\;\\Rightarrow\\; p = \\frac{Q_{max}^2 s^2}{Q_{max}^2/\\Delta p_{max} + c^2}

    Exact while ``p`` and ``dp_max s^2 - p`` exceed ``p_reg`` (otherwise solved by brentq
    with the regularised laws).
    """
    s = max(omega, 0.0) / params.omega_ref
    c = h_leak * params.L_c * params.D_c * math.sqrt(2.0 / params.rho)
    q2 = params.Q_max ** 2
    p = q2 * s * s / (q2 / params.dp_max + c * c)
    if p >= params.p_reg and params.dp_max * s * s - p >= params.p_reg:
        return p
    return _balance_pressure(omega, h_leak, 0.0, params)


def ground_sinkage(p: float, k_p: float, m_m: float, params: PlenumParams) -> float:
    """Sinkage of the ground under the cushion pressure ``p`` alone [m] (P1 Eq. 21, peat variant).

    The terrain's law (terrain.cushion_ground_sinkage, mode 1): Wong's pressure-sinkage on the
    cushion footprint, :math:`k_p z_g + 4 m_m z_g^2 / D_{hc} = p`, :math:`D_{hc}` the hydraulic
    diameter of L_C_len x B_C (0.735 m).  ``k_p <= 0`` means rigid ground: 0.
    """
    if k_p <= 0.0 or p <= 0.0:
        return 0.0
    a = 4.0 * max(m_m, 0.0) / hydraulic_diameter(params.B_C, params.L_C_len)
    # P1 Eq. 21, peat variant: z_g = p^-1(p) of the Eq. 6 law on the cushion footprint, the + root
    # of a z^2 + k_p z - p = 0 written as terrain.sinkage (scalar math for speed)
    return 2.0 * p / (k_p + math.sqrt(k_p * k_p + 4.0 * a * p))


def _gap_to_ground(p: float, plate_gap: float, ground: tuple[float, float], params: PlenumParams) -> float:
    """Gap between the plate/skirt bottom and the ground under the cushion: g0 + z_g(p)."""
    return plate_gap + ground_sinkage(p, ground[0], ground[1], params)


def _balance_pressure(omega: float, h_leak: float, q_vol: float, params: PlenumParams,
                      plate_gap: float | None = None, ground: tuple[float, float] = (0.0, 0.0)) -> float:
    """Root p >= 0 of Q_fan(p) - Q_leak(p) - q_vol = 0 (decreasing in p); 0 if f(0) <= 0.

    With ``plate_gap`` given, the leakage gap follows the ground's sinkage under p:
    ``h = leak_gap(plate_gap + z_g(p))`` (``h_leak`` is then unused); the residual stays decreasing.
    """
    if plate_gap is None:
        def f(p: float) -> float:
            return fan_flow(p, omega, params) - leakage_flow(p, h_leak, params) - q_vol
    else:
        def f(p: float) -> float:
            h = leak_gap(_gap_to_ground(p, plate_gap, ground, params), params)
            return fan_flow(p, omega, params) - leakage_flow(p, h, params) - q_vol

    if f(0.0) <= 0.0:
        return 0.0
    # f is strictly decreasing in p: bracket from the shut-off pressure upwards
    hi = max(params.dp_max * (max(omega, 0.0) / params.omega_ref) ** 2, params.p_reg)
    while f(hi) > 0.0:  # inflow forced in by a shrinking volume beyond the shut-off pressure
        hi = 2.0 * hi + 1.0
    return brentq(f, 0.0, hi, xtol=1e-13, rtol=4 * np.finfo(float).eps, maxiter=500)


# -- P1 Eqs. 15-24 ------------------------------------------------------------------------------
def cushion_stiffness(p_f: float, A_C: float, h_i: float, gamma: float = 1.4) -> float:
    """Adiabatic cushion spring, P1 Eq. 18 [N/m].

    .. math:: k_C = \\frac{p_f \\gamma A_C}{h_i}

    ``p_f`` is the *absolute* cushion pressure (model notes).
    """
    # P1 Eq. 18
    return p_f * gamma * A_C / h_i


def final_pressure(W_ac: float, A_C: float, p_i: float = 101325.0) -> float:
    """Absolute cushion pressure carrying ``W_ac``, P1 Eq. 17: :math:`p_f = p_i + W_{ac}/A_C` [Pa]."""
    # P1 Eq. 17
    return p_i + W_ac / A_C


def compression(W_ac: float, k_C: float) -> float:
    """Static cushion compression, P1 Eq. 19: :math:`\\Delta z = W_{ac}/k_C` [m]."""
    # P1 Eq. 19
    return W_ac / k_C


def natural_frequency_fixed(k_C: float, M_ac: float) -> float:
    """Heave natural frequency on firm ground, P1 Eq. 20 [Hz].

    .. math:: f = \\frac{1}{2\\pi}\\sqrt{k_C / M_{ac}}
    """
    # P1 Eq. 20
    return math.sqrt(k_C / M_ac) / (2.0 * math.pi)


def free_surface_stiffness(A: float, rho_w: float = 1000.0, g: float = G) -> float:
    """Free-surface spring, P1 Eq. 21: :math:`k_F = \\rho_w g A` [N/m]."""
    # P1 Eq. 21
    return rho_w * g * A


def series_stiffness(k_C: float, k_F: float) -> float:
    """Cushion and free surface in series, P1 Eq. 22: :math:`1/k_T = 1/k_C + 1/k_F` [N/m]."""
    # P1 Eq. 22
    return 1.0 / (1.0 / k_C + 1.0 / k_F)


def total_heave(F: float, k_C: float, k_F: float) -> float:
    """Total heave, P1 Eq. 23: :math:`\\Delta z = \\Delta h_C + \\Delta h_F = F/k_C + F/k_F` [m]."""
    # P1 Eq. 23 with k_C dh_C = k_F dh_F = F
    return F / k_C + F / k_F


def natural_frequency_free(k_T: float, M_ac: float, M_A: float | None = None) -> float:
    """Heave natural frequency on a free surface, P1 Eq. 24 [Hz].

    .. math:: f = \\frac{1}{2\\pi}\\sqrt{\\frac{k_T}{M_{ac} + M_A}}, \\quad M_A = M_{ac} \\text{ (default)}
    """
    if M_A is None:
        M_A = M_ac
    # P1 Eq. 24
    return math.sqrt(k_T / (M_ac + M_A)) / (2.0 * math.pi)


# -- the subsystems ------------------------------------------------------------------------------
def _pressure_rate(pg: float, omega: float, plate_gap: float, ground: tuple[float, float], q_vol: float,
                   params: PlenumParams) -> float:
    """dp/dt of the gauge cushion pressure [Pa/s] (mass balance with compressibility).

    ``plate_gap`` is the plate's clearance above the undisturbed surface, ``ground`` the soil's
    (k_p, m_m) under the cushion ((0, 0): rigid); the gap to the ground is g = plate_gap + z_g(p)
    (:func:`ground_sinkage`), the volume V = A_C (h_i + max(g, 0)); ``q_vol = A_C dg0/dt`` the
    volume rate of the plate's motion.
    """
    g = _gap_to_ground(max(pg, 0.0), plate_gap, ground, params)
    vol = params.A_C * (params.h_i + max(g, 0.0))
    # V dp/dt = n (p + p_atm) (Q_fan - Q_leak - A_C dg/dt), Q_leak with h = leak_gap(g0 + z_g(p))
    q_net = fan_flow(pg, omega, params) - leakage_flow(pg, leak_gap(g, params), params) - q_vol
    dp = params.n_poly * (max(pg, 0.0) + params.p_atm) * q_net / vol
    if pg <= 0.0 and dp < 0.0:
        dp = 0.0  # the plenum cannot go below ambient
    return dp


def _phi1(z: float) -> float:
    """:math:`\varphi_1(z) = (e^z - 1)/z`, with its series near 0."""
    if abs(z) < 1e-5:
        # phi1(z) = 1 + z/2 + z^2/6 + O(z^3)
        return 1.0 + z * (0.5 + z / 6.0)
    return math.expm1(z) / z


_INPUTS = (
    Signal("fan_speed_cmd", "rad/s", "fan speed command (clipped to [0, omega_max])"),
    Signal("plate_gap", "m", "height of the skirt/plate bottom above the undisturbed ground (> 0: riding "
           "high); the plenum adds the ground's sinkage under the cushion pressure"),
    Signal("plate_gap_rate", "m/s", "rate of plate_gap (cushion volume change)"),
    Signal("ground_k_p", "N/m3", "underlying peat stiffness under the cushion (terrain; <= 0: rigid ground)"),
    Signal("ground_m_m", "N/m3", "surface mat stiffness under the cushion (terrain)"),
)
_OUTPUTS = (
    Signal("p_cushion", "Pa", "gauge cushion pressure"),
    Signal("F_lift", "N", "cushion lift p A_C"),
    Signal("Q_fan", "m3/s", "fan delivery"),
    Signal("Q_leak", "m3/s", "skirt leakage (P1 Eq. 11)"),
    Signal("h_leak", "m", "leakage gap h_c + smooth positive part of the gap to the ground plate_gap + z_g"),
    Signal("fan_speed", "rad/s", "fan speed"),
    Signal("P_fan_air", "W", "air power p Q_fan (P1 Eq. 12 P_c)"),
    Signal("P_fan_shaft", "W", "fan shaft power P_fan_air / eta_fan"),
    Signal("P_fan_electric", "W", "fan motor electrical power P_fan_shaft / eta_motor"),
    Signal("k_cushion", "N/m", "adiabatic cushion stiffness (P1 Eq. 18, absolute pressure)"),
    Signal("f_fixed", "Hz", "heave natural frequency on firm ground (P1 Eq. 20, 0 if unloaded)"),
    Signal("z_ground", "m", "sinkage z_g of the ground under the cushion pressure (P1 Eq. 21, peat variant)"),
    Signal("gap_to_ground", "m", "gap between the plate/skirt bottom and the ground under the cushion plate_gap + z_g"),
)


class _PlenumBase(Subsystem):
    params_class = PlenumParams
    inputs = _INPUTS
    outputs = _OUTPUTS

    def _fan_rate(self, omega: float, u: np.ndarray) -> float:
        p = self.params
        cmd = min(max(float(u[0]), 0.0), p.omega_max)
        # first-order lag: d omega/dt = (cmd - omega) / tau_fan
        return (cmd - omega) / p.tau_fan

    @staticmethod
    def _ground(u: np.ndarray) -> tuple[float, float]:
        return float(u[3]), float(u[4])

    def _outputs(self, pg: float, omega: float, u: np.ndarray) -> np.ndarray:
        p = self.params
        ground = self._ground(u)
        z_g = ground_sinkage(pg, ground[0], ground[1], p)
        g = float(u[1]) + z_g
        h = leak_gap(g, p)
        q_fan = fan_flow(pg, omega, p)
        q_leak = leakage_flow(pg, h, p)
        # P1 Eq. 12: P_c = p Q
        p_air = pg * q_fan
        p_shaft = p_air / p.eta_fan
        p_el = p_shaft / p.eta_motor
        # P1 Eq. 18 with the absolute pressure p_f = p_atm + p (Eq. 17)
        k_c = cushion_stiffness(p.p_atm + pg, p.A_C, p.h_i, p.n_poly)
        m_ac = pg * p.A_C / G
        # P1 Eq. 20 for the current cushion load M_ac = p A_C / g
        f_fixed = natural_frequency_fixed(k_c, m_ac) if pg * p.A_C > 1.0 else 0.0
        return np.array([pg, pg * p.A_C, q_fan, q_leak, h, omega, p_air, p_shaft, p_el, k_c, f_fixed, z_g, g])


class Plenum(_PlenumBase):
    """Dynamic air cushion: gauge pressure and fan speed are states.

    .. math::

        V \\dot p = n (p + p_{atm}) (Q_{fan} - Q_{leak} - A_C \\dot g_0), \\quad
        V = A_C (h_i + \\max(g, 0)), \\quad g = g_0 + z_g(p)

        \\dot\\omega_{fan} = (\\mathrm{clip}(\\omega_{cmd}, 0, \\omega_{max}) - \\omega_{fan}) / \\tau_{fan}

    with :math:`Q_{leak}` from P1 Eq. 11 and :math:`Q_{fan}` from the fan characteristic.
    The pressure cannot fall below ambient: its rate is set to zero at ``p <= 0`` when it
    would be negative, and each sub-step's result is clamped to ``p >= 0``.
    """
    states = (Signal("p", "Pa", "gauge cushion pressure"),
              Signal("omega_fan", "rad/s", "fan speed"))
    feedthrough = {name: ("plate_gap", "ground_k_p", "ground_m_m") for name in ("Q_leak", "h_leak", "gap_to_ground")}
    feedthrough["z_ground"] = ("ground_k_p", "ground_m_m")
    #: largest sub-step of :meth:`advance` (exponential Rosenbrock-Euler, A-stable): the
    #: pressure eigenvalue is -280 1/s typically and down to -7.6e3 1/s at spin-up
    #: (regularised square roots), which an explicit RK4 could only take at 0.2 ms.
    max_step = 5e-3
    #: relative local error per sub-step (of 1 Pa + p) that shrinks the sub-step (1e-2 until the
    #: 5.2 kPa fan of issue 16, whose faster spin-up needs 7e-3 to stay within 1.7e-4 of Radau)
    local_tolerance = 7e-3
    #: smallest sub-step [s]: accepted whatever its error estimate
    min_step = 1e-5

    def initial_state(self) -> np.ndarray:
        return np.array([self.params.p0, self.params.omega_fan0])

    def derivatives(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        pg, omega = float(x[0]), float(x[1])
        gap, gap_rate = float(u[1]), float(u[2])
        # cushion volume V = A_C (h_i + max(g, 0)), g = plate_gap + z_g(p) (in _pressure_rate)
        dp = _pressure_rate(pg, omega, gap, self._ground(u), p.A_C * gap_rate, p)
        return np.array([dp, self._fan_rate(omega, u)])

    def advance(self, t0: float, h: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State at ``t0 + h`` with the inputs held: exact fan lag, exponential pressure step.

        With the command held, the fan lag has the exact solution

        .. math:: \\omega(t + \\Delta t) = \\omega_c + (\\omega(t) - \\omega_c)\\, e^{-\\Delta t/\\tau_{fan}}

        and the (stiff, scalar) pressure equation :math:`\\dot p = f(p, \\omega)` is advanced
        by the exponential Rosenbrock-Euler method (second order, exact for linear
        :math:`f`, A-stable) with the fan speed of the sub-step's midpoint:

        .. math:: p_{k+1} = \\max\\left(0,\\; p_k + \\Delta t\\, \\varphi_1(\\Delta t J_k)\\, f_k\\right),
                  \\quad \\varphi_1(z) = \\frac{e^z - 1}{z}, \\quad J_k = \\frac{\\partial f}{\\partial p}

        (:math:`J_k` by a forward difference).  The sub-step starts at ``h / ceil(h /
        max_step)`` in every call (no state carried between calls) and is shrunk where the
        local error estimate against explicit Euler,
        :math:`e = \\Delta t\\, |\\varphi_1(\\Delta t J) - 1|\\, |f|`, exceeds
        ``local_tolerance * (1 Pa + |p|)`` (fast transients such as a spin-up from ambient);
        it never exceeds ``max_step``.  Against a Radau solution at rtol 1e-11 on the default
        run's inputs the pressure differs by at most 1.1 Pa (rms 0.24 Pa) with 2.6 sub-steps
        per 10 ms; the former RK4 needed 50 at 0.2 ms (docs/models/plenum.md).

        Raises
        ------
        ModelError
            If the step size is not positive or the state becomes non-finite.
        """
        if not h > 0.0:
            raise ModelError(f"Plenum: step size must be > 0, got {h!r}")
        p = self.params
        dt = h / max(1, math.ceil(h / self.max_step - 1e-9))
        pg, omega = float(x[0]), float(x[1])
        cmd = min(max(float(u[0]), 0.0), p.omega_max)
        gap, gap_rate = float(u[1]), float(u[2])
        ground = self._ground(u)
        q_vol = p.A_C * gap_rate
        done, k = 0.0, 0
        while h - done > 1e-12 * h:
            dt = min(dt, h - done)
            # fan speed at the sub-step's midpoint (exact lag)
            omega_mid = cmd + (omega - cmd) * math.exp(-0.5 * dt / p.tau_fan)
            f0 = _pressure_rate(pg, omega_mid, gap, ground, q_vol, p)
            # J = df/dp, forward difference
            d = 1e-6 * max(1.0, abs(pg))
            J = (_pressure_rate(pg + d, omega_mid, gap, ground, q_vol, p) - f0) / d
            phi = _phi1(dt * J)
            # local error estimate against explicit Euler: dt |phi1(dt J) - 1| |f|
            err = dt * abs(phi - 1.0) * abs(f0)
            scale = self.local_tolerance * (1.0 + abs(pg))
            k += 1
            if err <= scale or dt <= self.min_step:
                # p_{k+1} = p_k + dt phi1(dt J) f(p_k)
                pg = max(pg + dt * phi * f0, 0.0)
                # omega_{k+1} = omega_c + (omega_k - omega_c) exp(-dt / tau_fan)
                omega = cmd + (omega - cmd) * math.exp(-dt / p.tau_fan)
                done += dt
                grow = 4.0 if err == 0.0 else min(4.0, 0.9 * math.sqrt(scale / err))
                dt = min(self.max_step, dt * grow)
            else:
                dt = max(self.min_step, dt * max(0.2, 0.9 * math.sqrt(scale / err)))
            if k > 100000:
                raise ModelError(f"Plenum: more than 100000 sub-steps in the step from t={t0!r} s")
        if not (math.isfinite(pg) and math.isfinite(omega)):
            raise ModelError(f"Plenum: state became non-finite in the step from t={t0!r} s with h={h!r} s")
        return np.array([pg, omega])

    def update_discrete(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        if x[0] < 0.0:
            x = x.copy()
            x[0] = 0.0
        return x

    def outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self._outputs(max(float(x[0]), 0.0), float(x[1]), u)


class QuasiStaticPlenum(_PlenumBase):
    """Quasi-static air cushion: the pressure solves the flow balance at every instant.

    .. math:: Q_{fan}(p, \\omega_{fan}) = Q_{leak}(p, h) + A_C \\dot g, \\quad p \\ge 0

    (monotone in ``p``, unique root by brentq; ``p = 0`` if the volume grows faster than
    the fan can fill it).  Only the fan speed is a state.  For swapping studies against
    :class:`Plenum` (same parameters, inputs and outputs; ``p0`` is unused).
    """
    states = (Signal("omega_fan", "rad/s", "fan speed"),)
    feedthrough = {name: ("plate_gap", "plate_gap_rate", "ground_k_p", "ground_m_m") for name in
                   ("p_cushion", "F_lift", "Q_fan", "Q_leak", "P_fan_air", "P_fan_shaft",
                    "P_fan_electric", "k_cushion", "f_fixed", "h_leak", "z_ground", "gap_to_ground")}
    max_step = 1e-3

    def initial_state(self) -> np.ndarray:
        return np.array([self.params.omega_fan0])

    def pressure(self, omega: float, u: np.ndarray) -> float:
        """Gauge pressure of the flow balance at fan speed ``omega`` and inputs ``u`` [Pa]."""
        p = self.params
        return _balance_pressure(omega, 0.0, p.A_C * float(u[2]), p, plate_gap=float(u[1]),
                                 ground=self._ground(u))

    def derivatives(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.array([self._fan_rate(float(x[0]), u)])

    def outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        omega = float(x[0])
        return self._outputs(self.pressure(omega, u), omega, u)
