"""The default vehicle system as data: components, connections, scenario.

Everything here is plain data (lists, dicts) turned into a
:class:`~heactv.system.engine.description.System` by :func:`default_system`, so a scenario is
changed by editing data (``system.set("terrain.patch1.k_p", ...)``, ``system.add(...)``,
``system.connect(...)``), never code.

The FMUs are the subsystem FMUs built by :mod:`heactv.fmus.build` into the default
build folder (built when missing or stale: the FMU does not carry the current code hash).

Scenario (the paper's loaded vehicle on Sarawak peat): payload weight 3433.5 N, target
speed 10 km/h, run of 50 m (stop condition ``vehicle.x >= 50``), a softer patch from 15 m
to 35 m where k_p and m_m are halved.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from ...fmus.build import ensure_fmus
from ..engine.description import Component, Experiment, System
from ..engine.errors import FMUFileError
from .timing import estimator_timing

__all__ = ["COMPONENTS", "CONNECTIONS", "CONTROLLER_CONNECTIONS", "SCENARIO", "default_system", "plain_system",
           "SOIL_SARAWAK", "ESTIMATION_COMPONENTS", "SENSOR_CONNECTIONS", "ESTIMATOR_CONNECTIONS",
           "ESTIMATED_CONTROLLER_CONNECTIONS", "ESTIMATION", "estimation_parameters", "scenario_parameters",
           "load_balance_parameters"]

#: components of the plain system (FMU name = subsystem name)
COMPONENTS: tuple[str, ...] = ("vehicle", "terrain", "plenum", "propeller", "electrical", "controller")

#: docs/architecture.md, "Signals between the subsystems" (source output, target input)
CONNECTIONS: tuple[tuple[str, str], ...] = (
    ("vehicle.x", "terrain.x"),
    ("vehicle.z", "terrain.z"),
    ("vehicle.z_dot", "terrain.z_dot"),
    ("vehicle.slip", "terrain.slip"),
    ("vehicle.v", "terrain.v"),
    # terrain's shear-displacement state needs the track speed (not in the architecture table)
    # from the electrical system's sprocket state, not vehicle.v_track (r times the vehicle's
    # input omega_sprocket, a direct feedthrough): see docs/ssp.md, "The default system in libcosim"
    ("electrical.v_track", "terrain.v_track"),
    ("plenum.F_lift", "terrain.F_cushion"),
    ("terrain.F_traction", "vehicle.F_traction"),
    ("terrain.R_motion", "vehicle.R_motion"),
    ("terrain.F_support", "vehicle.F_support"),
    ("plenum.F_lift", "vehicle.F_lift"),
    ("propeller.thrust", "vehicle.T_prop"),
    ("electrical.omega_sprocket", "vehicle.omega_sprocket"),
    # cushion-ground contact (issue 16): the vehicle's plate height above the undisturbed surface
    # goes to the terrain (the plate's soil reaction back to the vehicle) and to the plenum, which
    # adds the sinkage of the ground under its own pressure with the terrain's soil (the same law
    # as the terrain's, evaluated inside the plenum's stiff pressure step: an explicit exchange of
    # the gap through the terrain made a period-2 oscillation at 10 ms)
    ("vehicle.plate_clearance", "terrain.plate_clearance"),
    ("vehicle.plate_clearance", "plenum.plate_gap"),
    ("terrain.ground_k_p", "plenum.ground_k_p"),
    ("terrain.ground_m_m", "plenum.ground_m_m"),
    ("terrain.F_plate_soil", "vehicle.F_plate_soil"),
    ("vehicle.plate_gap_rate", "plenum.plate_gap_rate"),
    ("vehicle.v", "propeller.v_air"),
    ("terrain.F_traction", "electrical.F_traction"),
    ("plenum.P_fan_electric", "electrical.P_fan_electric"),
    ("propeller.P_electric", "electrical.P_prop_electric"),
    ("controller.track_voltage_cmd", "electrical.track_voltage_cmd"),
    ("controller.fan_speed_cmd", "plenum.fan_speed_cmd"),
    ("controller.prop_voltage_cmd", "propeller.voltage_cmd"),
)

#: the controller's inputs in the plain system (true values; no sensors/estimator)
CONTROLLER_CONNECTIONS: tuple[tuple[str, str], ...] = (
    ("vehicle.v", "controller.v"),
    ("vehicle.slip", "controller.slip"),
    ("vehicle.z", "controller.z"),
    ("plenum.p_cushion", "controller.p_cushion"),
    ("electrical.v_bus", "controller.v_bus"),
)

#: components added by ``estimation=True``.  Declared after the plant and the controller, which
#: is their Gauss-Seidel order (the system is one strongly connected group: declaration order,
#: :func:`heactv.system.engine.graph.gauss_seidel_order`): under Gauss-Seidel the sensors sample
#: the plant's state of the end of the step and the estimator receives those samples in the same
#: step (:mod:`heactv.system.vehicle.timing`).
ESTIMATION_COMPONENTS: tuple[str, ...] = ("sensors", "estimator")

#: docs/architecture.md, "Controller, sensors, estimator": the truth into the sensors
SENSOR_CONNECTIONS: tuple[tuple[str, str], ...] = (
    ("electrical.omega_sprocket", "sensors.omega_sprocket"),
    ("vehicle.v", "sensors.v"),
    ("vehicle.a_x", "sensors.a_x"),
    ("vehicle.z", "sensors.z"),
    ("plenum.p_cushion", "sensors.p_cushion"),
    ("electrical.v_bus", "sensors.v_bus"),
    ("electrical.i_batt", "sensors.i_batt"),
)

#: the measurements (and their validity flags) into the estimator, and the controller's fan
#: command, which the flow balance of sinkage_model 3 puts through the plenum's fan lag
ESTIMATOR_CONNECTIONS: tuple[tuple[str, str], ...] = tuple(
    (f"sensors.{n}_{kind}", f"estimator.{n}_{kind}")
    for n in ("omega_sprocket", "v", "a_x", "z", "p_cushion") for kind in ("meas", "valid")) + (
    ("controller.fan_speed_cmd", "estimator.fan_speed_cmd"),)

#: the controller's inputs with sensors and estimator (replace CONTROLLER_CONNECTIONS)
ESTIMATED_CONTROLLER_CONNECTIONS: tuple[tuple[str, str], ...] = (
    ("estimator.v_hat", "controller.v"),
    ("estimator.slip_hat", "controller.slip"),
    ("estimator.z_hat", "controller.z"),
    ("sensors.p_cushion_meas", "controller.p_cushion"),
    ("sensors.v_bus_meas", "controller.v_bus"),
)

#: The one place of the sensor/estimator data.  The sensors' sigmas and rates, the
#: accelerometer noise and bias random walk, the grid origin t0 and the sprocket radius are
#: written into BOTH the sensors and the estimator by :func:`estimation_parameters` (the
#: estimator's measurement model must match the sensors).  ``sensors`` entries not given
#: here keep the sensors' defaults (components/sensors.py SOURCES), which are copied too.
#: The process-noise intensities ``q_slip``, ``q_z`` were tuned on the tuning seeds
#: (heactv.system.studies.estimation.TUNING_SEEDS), never on the evaluation seeds.
ESTIMATION: dict[str, Any] = {
    "seed": 0,                 # sensors' noise seed (evaluate-estimator varies it)
    "t0": 0.0,                 # origin of every sample grid [s]
    "filter_type": 0,          # 0 EKF, 1 UKF
    "estimator_rate_hz": 100.0,
    "sensors": {},             # {"v": {"sigma": 0.05, "rate": 10.0}, ...}: overrides of the sensor defaults
    "q_slip": 0.1,             # [1/s] tune()'s optimum (flat for the EKF; the UKF needs it: 2.0 -> 0.7 pp)
    "q_z": 1e-3,               # [m2/s3]
    "v_min_encoder": 1.0,      # [m/s] no encoder update near standstill (start-up slip swings)
    # the sinkage IMM with the cushion pressure and the plenum's flow balance (docs/estimation.md,
    # "Sinkage model 3").  The ground under the cushion sinks under the cushion pressure (issue 16):
    # its soil is the base soil times the heave balance's scale (cushion_soil 2; on the base soil
    # alone the soft patch biased the estimate by ~28 mm).  That scale holds at rest, so the balance
    # updates only the quiet model, while it is the likelier one, and within the 3-sigma gate; no
    # bias low-pass (it absorbed the transients).  sigma_flow and the IMM's q_z_*, p_stay_quiet:
    # tune() on the tuning seeds (docs/estimation.md, "Tuning"); p_stay_manoeuvre from a replay
    # of seeds 1000-1003 with the gates
    "sinkage_model": 3,
    "cushion_soil": 2,
    "flow_models": 1,
    "flow_mu_min": 0.5,
    "flow_gate": 9.0,
    "tau_flow_bias": 0.0,
    "sigma_flow": 0.08,
    "q_z_quiet": 1e-6,
    "q_z_manoeuvre": 1.0,
    "p_stay_quiet": 0.998,
    "p_stay_manoeuvre": 0.95,
}

SOIL_SARAWAK: dict[str, float] = {  # P2 Table 1 (Sarawak), the terrain FMU's defaults
    "k_p": 59650.0, "m_m": 7420.0, "c": 380.0, "phi": 20.0, "K_w": 0.0124,
}

#: scenario quantities (SI units) and where they go
SCENARIO: dict[str, Any] = {
    "payload_weight_N": 3433.5,          # loaded vehicle (P1 Table 1)
    "target_speed_kmh": 10.0,
    "distance_m": 50.0,
    "patch1": {"x_start": 15.0, "x_end": 35.0, "factor_k_p": 0.5, "factor_m_m": 0.5},
    "stop_time_s": 60.0,
    "step_s": 0.01,
    # docs/accuracy.md: at 10 ms Jacobi's cushion-pressure error is 7.7 % of its peak (out of
    # tolerance) and Jacobi breaks down at 20 ms; Gauss-Seidel at 10 ms is within tolerance at
    # the same cost
    "algorithm": "gauss-seidel",
    "estimation": ESTIMATION,
}


def scenario_parameters(scenario: Mapping[str, Any] = SCENARIO) -> dict[str, dict[str, Any]]:
    """Component parameters for the scenario quantities."""
    soil = SOIL_SARAWAK
    p1 = scenario["patch1"]
    params: dict[str, dict[str, Any]] = {
        # H0: the cushion plate reaches the ground at 50 mm sinkage (P2: "activated as soon
        # as the sinkage was close to 0.05 m"), so that with the spring compression the
        # sinkage settles near, not far above, the 70 mm limit
        "vehicle": {"W": float(scenario["payload_weight_N"]), "H0": 0.05},
        "controller": {"v_target": float(scenario["target_speed_kmh"]) / 3.6},
        "terrain": {
            **{f"soil.{k}": v for k, v in soil.items()},
            "patch1.enabled": True,
            "patch1.x_start": float(p1["x_start"]),
            "patch1.x_end": float(p1["x_end"]),
            "patch1.k_p": soil["k_p"] * float(p1["factor_k_p"]),
            "patch1.m_m": soil["m_m"] * float(p1["factor_m_m"]),
            "patch1.c": soil["c"], "patch1.phi": soil["phi"], "patch1.K_w": soil["K_w"],
        },
    }
    return params


def estimation_parameters(scenario: Mapping[str, Any] = SCENARIO,
                          vehicle_params: Mapping[str, Any] | None = None,
                          algorithm: str | None = None, step: float | None = None) -> dict[str, dict[str, Any]]:
    """Parameters of the ``sensors`` and ``estimator`` components from ``scenario["estimation"]``.

    Shared quantities (sigmas, rates, accelerometer noise and bias random walk, t0, the
    sprocket radius of the vehicle) come from one place, so the estimator's models match
    the sensors.  The estimator's ``input_delay`` and ``fan_cmd_lag`` come from the timing rule
    (:func:`heactv.system.vehicle.timing.estimator_timing`) for ``algorithm`` and ``step``
    (default: the scenario's): ``step`` and ``2`` for every algorithm and output sampling, so
    that the system is right in any master, also when exported to SSP.
    """
    from heactv.components.sensors import SOURCES
    from heactv.components.vehicle import VehicleParams
    est = {**ESTIMATION, **dict(scenario.get("estimation", {}) or {})}
    sens_over = dict(est.get("sensors", {}) or {})
    sig: dict[str, float] = {}
    rate: dict[str, float] = {}
    for n, (sigma, r, _src) in SOURCES.items():
        o = sens_over.get(n, {})
        sig[n] = float(o.get("sigma", sigma))
        rate[n] = float(o.get("rate", r))
    from heactv.components.sensors import SensorParams
    sp = SensorParams()
    a_x_bias_q = float(est.get("a_x_bias_q", sp.a_x_bias_q))
    a_x_bias_sigma = float(est.get("a_x_bias_sigma", sp.a_x_bias_sigma))
    r_sprocket = float((vehicle_params or {}).get("r_sprocket", VehicleParams().r_sprocket))
    t0 = float(est["t0"])
    sensors: dict[str, Any] = {"seed": int(est["seed"]), "t0": t0, "a_x_bias_q": a_x_bias_q,
                               "a_x_bias_sigma": a_x_bias_sigma}
    for n in SOURCES:
        sensors[f"{n}_sigma"] = sig[n]
        sensors[f"{n}_rate"] = rate[n]
    estimator: dict[str, Any] = {
        "filter_type": int(est["filter_type"]), "rate": float(est["estimator_rate_hz"]), "t0": t0,
        "r_sprocket": r_sprocket,
        "sigma_v": sig["v"], "sigma_omega": sig["omega_sprocket"], "sigma_z": sig["z"],
        "sigma_a": sig["a_x"], "rate_v": rate["v"], "rate_omega": rate["omega_sprocket"],
        "rate_z": rate["z"], "q_bias": a_x_bias_q,
        "q_slip": float(est["q_slip"]), "q_z": float(est["q_z"]),
        # when a sensor sample and a fan command reach the estimator: the values exact under Jacobi
        # (either output sampling; libcosim, ecos), safe under Gauss-Seidel (timing.py)
        **estimator_timing(algorithm or scenario["algorithm"], float(step or scenario["step_s"])),
        # the quasi-static load balance of the pressure input (sinkage_model 2) with the plant's
        # weight, cushion area, track geometry and base soil (only its m_m/k_p enters)
        **load_balance_parameters(scenario),
    }
    for k in ("sinkage_model", "cushion_soil", "flow_models"):
        if k in est:
            estimator[k] = int(est[k])
    for k in ("sigma_flow", "sigma_flow_gap", "tau_flow_bias", "flow_bias_mu_min", "flow_gate", "flow_mu_min",
              "q_z_quiet", "q_z_manoeuvre",
              "p_stay_quiet", "p_stay_manoeuvre", "v_min_encoder", "slip_min", "slip_max", "v0", "slip0", "z0",
              "std_v0", "std_slip0", "std_z0", "std_z_dot0", "std_bias0", "ukf_alpha", "ukf_beta", "ukf_kappa"):
        if k in est:
            estimator[k] = float(est[k])
    return {"sensors": sensors, "estimator": estimator}


def load_balance_parameters(scenario: Mapping[str, Any] = SCENARIO) -> dict[str, float]:
    """The estimator's copy of the plant data its sinkage models need: for the cushion-pressure
    input (sinkage_model 2) the scenario's weight, the plenum's cushion area, the terrain's track
    geometry and base soil; for the flow balance (sinkage_model 3) the plenum's fan, skirt and
    volume (``plenum_*``) and the vehicle's plate (``vehicle_H0``, ``vehicle_k_s``, ``vehicle_c_s``,
    ``vehicle_s0``), as :func:`scenario_parameters` sets the plant."""
    from heactv.components.estimator import plant_copies
    from heactv.components.plenum import PlenumParams
    from heactv.components.terrain import TerrainParams
    from heactv.components.vehicle import VehicleParams
    plant = scenario_parameters(scenario)
    # the terrain's track geometry is not a scenario quantity: its defaults
    built = {PlenumParams: PlenumParams(**plant.get("plenum", {})), VehicleParams: VehicleParams(**plant["vehicle"]),
             TerrainParams: TerrainParams()}
    out = {name: float(getattr(built[cls], field)) for name, (cls, field) in plant_copies().items()}
    out.update(soil_k_p=float(SOIL_SARAWAK["k_p"]), soil_m_m=float(SOIL_SARAWAK["m_m"]))
    return out


def _rate_multiple(rate_hz: float, step: float) -> int:
    """Communication step of a component sampling at ``rate_hz`` as a multiple of ``step``
    (1 unless its period is a whole multiple of the base step)."""
    m = 1.0 / (rate_hz * step)
    return max(1, int(round(m))) if abs(m - round(m)) < 1e-9 else 1


def default_system(build_dir: str | Path | None = None, *, build: bool = True,
                   scenario: Mapping[str, Any] = SCENARIO, strict: bool = True,
                   estimation: bool = True, algorithm: str | None = None,
                   step: float | None = None) -> System:
    """The default scenario as a :class:`System` (FMUs built if missing or stale).

    Its experiment is the scenario's (Gauss-Seidel at 10 ms, stop at ``vehicle.x >= 50``) with
    ``algorithm`` and ``step`` in place of the scenario's when given; the estimator's timing
    parameters come from :mod:`heactv.system.vehicle.timing` and are the same for every
    algorithm and output sampling, so the system exported to SSP is right in a master that runs
    it as Jacobi with the outputs read after ``fmi2DoStep`` (libcosim, ecos) whatever its
    annotation says.

    ``estimation=True`` (default): with the ``sensors`` and ``estimator`` FMUs; the
    controller reads ``estimator.v_hat/slip_hat/z_hat`` and ``sensors.p_cushion_meas/
    v_bus_meas`` (docs/architecture.md, docs/estimation.md).  The sensors step at the base
    step; the estimator at the multiple of it equal to its period when it is one (100 Hz at
    10 ms: every step).  ``estimation=False``: the controller reads the truth.

    A connection of the table whose variable the built FMU does not offer is refused
    (FMUFileError); with ``strict=False`` it is left out with a warning (for trying out
    replacement FMUs that lack a variable).  The system has no algebraic loop (the
    controller FMU holds its commands: no direct feedthrough).
    """
    import warnings
    from ..engine.fmu import load_fmu
    names = COMPONENTS + (ESTIMATION_COMPONENTS if estimation else ())
    fmus = ensure_fmus(names, build_dir, build=build)
    step = float(step if step is not None else scenario["step_s"])
    algorithm = algorithm or scenario["algorithm"]
    s = System(name="heactv_default", experiment=Experiment(
        start_time=0.0, stop_time=float(scenario["stop_time_s"]), step=step, algorithm=algorithm,
        stop_condition=f"vehicle.x >= {float(scenario['distance_m']):g}"))
    params = scenario_parameters(scenario)
    rates: dict[str, int] = {}
    if estimation:
        params.update(estimation_parameters(scenario, params.get("vehicle"), algorithm, step))
        rates["estimator"] = _rate_multiple(params["estimator"]["rate"], step)
    for n in names:
        s.components[n] = Component(n, fmus[n], dict(params.get(n, {})), rate=rates.get(n, 1))
    files = {n: load_fmu(p) for n, p in fmus.items()}
    conns = CONNECTIONS + (SENSOR_CONNECTIONS + ESTIMATOR_CONNECTIONS + ESTIMATED_CONTROLLER_CONNECTIONS
                           if estimation else CONTROLLER_CONNECTIONS)
    for a, b in conns:
        missing = [e for e in (a, b) if e.split(".", 1)[1] not in files[e.split(".", 1)[0]].variables]
        if missing:
            msg = f"default system: connection {a} -> {b} left out: no variable {', '.join(missing)}"
            if strict:
                raise FMUFileError(msg)
            warnings.warn(msg, stacklevel=2)
            s.metadata.setdefault("left_out", []).append(f"{a} -> {b}")
            continue
        s.connect(a, b)
    return s


def plain_system(build_dir: str | Path | None = None, **kwargs: Any) -> System:
    """The default scenario without sensors and estimator (the controller reads the truth)."""
    return default_system(build_dir, estimation=False, **kwargs)
