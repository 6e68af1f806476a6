"""The vehicle run's summary quantities: one table, one function.

:data:`SUMMARY` names each quantity with its unit, description and the recorded columns it
needs; :func:`summarize` computes every quantity of :data:`SUMMARY` (None where the columns are
missing), in the table's order.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

__all__ = ["SUMMARY", "ENERGY_SPLIT", "summarize", "estimator_errors", "ESTIMATOR_RMSE_T_SKIP", "ESTIMATOR_RMSE_V_MIN"]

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


def _col(columns: Mapping[str, Any], name: str) -> np.ndarray | None:
    c = columns.get(name)
    return None if c is None or len(c) == 0 else np.asarray(c, dtype=float)


def _span(columns, name: str) -> float | None:
    c = _col(columns, name)
    return None if c is None else float(c[-1] - c[0])


def _time_mean(columns, name: str) -> float | None:
    c = _col(columns, name)
    return None if c is None else _tmean(np.asarray(columns.get("time", []), dtype=float), c)


def _mean_speed(columns) -> float | None:
    d, x = _span(columns, "time"), _span(columns, "vehicle.x")
    return x / d if (x is not None and d) else None


def _last(columns, name: str) -> float | None:
    c = _col(columns, name)
    return None if c is None else float(c[-1])


def _max(columns, name: str) -> float | None:
    c = _col(columns, name)
    return None if c is None else float(np.max(c))


def _energy_Wh(columns) -> float | None:
    e = _span(columns, "electrical.E_drawn")
    return None if e is None else e / 3600.0


def _integral_Wh(name: str):
    """Time integral of a recorded power column [W] in Wh (trapezoid over the recorded samples)."""
    def quantity(columns) -> float | None:
        c, t = _col(columns, name), _col(columns, "time")
        if c is None or t is None or len(t) < 2:
            return None
        return float(np.trapezoid(c, t)) / 3600.0
    return quantity


#: the energy split: (summary name, recorded power column, what it is)
ENERGY_SPLIT: tuple[tuple[str, str, str], ...] = (
    ("energy_tracks_Wh", "electrical.P_track_electric", "electrical energy of both track motors"),
    ("energy_fan_Wh", "plenum.P_fan_electric", "electrical energy of the cushion fan"),
    ("energy_propeller_Wh", "propeller.P_electric", "electrical energy of the propeller motor"),
    ("energy_recharger_Wh", "electrical.P_charge", "energy the engine/alternator delivered to the bus"),
)


def _estimator(key: str):
    return lambda columns: estimator_errors(columns)[key]


#: name -> (unit, description, quantity from the recorded columns; None where they are missing);
#: ``status`` and ``steps`` come from the run
SUMMARY: dict[str, tuple[str, str, Any]] = {
    "status": ("", "run status", None),
    "steps": ("1", "communication steps completed", None),
    "duration_s": ("s", "simulated time", lambda c: _span(c, "time")),
    "distance_m": ("m", "distance travelled", lambda c: _span(c, "vehicle.x")),
    "mean_speed_mps": ("m/s", "distance / duration", _mean_speed),
    "mean_slip": ("1", "time-mean track slip", lambda c: _time_mean(c, "vehicle.slip")),
    "max_sinkage_m": ("m", "largest sinkage", lambda c: _max(c, "vehicle.z")),
    "mean_load_distribution_ratio": ("1", "time-mean share of the weight carried by the cushion",
                                     lambda c: _time_mean(c, "vehicle.load_ratio")),
    "energy_used_Wh": ("Wh", "battery energy drawn", _energy_Wh),
    "final_soc": ("1", "battery state of charge at the end", lambda c: _last(c, "electrical.soc")),
    **{name: ("Wh", f"{doc} (integral of {col})", _integral_Wh(col)) for name, col, doc in ENERGY_SPLIT},
    "estimator_slip_rmse_pp": ("pp", "RMS of estimator.slip_hat - vehicle.slip (percentage points; "
                               "t >= ESTIMATOR_RMSE_T_SKIP and vehicle.v >= ESTIMATOR_RMSE_V_MIN)",
                               _estimator("estimator_slip_rmse_pp")),
    "estimator_sinkage_rmse_mm": ("mm", "RMS of estimator.z_hat - vehicle.z (t >= ESTIMATOR_RMSE_T_SKIP)",
                                  _estimator("estimator_sinkage_rmse_mm")),
}


def summarize(columns: Mapping[str, Any], status: str = "", steps: int | None = None) -> dict[str, Any]:
    """Every quantity of :data:`SUMMARY` from the recorded columns (missing columns give None)."""
    n = len(columns.get("time", []))
    out: dict[str, Any] = {"status": status, "steps": int(steps if steps is not None else max(n - 1, 0))}
    for name, (_unit, _doc, quantity) in SUMMARY.items():
        if quantity is not None:
            out[name] = quantity(columns)
    return out
