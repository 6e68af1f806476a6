"""12 V electrical system: lead-acid pack (Thevenin), track drive motors, IC-engine recharger.

Battery: 8 x 12 V lead-acid in parallel (P1/P2), modelled as one Thevenin equivalent
circuit (open-circuit voltage :math:`v_{oc}(SOC)`, series :math:`R_0`, one
:math:`R_1 C_1` branch).  Thevenin is chosen because it gives the *dynamic* terminal
voltage (instant IR drop plus the slow polarisation recovery) that the bus sensors and
the estimator see, with two states and parameters that a datasheet or a pulse test
provides.  Peukert's law (capacity falling with discharge rate) is a capacity-rate
effect not implemented here: the capacity is the nominal 20 h capacity (see docs).

Per-battery values are combined to the pack: :math:`R_{pack} = R/n`, :math:`C_{pack} = n C`,
capacity :math:`n C_{Ah}`.

Track drive: two DC motors (0.5 kW @ 2.94 N m each, P1/P2) driving both tracks alike
through a gear of ratio G (one sprocket speed state).  Recharger: an IC engine
(2.5 kW @ 4000 rpm, P1/P2) with an alternator, switched on below ``soc_engine_on`` and
off above ``soc_engine_off`` (hysteresis, a discrete state).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._params import Parameters, param
from ._subsystem import Signal, Subsystem
from .errors import ModelError, ParameterError

__all__ = ["ElectricalParams", "Electrical", "ocv", "battery_current"]


@dataclass(frozen=True)
class ElectricalParams(Parameters):
    """Parameters of the battery pack, the track drive and the recharger."""
    n_batt: int = param(8, "1", "P1/P2: 8 lead-acid batteries in parallel", low=1, high=64,
                        doc="number of 12 V batteries in parallel")
    C_Ah: float = param(75.0, "Ah", "assumption: typical 12 V deep-cycle battery (20 h rate)",
                        low=0.0, low_open=True, doc="capacity of one battery")
    v_oc_empty: float = param(11.8, "V", "assumption: typical 12 V lead-acid rest voltage at 0 % SOC",
                              low=0.0, low_open=True, doc="open-circuit voltage at SOC = 0")
    v_oc_full: float = param(12.8, "V", "assumption: typical 12 V lead-acid rest voltage at 100 % SOC",
                             low=0.0, low_open=True, doc="open-circuit voltage at SOC = 1")
    R0: float = param(0.008, "Ohm", "assumption: 75 Ah deep-cycle datasheet range 5-10 mOhm",
                      low=0.0, low_open=True, doc="series resistance of one battery")
    R1: float = param(0.004, "Ohm", "assumption: polarisation resistance ~ R0/2 (pulse tests)",
                      low=0.0, low_open=True, doc="Thevenin RC-branch resistance of one battery")
    C1: float = param(15000.0, "F", "assumption: R1 C1 = 60 s polarisation time constant",
                      low=0.0, low_open=True, doc="Thevenin RC-branch capacitance of one battery")
    soc0: float = param(1.0, "1", "assumption: fully charged at the start", low=0.0, high=1.0,
                        doc="initial state of charge")
    soc_engine_on: float = param(0.3, "1", "assumption: start the recharger at 30 % SOC (deep-cycle limit)",
                                 low=0.0, high=1.0, doc="SOC below which the engine starts")
    soc_engine_off: float = param(0.8, "1", "assumption: stop the recharger at 80 % SOC "
                                  "(end of bulk charge)", low=0.0, high=1.0,
                                  doc="SOC above which the engine stops")
    P_engine: float = param(2500.0, "W", "P1/P2: IC engine 2.5 kW @ 4000 rpm", low=0.0,
                            doc="engine shaft power when running")
    eta_alt: float = param(0.6, "1", "assumption: automotive claw-pole alternator 0.5-0.65", low=0.0,
                           high=1.0, doc="alternator efficiency (electric out / shaft in)")
    R_a: float = param(0.02, "Ohm", "derived: (12 V - K_e 170 rad/s) / (2.94 N m / K_t) ~ 0.02 Ohm",
                       low=0.0, low_open=True, doc="track motor armature resistance")
    K_e: float = param(0.065, "V.s/rad", "derived: 0.5 kW @ 2.94 N m gives 170 rad/s rated; "
                       "~11 V back-emf there at 12 V: K_e = K_t = 0.065", low=0.0, low_open=True,
                       doc="track motor back-emf constant = torque constant")
    G: float = param(6.0, "1", "assumption: 10 km/h = 27.8 rad/s at r = 0.1 m maps to ~167 rad/s motor",
                     low=0.0, low_open=True, doc="gear ratio motor : sprocket")
    eta_g: float = param(0.9, "1", "assumption: chain/spur reduction efficiency", low=0.0, low_open=True,
                         high=1.0, doc="gear efficiency")
    r_sprocket: float = param(0.1, "m", "assumption: sprocket pitch radius (same value as the vehicle's)",
                              low=0.0, low_open=True, doc="sprocket radius")
    J: float = param(0.5, "kg.m2", "assumption: sprockets, track belts (2 x 20 kg at r) and 2 motor rotors "
                     "x G^2, referred to the sprocket", low=0.0, low_open=True,
                     doc="drive inertia at the sprocket")
    b: float = param(0.05, "N.m.s/rad", "assumption: bearing/track viscous loss at the sprocket", low=0.0,
                     doc="viscous loss coefficient at the sprocket")
    omega_s0: float = param(0.0, "rad/s", "assumption: starts at rest", doc="initial sprocket speed")
    P_motor_rated: float = param(500.0, "W", "P1/P2: two DC track motors, 0.50 kW @ 2.94 N m each",
                                 low=0.0, low_open=True, doc="continuous rating of one track motor")
    tau_motor_rated: float = param(2.94, "N.m", "P1/P2: 0.50 kW @ 2.94 N m", low=0.0, low_open=True,
                                   doc="rated torque of one track motor")
    overload: float = param(2.5, "1", "assumption: brushed DC traction motors take 2-3x rated current for the "
                            "seconds of a start (2.5x; the default run's start peaks at 2.2x, its steady drive "
                            "needs < 1x), with the chopper limiting the current above it; docs/models/electrical.md "
                            "on why 1.5x destabilises Jacobi coupling", low=1.0, high=5.0,
                            doc="current limit of each track-motor chopper as a multiple of the rated current")

    def validate(self) -> None:
        if not self.v_oc_full > self.v_oc_empty:
            raise ParameterError("ElectricalParams.v_oc_full", self.v_oc_full,
                                 f"> v_oc_empty = {self.v_oc_empty:g} V")
        if not self.soc_engine_off > self.soc_engine_on:
            raise ParameterError("ElectricalParams.soc_engine_off", self.soc_engine_off,
                                 f"> soc_engine_on = {self.soc_engine_on:g} (hysteresis)")

    # pack values (parallel combination)
    @property
    def R0_pack(self) -> float:
        return self.R0 / self.n_batt

    @property
    def R1_pack(self) -> float:
        return self.R1 / self.n_batt

    @property
    def C1_pack(self) -> float:
        return self.C1 * self.n_batt

    @property
    def i_motor_rated(self) -> float:
        """Rated current of one track motor tau_rated / K_t [A] (45.2 A; K_t = K_e in SI)."""
        return self.tau_motor_rated / self.K_e

    @property
    def i_motor_max(self) -> float:
        """Chopper current limit of one track motor, overload x rated [A] (67.8 A)."""
        return self.overload * self.i_motor_rated

    @property
    def capacity_C(self) -> float:
        """Pack capacity [C] = 3600 n C_Ah."""
        return 3600.0 * self.n_batt * self.C_Ah


def ocv(soc: float, params: ElectricalParams) -> float:
    """Open-circuit voltage, linear in SOC [V]: :math:`v_{oc} = v_0 + (v_{100} - v_0)\\,SOC`."""
    s = min(max(soc, 0.0), 1.0)
    return params.v_oc_empty + (params.v_oc_full - params.v_oc_empty) * s


def battery_current(P: float, E: float, R0: float) -> float:
    """Battery current delivering power ``P`` at the terminals [A] (smaller root).

    .. math:: R_0 i^2 - E i + P = 0, \\quad E = v_{oc} - v_{rc}
              \\;\\Rightarrow\\; i = \\frac{2P}{E + \\sqrt{E^2 - 4 R_0 P}}

    Raises
    ------
    ModelError
        If there is no real root: the pack cannot deliver ``P``.
    """
    disc = E * E - 4.0 * R0 * P
    if disc < 0.0 or E <= 0.0:
        raise ModelError(f"battery cannot deliver {P:.6g} W (E = {E:.6g} V, R0 = {R0:.6g} Ohm): "
                         f"maximum is {E * E / (4 * R0) if E > 0 else 0.0:.6g} W")
    # smaller root of R0 i^2 - E i + P = 0, in the cancellation-free form
    return 2.0 * P / (E + math.sqrt(disc))


class Electrical(Subsystem):
    """Battery pack + track drive + recharger on one 12 V bus.

    .. math::

        V_m = \\mathrm{clip}(V_{cmd}, 0, v_{bus}), \\quad i_m = \\mathrm{clip}((V_m - K_e G\\omega_s)/R_a, 0, i_{max}),
        \\quad i_{max} = k_{ol}\\,\\tau_{rated}/K_t

        J\\dot\\omega_s = 2 G \\eta_g K_t i_m - F_{traction} r - b\\omega_s

        P = 2 V_m i_m + P_{fan} + P_{prop} - P_{charge}, \\quad
        R_0 i^2 - (v_{oc} - v_{rc}) i + P = 0, \\quad v_{bus} = v_{oc} - v_{rc} - R_0 i

        \\dot{SOC} = -i/(3600 C_{Ah}), \\quad \\dot v_{rc} = i/C_1 - v_{rc}/(R_1 C_1),
        \\quad \\dot E_{drawn} = v_{bus} i, \\quad \\dot E_{charged} = P_{charge}

    (pack values).  Each motor's chopper limits its current to ``overload`` times the rated
    current (2.94 N m / K_t = 45.2 A; 67.8 A at the default 1.5): above it the chopper lowers the
    motor voltage to ``e + R_a i_max``.  When the command exceeds the bus voltage the motors sit on the bus,
    and ``v_bus`` solves the motor/battery loop in closed form.  No regeneration
    (``i_m >= 0``).  ``E_drawn`` is net (it falls while the engine charges the battery),
    so ``E_drawn + E_charged`` = energy delivered to the loads.  A flat battery
    (``SOC <= 0``) disconnects the track motors (``V_m = 0``) and SOC cannot fall further;
    the other loads are still supplied at ``v_oc(0)`` (their controllers must shed them).
    ``engine_on`` is a discrete state (held during each sub-step, updated with
    hysteresis after it); its initial value is ``soc0 < soc_engine_on``.
    """
    params_class = ElectricalParams
    states = (Signal("soc", "1", "state of charge"),
              Signal("v_rc", "V", "voltage of the Thevenin RC branch"),
              Signal("omega_sprocket", "rad/s", "sprocket speed (both tracks)"),
              Signal("engine_on", "1", "recharger running (0/1, discrete)"),
              Signal("E_drawn", "J", "net energy delivered by the battery, integral of v_bus i_batt"),
              Signal("E_charged", "J", "energy delivered by the engine/alternator"))
    inputs = (Signal("track_voltage_cmd", "V", "track motor terminal voltage command"),
              Signal("F_traction", "N", "tractive effort of both tracks (load on the sprockets)"),
              Signal("P_fan_electric", "W", "fan motor electrical load"),
              Signal("P_prop_electric", "W", "propeller motor electrical load"))
    outputs = (Signal("omega_sprocket", "rad/s", "sprocket speed"),
               Signal("v_bus", "V", "bus (battery terminal) voltage"),
               Signal("i_batt", "A", "battery current (> 0 discharging)"),
               Signal("soc", "1", "state of charge"),
               Signal("v_oc", "V", "battery open-circuit voltage"),
               Signal("i_motor", "A", "current of one track motor"),
               Signal("tau_motor", "N.m", "torque of one track motor"),
               Signal("P_track_electric", "W", "electrical power of both track motors"),
               Signal("P_track_mech", "W", "mechanical power at the sprockets 2 G eta_g tau omega_s"),
               Signal("P_battery", "W", "battery terminal power v_bus i_batt"),
               Signal("P_charge", "W", "alternator output power"),
               Signal("engine_on", "1", "recharger running (0/1)"),
               Signal("E_drawn", "J", "net energy delivered by the battery"),
               Signal("E_charged", "J", "energy delivered by the alternator"),
               Signal("E_drawn_Wh", "Wh", "E_drawn in watt-hours"),
               Signal("battery_flat", "1", "1 when SOC <= 0 (track motors disconnected)"),
               # the track speed from the sprocket state, with no direct feedthrough: fed to the
               # terrain's shear displacement, it keeps the loop sprocket speed -> soil shear ->
               # traction -> sprocket torque free of a one-step lag in masters that read outputs
               # right after doStep (docs/ssp.md, "The default system in libcosim")
               Signal("v_track", "m/s", "track speed r_sprocket omega_sprocket (from the state: no feedthrough)"))
    _BUS = ("track_voltage_cmd", "P_fan_electric", "P_prop_electric")
    feedthrough = {"v_bus": _BUS, "i_batt": _BUS, "i_motor": _BUS, "tau_motor": _BUS,
                   "P_track_electric": _BUS, "P_track_mech": _BUS, "P_battery": _BUS}
    #: own-state eigenvalues with the inputs held: sprocket speed -27.5 1/s (motor back-emf
    #: and gear), RC branch -1/(R1 C1): RK4 at 10 ms has |lambda| dt <= 0.28, local error
    #: ~ (lambda dt)^5 / 120 = 1.4e-5 of the transient per step (the 60 s energy balance of
    #: tests/test_electrical.py closes to 1.1e-6, 0.4e-6 at 5 ms)
    max_step = 1e-2
    scalar_state = True  # derivatives index x and u element-wise

    #: the names of :meth:`bus`'s values, in the order of the internal tuple
    _BUS_VALUES = ("v_oc", "v_bus", "i", "v_m", "i_m", "tau", "P_charge", "P_track", "flat")

    def __init__(self, params: ElectricalParams | None = None):
        super().__init__(params)
        p = self.params
        # pack values and products of parameters the bus and the rates use (computed once)
        self._R0 = p.R0_pack
        self._i_lim = p.i_motor_max
        self._emf_per_omega = p.K_e * p.G
        self._P_alt = p.P_engine * p.eta_alt
        self._capacity = p.capacity_C
        self._C1 = p.C1_pack
        self._R1C1 = p.R1_pack * p.C1_pack
        self._drive_gain = 2.0 * p.G * p.eta_g

    def initial_state(self) -> np.ndarray:
        p = self.params
        on = 1.0 if p.soc0 < p.soc_engine_on else 0.0
        return np.array([p.soc0, 0.0, p.omega_s0, on, 0.0, 0.0])

    # -- the bus -------------------------------------------------------------------------
    def bus(self, x: np.ndarray, u: np.ndarray) -> dict[str, float]:
        """Solve the bus at state ``x`` and inputs ``u``: voltages, currents and powers.

        Returns
        -------
        dict
            ``v_oc, v_bus, i, v_m, i_m, tau, P_charge, P_track, flat``.
        """
        return dict(zip(self._BUS_VALUES, self._bus(x, u)))

    def _bus(self, x: np.ndarray, u: np.ndarray) -> tuple[float, ...]:
        """:meth:`bus`'s values as a tuple, in the order of ``_BUS_VALUES``."""
        p = self.params
        soc, v_rc, omega_s, on = float(x[0]), float(x[1]), float(x[2]), float(x[3])
        v_oc = ocv(soc, p)
        E = v_oc - v_rc
        R0 = self._R0
        flat = soc <= 0.0
        p_charge = self._P_alt if on >= 0.5 else 0.0
        p_other = float(u[2]) + float(u[3]) - p_charge
        # back-emf of one motor: e = K_e G omega_s
        e = self._emf_per_omega * omega_s
        cmd = 0.0 if flat else max(float(u[0]), 0.0)

        i_lim = self._i_lim
        R_a = p.R_a

        v_m = cmd
        # i_m = (V_m - K_e G omega_s) / R_a, no regeneration
        i_m = max((v_m - e) / R_a, 0.0)
        if i_m > i_lim:
            # chopper current limit: i_m = overload i_rated at V_m = e + R_a i_max (< command)
            i_m = i_lim
            v_m = e + p.R_a * i_lim
        # bus power: P = 2 V_m i_m + P_fan + P_prop - P_charge
        P = 2.0 * v_m * i_m + p_other
        try:
            i = battery_current(P, E, R0)
            v_bus = E - R0 * i
        except ModelError:
            v_bus = -math.inf  # the command cannot be met: try the saturated case
        if v_bus < v_m:
            # command above the bus voltage: motors on the bus, V_m = v_bus solves
            # v (E - v)/R0 = 2 v (v - e)/R_a + P_other  (i_m > 0), else v (E - v)/R0 = P_other
            a = 1.0 / R0 + 2.0 / p.R_a
            bq = E / R0 + 2.0 * e / p.R_a
            disc = bq * bq - 4.0 * a * p_other
            if disc < 0.0:
                raise ModelError(f"battery cannot supply the track motors and {p_other:.6g} W")
            v = (bq + math.sqrt(disc)) / (2.0 * a)
            if v <= e:
                i = battery_current(p_other, E, R0)
                v = E - R0 * i
            if v > cmd:
                raise ModelError(f"battery cannot supply {P:.6g} W at the commanded track voltage")
            v_m = v
            # i_m = (V_m - K_e G omega_s) / R_a, no regeneration
            i_m = max((v_m - e) / R_a, 0.0)
            if i_m > i_lim:
                # current limit below the bus voltage (cannot happen above: v_m < bus)
                i_m = i_lim
                v_m = e + p.R_a * i_lim
            P = 2.0 * v_m * i_m + p_other
            i = battery_current(P, E, R0)
            v_bus = E - R0 * i
        # v_bus = v_oc - v_rc - R0 i
        tau = p.K_e * i_m
        return (v_oc, v_bus, i, v_m, i_m, tau, p_charge, 2.0 * v_m * i_m, 1.0 if flat else 0.0)

    def derivatives(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        _, v_bus, i, _, _, tau, p_charge, _, _ = self._bus(x, u)
        # dSOC/dt = -i / (3600 C_Ah,pack); a flat battery cannot discharge further
        dsoc = -i / self._capacity
        if (x[0] <= 0.0 and dsoc < 0.0) or (x[0] >= 1.0 and dsoc > 0.0):
            dsoc = 0.0
        # dv_rc/dt = i / C1 - v_rc / (R1 C1)
        dv_rc = i / self._C1 - float(x[1]) / self._R1C1
        # J d omega_s/dt = 2 G eta_g tau - F_traction r - b omega_s
        domega = (self._drive_gain * tau - float(u[1]) * p.r_sprocket - p.b * float(x[2])) / p.J
        return np.array([dsoc, dv_rc, domega, 0.0, v_bus * i, p_charge])

    def update_discrete(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        x = x.copy()
        x[0] = min(max(x[0], 0.0), 1.0)
        # hysteresis: on below soc_engine_on, off above soc_engine_off
        if x[0] < p.soc_engine_on:
            x[3] = 1.0
        elif x[0] > p.soc_engine_off:
            x[3] = 0.0
        return x

    def outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self.params
        v_oc, v_bus, i, _, i_m, tau, p_charge, P_track, flat = self._bus(x, u)
        omega_s = float(x[2])
        return np.array([
            omega_s, v_bus, i, float(x[0]), v_oc, i_m, tau, P_track,
            self._drive_gain * tau * omega_s, v_bus * i, p_charge, float(x[3]),
            float(x[4]), float(x[5]), float(x[4]) / 3600.0, flat, p.r_sprocket * omega_s])
