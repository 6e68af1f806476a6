"""The default vehicle system as data: components, connections, scenario, summary.

Everything here is plain data (lists, dicts) turned into a
:class:`~heactv.system.description.System` by :func:`default_system`, so a scenario is
changed by editing data (``system.set("terrain.patch1.k_p", ...)``, ``system.add(...)``,
``system.connect(...)``), never code.

The FMUs are the subsystem FMUs built by :mod:`heactv.fmus.build` into the default
build folder (built when missing or stale: the FMU does not carry the current code hash).

Scenario (the paper's loaded vehicle on Sarawak peat): payload weight 3433.5 N, target
speed 10 km/h, run of 50 m (stop condition ``vehicle.x >= 50``), a softer patch from 15 m
to 35 m where k_p and m_m are halved.
"""
from __future__ import annotations

import math
import zipfile
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .description import Component, System
from .errors import FMUFileError

__all__ = ["COMPONENTS", "CONNECTIONS", "CONTROLLER_CONNECTIONS", "SCENARIO", "SUMMARY",
           "default_system", "ensure_fmus", "summarize", "run_default", "SOIL_SARAWAK",
           "ESTIMATION_COMPONENTS", "SENSOR_CONNECTIONS", "ESTIMATOR_CONNECTIONS",
           "ESTIMATED_CONTROLLER_CONNECTIONS", "ESTIMATION", "estimation_parameters", "estimator_errors"]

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
    ("vehicle.v_track", "terrain.v_track"),
    ("plenum.F_lift", "terrain.F_cushion"),
    ("terrain.F_traction", "vehicle.F_traction"),
    ("terrain.R_motion", "vehicle.R_motion"),
    ("terrain.F_support", "vehicle.F_support"),
    ("plenum.F_lift", "vehicle.F_lift"),
    ("propeller.thrust", "vehicle.T_prop"),
    ("electrical.omega_sprocket", "vehicle.omega_sprocket"),
    ("vehicle.plate_gap", "plenum.plate_gap"),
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

#: components added by ``estimation=True``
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
#: (heactv.system.estimation.TUNING_SEEDS), never on the evaluation seeds.
ESTIMATION: dict[str, Any] = {
    "seed": 0,                 # sensors' noise seed (evaluate-estimator varies it)
    "t0": 0.0,                 # origin of every sample grid [s]
    "filter_type": 0,          # 0 EKF, 1 UKF
    "estimator_rate_hz": 100.0,
    "sensors": {},             # {"v": {"sigma": 0.05, "rate": 10.0}, ...}: overrides of the sensor defaults
    "q_slip": 0.1,             # [1/s] tune()'s optimum (flat for the EKF; the UKF needs it: 2.0 -> 0.7 pp)
    "q_z": 1e-3,               # [m2/s3]
    "v_min_encoder": 1.0,      # [m/s] no encoder update near standstill (start-up slip swings)
    # the sinkage IMM with the cushion-pressure input and the plenum's flow balance, which reads
    # the controller's fan command (ESTIMATOR_CONNECTIONS); docs/estimation.md, "Sinkage model 3"
    "sinkage_model": 3,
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


#: the default scenario's co-simulation algorithm (docs/accuracy.md chose it)
DEFAULT_ALGORITHM = "gauss-seidel"


def estimator_input_delay(algorithm: str, step: float) -> float:
    """The estimator's ``input_delay`` for ``algorithm`` at macro step ``step`` [s].

    A sensor sample taken at the end of the sensors' step from ``t`` reaches the estimator
    in the same step under Gauss-Seidel (the sensors step before the estimator: their
    outputs feed it) and one step later under Jacobi (and the adaptive master, which
    exchanges Jacobi-style): ``0`` and ``step``.  docs/estimation.md, "Timing".
    """
    return 0.0 if algorithm == "gauss-seidel" else float(step)


def estimator_fan_cmd_lag(algorithm: str) -> int:
    """The estimator's ``fan_cmd_lag`` for ``algorithm`` (sinkage_model 3).

    Under Gauss-Seidel (controller, sensors, estimator in this order) the command the
    estimator receives at instant ``k-1`` drove the plenum over ``[t_k-1, t_k]``, the period
    of the pressure samples arriving at ``k-1`` and ``k``; under Jacobi the pressure sample
    is a step older, so it is the command of instant ``k-2``: ``1`` and ``2``.
    docs/estimation.md, "Timing".
    """
    return 1 if algorithm == "gauss-seidel" else 2


def align_estimator_timing(system: System, algorithm: str, step: float | None = None) -> None:
    """Give the default system's estimator the ``input_delay`` and ``fan_cmd_lag`` of
    ``algorithm`` and ``step``.

    Each only when the estimator still has the value :func:`default_system` gave it (a value
    set by the user, e.g. ``--set estimator.input_delay=...``, is kept), and only for a
    system built by :func:`default_system` with estimation (``metadata["estimator_input_delay"]``,
    ``metadata["estimator_fan_cmd_lag"]``).  Called where a run picks its algorithm: ``heactv
    run``, :func:`run_default`, sweeps.
    """
    comp = system.components.get("estimator")
    if comp is None:
        return
    for key, par, new in (("estimator_input_delay", "input_delay",
                           estimator_input_delay(algorithm, step if step is not None else system.step)),
                          ("estimator_fan_cmd_lag", "fan_cmd_lag", estimator_fan_cmd_lag(algorithm))):
        auto = system.metadata.get(key)
        if auto is None or float(comp.parameters.get(par, auto)) != float(auto):
            continue
        comp.parameters[par] = new
        system.metadata[key] = new


def estimation_parameters(scenario: Mapping[str, Any] = SCENARIO,
                          vehicle_params: Mapping[str, Any] | None = None,
                          algorithm: str = DEFAULT_ALGORITHM) -> dict[str, dict[str, Any]]:
    """Parameters of the ``sensors`` and ``estimator`` components from ``scenario["estimation"]``.

    Shared quantities (sigmas, rates, accelerometer noise and bias random walk, t0, the
    sprocket radius of the vehicle) come from one place, so the estimator's models match
    the sensors.  The estimator's ``input_delay`` follows ``algorithm``
    (:func:`estimator_input_delay`).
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
        # when a sensor sample reaches the estimator: same step (Gauss-Seidel) or next (Jacobi)
        "input_delay": estimator_input_delay(algorithm, float(scenario["step_s"])),
        "fan_cmd_lag": estimator_fan_cmd_lag(algorithm),
        # the quasi-static load balance of the pressure input (sinkage_model 2) with the plant's
        # weight, cushion area, track geometry and base soil (only its m_m/k_p enters)
        **load_balance_parameters(scenario),
    }
    if "sinkage_model" in est:
        estimator["sinkage_model"] = int(est["sinkage_model"])
    for k in ("sigma_flow", "sigma_flow_gap", "tau_flow_bias", "flow_bias_mu_min", "q_z_quiet", "q_z_manoeuvre",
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


def _fmu_is_current(path: Path, name: str) -> bool:
    from heactv.fmus.build import COMPONENTS as COMP_DIR, HERE, SHIMS, carried_hash
    if not path.is_file():
        return False
    try:
        digest = carried_hash(COMP_DIR, HERE / SHIMS[name])
        with zipfile.ZipFile(path) as z:
            return any(n.startswith(f"resources/heactv_{digest}/") for n in z.namelist())
    except (OSError, zipfile.BadZipFile, KeyError):
        return False


def ensure_fmus(names=COMPONENTS, build_dir: str | Path | None = None, *, build: bool = True) -> dict[str, Path]:
    """Paths of the FMUs ``names`` in ``build_dir``; (re)build those missing or stale.

    The build runs in a child Python process (:func:`build_in_subprocess`): a process that
    built pythonfmu FMUs (pythonfmu's builder executes each shim to write its model
    description) and then instantiated them aborted at exit with a corrupted heap in about
    1 of 15 runs here (never when the build ran in another process, 0 of 40).
    """
    from heactv.fmus.build import SHIMS, default_build_dir
    out = Path(build_dir) if build_dir is not None else default_build_dir()
    paths, stale = {}, []
    for n in names:
        if n not in SHIMS:
            raise FMUFileError(f"no FMU shim for component {n!r} (known: {', '.join(SHIMS)})")
        p = out / f"{n}.fmu"
        if not _fmu_is_current(p, n):
            if not build:
                raise FMUFileError(f"FMU {p} is missing or stale; run `heactv build-fmus`")
            stale.append(n)
        paths[n] = p
    if stale:
        build_in_subprocess(stale, out)
    return paths


def build_in_subprocess(names: Sequence[str | Path], out: Path, *, components_dir: str | Path | None = None,
                        fmu_name: str | None = None) -> list[Path]:
    """Build the FMUs ``names`` (subsystem names or shim paths) into ``out`` with
    :func:`heactv.fmus.build.build_fmu` (``components_dir``, ``fmu_name`` passed on; ``fmu_name``
    only with one name), in a child process of the same interpreter; returns their paths.  The
    child's error (its last lines) becomes FMUFileError.  A process that builds with pythonfmu's
    builder and then runs FMUs may abort at exit (docs/reliability.md): build through this."""
    import json
    import subprocess
    import sys
    if fmu_name is not None and len(names) != 1:
        raise ValueError("fmu_name needs exactly one FMU to build")
    code = ("import json, sys\nfrom heactv.fmus.build import build_fmu\n"
            "a = json.loads(sys.argv[1])\n"
            "print(json.dumps([str(build_fmu(n, a['out'], components_dir=a['comp'], fmu_name=a['name']))"
            " for n in a['names']]))\n")
    args = json.dumps({"out": str(out), "names": [str(n) for n in names], "name": fmu_name,
                       "comp": None if components_dir is None else str(components_dir)})
    proc = subprocess.run([sys.executable, "-c", code, args], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        tail = " ".join((proc.stderr or proc.stdout).strip().splitlines()[-3:])
        raise FMUFileError(f"building the FMUs {', '.join(map(str, names))} into {out} failed "
                           f"(exit {proc.returncode}): {tail}")
    return [Path(p) for p in json.loads(proc.stdout.strip().splitlines()[-1])]


def default_system(build_dir: str | Path | None = None, *, build: bool = True,
                   scenario: Mapping[str, Any] = SCENARIO, strict: bool = True,
                   estimation: bool = True) -> System:
    """The default scenario as a :class:`System` (FMUs built if missing or stale).

    ``estimation=True`` (default): with the ``sensors`` and ``estimator`` FMUs; the
    controller reads ``estimator.v_hat/slip_hat/z_hat`` and ``sensors.p_cushion_meas/
    v_bus_meas`` (docs/architecture.md, docs/estimation.md).  The sensors step at the base
    step; the estimator at the multiple of it equal to its period when it is one (100 Hz at
    10 ms: every step).  ``estimation=False``: the controller reads the truth.

    A connection of the table whose variable the built FMU does not offer is refused
    (FMUFileError); with ``strict=False`` it is left out with a warning (for trying out
    replacement FMUs that lack a variable).  The system has no algebraic loop.
    """
    import warnings
    from .fmu import load_fmu
    names = COMPONENTS + (ESTIMATION_COMPONENTS if estimation else ())
    fmus = ensure_fmus(names, build_dir, build=build)
    step = float(scenario["step_s"])
    s = System(name="heactv_default", start_time=0.0, stop_time=float(scenario["stop_time_s"]),
               step=step)
    params = scenario_parameters(scenario)
    rates: dict[str, int] = {}
    if estimation:
        params.update(estimation_parameters(scenario, params.get("vehicle"), DEFAULT_ALGORITHM))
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
    s.metadata["iterate_loops"] = False  # no algebraic loop: the controller samples v_bus
    # docs/accuracy.md: at 10 ms Jacobi's cushion-pressure error is 7.7 % of its peak
    # (out of tolerance) and Jacobi breaks down at 20 ms; Gauss-Seidel at 10 ms is within
    # tolerance at the same cost
    s.metadata["algorithm"] = DEFAULT_ALGORITHM
    if estimation:
        s.metadata["estimator_input_delay"] = params["estimator"]["input_delay"]
        s.metadata["estimator_fan_cmd_lag"] = params["estimator"]["fan_cmd_lag"]
    s.metadata["stop_condition"] = f"vehicle.x >= {float(scenario['distance_m']):g}"
    s.metadata["summary"] = "default"
    s.metadata["estimation"] = bool(estimation)
    return s


# ----------------------------------------------------------------------------------------
# summary
# ----------------------------------------------------------------------------------------
#: name -> (unit, description, columns needed)
SUMMARY: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "status": ("", "run status", ()),
    "steps": ("1", "communication steps completed", ()),
    "duration_s": ("s", "simulated time", ("time",)),
    "distance_m": ("m", "distance travelled", ("vehicle.x",)),
    "mean_speed_mps": ("m/s", "distance / duration", ("vehicle.x", "time")),
    "mean_slip": ("1", "time-mean track slip", ("vehicle.slip", "time")),
    "max_sinkage_m": ("m", "largest sinkage", ("vehicle.z",)),
    "mean_load_distribution_ratio": ("1", "time-mean share of the weight carried by the cushion",
                                     ("vehicle.load_ratio", "time")),
    "energy_used_Wh": ("Wh", "battery energy drawn", ("electrical.E_drawn",)),
    "final_soc": ("1", "battery state of charge at the end", ("electrical.soc",)),
    "estimator_slip_rmse_pp": ("pp", "RMS of estimator.slip_hat - vehicle.slip (percentage points; "
                               "t >= ESTIMATOR_RMSE_T_SKIP and vehicle.v >= ESTIMATOR_RMSE_V_MIN)", ("estimator.slip_hat", "vehicle.slip", "time")),
    "estimator_sinkage_rmse_mm": ("mm", "RMS of estimator.z_hat - vehicle.z (t >= ESTIMATOR_RMSE_T_SKIP)",
                                  ("estimator.z_hat", "vehicle.z", "time")),
}

#: the estimator RMSEs leave out the first second (the filter converging from its initial
#: guess: z0 = 0 against ~86 mm true static sinkage)
ESTIMATOR_RMSE_T_SKIP = 1.0
#: the slip RMSE only counts samples with a true speed of at least this (below it the slip
#: of the plant swings by tens of percent within 0.1 s and the estimator skips the encoder)
ESTIMATOR_RMSE_V_MIN = 1.0


def estimator_errors(columns: Mapping[str, np.ndarray], t_skip: float = ESTIMATOR_RMSE_T_SKIP
                     ) -> dict[str, float | None]:
    """RMS errors of the estimator against the truth over the recorded samples with
    ``time >= t_skip``: ``{"estimator_slip_rmse_pp", "estimator_sinkage_rmse_mm"}``
    (None when the columns are missing)."""
    out: dict[str, float | None] = {"estimator_slip_rmse_pp": None, "estimator_sinkage_rmse_mm": None}
    t = columns.get("time")
    if t is None or len(t) == 0:
        return out
    t = np.asarray(t, dtype=float)
    sel0 = t >= t[0] + t_skip
    vt = columns.get("vehicle.v")
    for key, est, true, scale in (("estimator_slip_rmse_pp", "estimator.slip_hat", "vehicle.slip", 100.0),
                                  ("estimator_sinkage_rmse_mm", "estimator.z_hat", "vehicle.z", 1000.0)):
        a, b = columns.get(est), columns.get(true)
        sel = sel0
        if key == "estimator_slip_rmse_pp" and vt is not None:
            sel = sel0 & (np.asarray(vt, dtype=float) >= ESTIMATOR_RMSE_V_MIN)
        if a is None or b is None or not np.any(sel):
            continue
        e = np.asarray(a, dtype=float)[sel] - np.asarray(b, dtype=float)[sel]
        out[key] = float(scale * np.sqrt(np.mean(e * e)))
    return out


def _tmean(t: np.ndarray, y: np.ndarray) -> float:
    if len(t) < 2 or t[-1] <= t[0]:
        return float(y[-1]) if len(y) else math.nan
    return float(np.trapezoid(y, t) / (t[-1] - t[0]))


def summarize(columns: Mapping[str, np.ndarray], status: str = "", steps: int | None = None) -> dict[str, Any]:
    """The summary quantities from the recorded columns (missing columns give None)."""
    t = np.asarray(columns.get("time", []), dtype=float)
    out: dict[str, Any] = {"status": status, "steps": int(steps if steps is not None else max(len(t) - 1, 0))}

    def col(name):
        c = columns.get(name)
        return None if c is None or len(c) == 0 else np.asarray(c, dtype=float)

    x, slip, z, lr = col("vehicle.x"), col("vehicle.slip"), col("vehicle.z"), col("vehicle.load_ratio")
    e, soc = col("electrical.E_drawn"), col("electrical.soc")
    dur = float(t[-1] - t[0]) if len(t) else None
    out["duration_s"] = dur
    out["distance_m"] = float(x[-1] - x[0]) if x is not None else None
    out["mean_speed_mps"] = (out["distance_m"] / dur) if (x is not None and dur) else None
    out["mean_slip"] = _tmean(t, slip) if slip is not None else None
    out["max_sinkage_m"] = float(np.max(z)) if z is not None else None
    out["mean_load_distribution_ratio"] = _tmean(t, lr) if lr is not None else None
    out["energy_used_Wh"] = float(e[-1] - e[0]) / 3600.0 if e is not None else None
    out["final_soc"] = float(soc[-1]) if soc is not None else None
    out.update(estimator_errors(columns))  # None without the estimator's columns
    return out


def run_default(*, build_dir: str | Path | None = None, out: str | Path | None = None,
                step: float | None = None, stop_time: float | None = None,
                algorithm: str | None = None, overrides: Mapping[str, Any] | None = None,
                estimation: bool = True, scenario: Mapping[str, Any] = SCENARIO,
                **master_kwargs: Any):
    """Run the default scenario; returns ``(RunResult, summary dict)``.

    ``overrides``: ``{"component.parameter": value}``.  ``estimation``: see
    :func:`default_system`.  Other keyword arguments go to
    :class:`~heactv.system.master.Master`.
    """
    from .master import Master
    s = default_system(build_dir, scenario=scenario, estimation=estimation)
    for k, v in (overrides or {}).items():
        s.set(k, v)
    align_estimator_timing(s, algorithm or s.metadata["algorithm"], step or s.step)
    master_kwargs.setdefault("iterate_loops", s.metadata.get("iterate_loops", False))
    m = Master(s, step=step or s.step, stop_time=stop_time, algorithm=algorithm or s.metadata["algorithm"], out=out,
               stop_condition=master_kwargs.pop("stop_condition", s.metadata.get("stop_condition")),
               **master_kwargs)
    res = m.run()
    cols = {c: res.column(c) for c in res.columns} if res.memory is not None else {}
    return res, summarize(cols, res.status, res.steps)
