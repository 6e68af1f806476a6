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
from typing import Any, Mapping

import numpy as np

from .description import Component, System
from .errors import FMUFileError

__all__ = ["COMPONENTS", "CONNECTIONS", "CONTROLLER_CONNECTIONS", "SCENARIO", "SUMMARY",
           "default_system", "ensure_fmus", "summarize", "run_default", "SOIL_SARAWAK"]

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
    """Paths of the FMUs ``names`` in ``build_dir``; (re)build those missing or stale."""
    from heactv.fmus.build import SHIMS, build_fmu, default_build_dir
    out = Path(build_dir) if build_dir is not None else default_build_dir()
    paths = {}
    for n in names:
        if n not in SHIMS:
            raise FMUFileError(f"no FMU shim for component {n!r} (known: {', '.join(SHIMS)})")
        p = out / f"{n}.fmu"
        if not _fmu_is_current(p, n):
            if not build:
                raise FMUFileError(f"FMU {p} is missing or stale; run `heactv build-fmus`")
            p = build_fmu(n, out)
        paths[n] = p
    return paths


def default_system(build_dir: str | Path | None = None, *, build: bool = True,
                   scenario: Mapping[str, Any] = SCENARIO, strict: bool = True) -> System:
    """The default scenario as a :class:`System` (FMUs built if missing or stale).

    A connection of the table whose variable the built FMU does not offer is refused
    (FMUFileError); with ``strict=False`` it is left out with a warning (for trying out
    replacement FMUs that lack a variable).  The system has no algebraic loop.
    """
    import warnings
    from .fmu import load_fmu
    fmus = ensure_fmus(COMPONENTS, build_dir, build=build)
    s = System(name="heactv_default", start_time=0.0, stop_time=float(scenario["stop_time_s"]),
               step=float(scenario["step_s"]))
    params = scenario_parameters(scenario)
    for n in COMPONENTS:
        s.components[n] = Component(n, fmus[n], dict(params.get(n, {})))
    files = {n: load_fmu(p) for n, p in fmus.items()}
    for a, b in CONNECTIONS + CONTROLLER_CONNECTIONS:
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
    s.metadata["stop_condition"] = f"vehicle.x >= {float(scenario['distance_m']):g}"
    s.metadata["summary"] = "default"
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
}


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
    return out


def run_default(*, build_dir: str | Path | None = None, out: str | Path | None = None,
                step: float | None = None, stop_time: float | None = None,
                algorithm: str = "jacobi", overrides: Mapping[str, Any] | None = None,
                **master_kwargs: Any):
    """Run the default scenario; returns ``(RunResult, summary dict)``.

    ``overrides``: ``{"component.parameter": value}``.  Other keyword arguments go to
    :class:`~heactv.system.master.Master`.
    """
    from .master import Master
    s = default_system(build_dir)
    for k, v in (overrides or {}).items():
        s.set(k, v)
    master_kwargs.setdefault("iterate_loops", s.metadata.get("iterate_loops", False))
    m = Master(s, step=step or s.step, stop_time=stop_time, algorithm=algorithm, out=out,
               stop_condition=master_kwargs.pop("stop_condition", s.metadata.get("stop_condition")),
               **master_kwargs)
    res = m.run()
    cols = {c: res.column(c) for c in res.columns} if res.memory is not None else {}
    return res, summarize(cols, res.status, res.steps)
