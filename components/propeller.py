"""Ducted/open pusher propeller on a DC motor: actuator-disc momentum theory (P2 Eqs. 15-22 replaced).

P2 Eq. 22 ("additional thrust = R_drag") is dimensionally wrong as printed and its
claim "0.54 kN thrust for 1.8 kW" is not reachable by momentum theory: the ideal
(loss-free) static power of a thrust T on a disc of area A is
:math:`P = T^{1.5}/\\sqrt{2\\rho A}`; for T = 540 N and P = 1.8 kW this needs
:math:`A = (T^{1.5}/P)^2/(2\\rho) = 20.2\\,m^2`, a 5.1 m diameter disc.  With the default
1.1 m propeller, 540 N would need 8.3 kW ideal (11.5 kW shaft at FM = 0.72).  This
model therefore uses momentum theory with a figure of merit and a design point sized
to P2's 1.8-2.2 kW (issue 16): about 150 N static thrust at 180 rad/s, 2.03 kW electrical
at 12 V (2.16 kW and 151 N at 10 km/h).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._params import Parameters, param
from ._subsystem import Signal, Subsystem

__all__ = ["PropellerParams", "Propeller", "induced_velocity", "ideal_power", "shaft_power"]


@dataclass(frozen=True)
class PropellerParams(Parameters):
    """Parameters of the propeller and its DC drive motor."""
    D: float = param(1.1, "m", "assumption: 1.1 m pusher propeller fitting the 0.8 m-wide body "
                     "(P2's 0.54 kN for 1.8 kW would need D = 5.1 m, see module docstring)",
                     low=0.0, low_open=True, high=5.0, doc="propeller diameter")
    FM: float = param(0.72, "1", "assumption: figure of merit 0.7-0.75 typical for a good open propeller",
                      low=0.0, low_open=True, high=1.0, doc="figure of merit (static ideal / shaft power)")
    k_T: float = param(150.0 / 180.0 ** 2, "N.s2/rad2", "assumption: design point T = 150 N at 180 rad/s "
                       "(1720 rpm, tip speed 99 m/s), sized to P2's 1.8-2.2 kW: 2.03 kW static, 2.16 kW at "
                       "10 km/h at 12 V", low=0.0, low_open=True,
                       doc="thrust coefficient, T = k_T omega^2")
    J: float = param(0.3, "kg.m2", "assumption: 1.1 m wooden/composite propeller (~0.25 kg m2) + motor rotor",
                     low=0.0, low_open=True, doc="rotor + motor inertia")
    R_a: float = param(0.0085, "Ohm", "assumption: 2 kW 12 V DC motor; 1.5 V drop at ~170 A design current",
                       low=0.0, low_open=True, doc="armature resistance")
    K_e: float = param(0.058, "V.s/rad", "assumption: 10.5 V back-emf at the 180 rad/s design speed "
                       "(K_t = K_e in SI)", low=0.0, low_open=True, doc="back-emf constant = torque constant")
    b: float = param(1e-3, "N.m.s/rad", "assumption: bearing/brush viscous loss", low=0.0,
                     doc="viscous loss coefficient")
    rho: float = param(1.20, "kg/m3", "P1 Table 1", low=0.0, low_open=True, doc="air density")
    v_max: float = param(12.8, "V", "assumption: the ESC's output is at most the full-charge bus "
                         "voltage of a 12 V lead-acid pack; no bus-voltage input, so that the "
                         "propeller and the battery form no algebraic loop",
                         low=0.0, low_open=True, doc="largest motor voltage the ESC delivers")
    omega0: float = param(0.0, "rad/s", "assumption: propeller starts at rest", low=0.0,
                          doc="initial speed")
    i_max: float = param(255.0, "A", "assumption: the ESC limits the current to 1.5x the ~170 A design current "
                         "(a spin-up from rest at 12 V would otherwise draw 12 V / R_a = 1.4 kA, issue 16)",
                         low=0.0, low_open=True, doc="current limit of the motor controller")

    @property
    def area(self) -> float:
        """Disc area :math:`A = \\pi D^2/4` [m2]."""
        return math.pi * self.D ** 2 / 4.0


def induced_velocity(T: float, V: float, rho: float, A: float) -> float:
    """Induced velocity at the disc with axial inflow ``V`` (momentum theory) [m/s].

    .. math:: v_i = -\\frac{V}{2} + \\sqrt{\\frac{V^2}{4} + \\frac{T}{2\\rho A}}
    """
    # actuator disc: T = 2 rho A (V + v_i) v_i, solved for v_i
    return -0.5 * V + math.sqrt(0.25 * V * V + max(T, 0.0) / (2.0 * rho * A))


def ideal_power(T: float, V: float, rho: float, A: float) -> float:
    """Ideal (momentum theory) power :math:`P_{ideal} = T (V + v_i)` [W]; :math:`T^{1.5}/\\sqrt{2\\rho A}` at V = 0."""
    # P_ideal = T (V + v_i)
    return T * (V + induced_velocity(T, V, rho, A))


def shaft_power(T: float, V: float, rho: float, A: float, FM: float) -> float:
    """Shaft power: useful power plus induced power over the figure of merit [W].

    .. math:: P_{shaft} = T V + T v_i / FM
    """
    # P_shaft = T V + T v_i / FM (FM applied to the induced part only)
    return T * V + T * induced_velocity(T, V, rho, A) / FM


class Propeller(Subsystem):
    """Propeller on a one-quadrant DC drive.

    .. math::

        V_m = \\mathrm{clip}(V_{cmd}, 0, v_{max}), \\quad
        i = \\mathrm{clip}\\!\\left(\\frac{V_m - K_e\\omega}{R_a}, 0, i_{max}\\right)
        \\ (V_m = K_e\\omega + R_a i_{max} \\text{ at the limit})

        J\\dot\\omega = K_t i - Q_{aero} - b\\omega, \\quad
        T = k_T \\omega^2, \\quad Q_{aero} = k_T\\omega (V + v_i/FM)

    No regeneration: the chopper only drives; when the back-emf exceeds ``V_m`` the current
    is zero (freewheeling), so ``P_electric = V_m i >= 0``.  ``Q_aero = P_shaft/omega``
    is written as :math:`k_T \\omega (V + v_i/FM)`, finite as :math:`\\omega \\to 0`.
    """
    params_class = PropellerParams
    states = (Signal("omega", "rad/s", "propeller speed"),)
    inputs = (Signal("voltage_cmd", "V", "motor terminal voltage command (clipped to [0, v_max]; "
                                         "the controller limits it to the measured bus voltage)"),
              Signal("v_air", "m/s", "axial inflow speed (vehicle speed)"))
    outputs = (Signal("thrust", "N", "propeller thrust k_T omega^2"),
               Signal("omega", "rad/s", "propeller speed"),
               Signal("P_shaft", "W", "aerodynamic shaft power T V + T v_i / FM"),
               Signal("P_ideal", "W", "momentum-theory ideal power T (V + v_i)"),
               Signal("P_electric", "W", "motor electrical input V_m i (>= 0, no regeneration)"),
               Signal("current", "A", "motor current"),
               Signal("torque", "N.m", "motor torque K_t i"))
    feedthrough = {"P_shaft": ("v_air",), "P_ideal": ("v_air",),
                   "P_electric": ("voltage_cmd",), "current": ("voltage_cmd",),
                   "torque": ("voltage_cmd",)}
    #: speed time constant ~0.9 s (|lambda| = 1.3 1/s on the default run): RK4 at 10 ms
    max_step = 1e-2
    scalar_state = True  # derivatives index x and u element-wise

    def __init__(self, params: PropellerParams | None = None):
        super().__init__(params)
        #: disc area pi D^2 / 4 [m2] (a property of the parameters: computed once)
        self._area = self.params.area

    def initial_state(self) -> np.ndarray:
        return np.array([self.params.omega0])

    def _motor(self, omega: float, u: np.ndarray) -> tuple[float, float]:
        p = self.params
        # the ESC regulates the motor voltage to the command, at most v_max
        v_m = min(max(float(u[0]), 0.0), p.v_max)
        # i = (V_m - K_e omega) / R_a, one-quadrant: i >= 0, limited to i_max by the ESC
        i = (v_m - p.K_e * omega) / p.R_a
        if i > p.i_max:
            # current limit: the ESC lowers its output voltage to K_e omega + R_a i_max
            return p.K_e * omega + p.R_a * p.i_max, p.i_max
        return v_m, max(i, 0.0)

    def _aero(self, omega: float, V: float) -> tuple[float, float, float, float]:
        p = self.params
        w = max(omega, 0.0)
        # T = k_T omega^2
        T = p.k_T * w * w
        v_i = induced_velocity(T, V, p.rho, self._area)
        # Q_aero = P_shaft / omega = k_T omega (V + v_i / FM)
        Q = p.k_T * w * (V + v_i / p.FM)
        return T, v_i, Q, T * (V + v_i)

    def derivatives(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        omega = float(x[0])
        _, i = self._motor(omega, u)
        _, _, Q, _ = self._aero(omega, float(u[1]))
        # J d omega/dt = K_t i - Q_aero - b omega
        return np.array([(p.K_e * i - Q - p.b * omega) / p.J])

    def outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        omega = float(x[0])
        v_m, i = self._motor(omega, u)
        T, v_i, Q, P_ideal = self._aero(omega, float(u[1]))
        return np.array([T, omega, Q * max(omega, 0.0), P_ideal, v_m * i, i, p.K_e * i])

    def steady_speed(self, voltage: float, v_air: float = 0.0) -> float:
        """Speed where motor torque balances aero and viscous torque at ``voltage`` [rad/s]."""
        from scipy.optimize import brentq
        p = self.params
        u = np.array([voltage, v_air])
        top = voltage / p.K_e
        if top <= 0.0:
            return 0.0
        return brentq(lambda w: self.derivatives(0.0, np.array([w]), u)[0], 0.0, top,
                      xtol=1e-14, rtol=4 * np.finfo(float).eps)
