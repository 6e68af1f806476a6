"""The estimator's copies of plant parameters follow the plant.

The estimator carries copies of plant parameters for its models (``W``, ``A_C``, ``track_*``,
``plenum_*``, ``vehicle_*``: :func:`heactv.components.estimator.plant_copies`).  When a run
changes a copied plant parameter (``--set vehicle.W=2450``) or swaps a plant FMU
(``--replace plenum=...``), :func:`follow_plant` gives the copy the plant's new value, and says
so; ``heactv run --estimator-mismatch`` leaves the copies as they are (a deliberate mismatch).
"""
from __future__ import annotations

from typing import Any, Iterable

from ...components.estimator import plant_copies
from ...components.plenum import PlenumParams
from ...components.terrain import TerrainParams
from ...components.vehicle import VehicleParams
from ..engine.description import System

__all__ = ["estimator_copies", "follow_plant"]

#: the default system's component of each plant parameter class
PLANT_COMPONENTS = {VehicleParams: "vehicle", PlenumParams: "plenum", TerrainParams: "terrain"}


def estimator_copies() -> dict[str, str]:
    """``{"plant_component.parameter": "estimator parameter"}``, e.g. ``{"vehicle.W": "W"}``."""
    return {f"{PLANT_COMPONENTS[cls]}.{field}": name for name, (cls, field) in plant_copies().items()}


def _start_value(system: System, component: str, variable: str) -> Any:
    from ..engine.fmu import load_fmu
    v = load_fmu(system.components[component].fmu).variables.get(variable)
    return None if v is None or v.start is None else float(v.start)


def follow_plant(system: System, changed: Iterable[str] = (), replaced: Iterable[str] = ()) -> list[str]:
    """Give the estimator's copies the plant's values after ``changed`` plant parameters
    (``component.parameter`` names set on the system) and ``replaced`` plant components (their
    new FMU's values: the system's parameter if it sets one, else the FMU's start value where the
    name matches); returns one note per copy changed and a warning for a replaced component's copy
    that the new FMU does not carry.  A copy the user set itself (in ``changed``) is left alone.
    Nothing happens without an ``estimator`` component."""
    if "estimator" not in system.components:
        return []
    est = system.components["estimator"].parameters
    copies = estimator_copies()
    changed = set(changed)
    replaced = set(replaced)
    notes = []
    for plant, copy in copies.items():
        comp, var = plant.split(".", 1)
        if comp not in system.components or f"estimator.{copy}" in changed:
            continue
        if plant in changed:
            value = system.components[comp].parameters[var]
            source = f"--set {plant}"
        elif comp in replaced:
            value = system.components[comp].parameters.get(var, _start_value(system, comp, var))
            source = f"the FMU that replaces {comp}"
            if value is None:
                notes.append(f"warning: estimator.{copy} stays {est.get(copy)!r}: {source} has no "
                             f"parameter {var!r} to copy")
                continue
        else:
            continue
        if est.get(copy) != value:
            notes.append(f"estimator.{copy} = {value!r} (was {est.get(copy)!r}), following {source}")
            est[copy] = value
    return notes
