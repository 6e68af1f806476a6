"""The estimator's timing rule: when a sensor sample and a fan command reach the estimator.

Written once here; :func:`heactv.system.vehicle.scenario.default_system` applies it
(docs/estimation.md, "Timing").

What the estimator receives in the default system (stepping order plant, controller, sensors,
estimator; the sensors, the estimator and the controller FMU have no direct feedthrough):

=========================================  ==========================  ============================
master                                     sensor sample of ``t_k``    command that drove the
                                           reaches the estimator       pressure pair ``j-1, j``
=========================================  ==========================  ============================
Gauss-Seidel                               in the step ending at t_k   arrived at instant ``j-1``
Jacobi, consistent output sampling         in the next step            arrived at instant ``j-2``
Jacobi, outputs read after ``fmi2DoStep``  in the next step            arrived at instant ``j-2``
(libcosim, ecos), adaptive master
=========================================  ==========================  ============================

Jacobi with the outputs read right after ``fmi2DoStep`` delivers the estimator exactly what
consistent Jacobi delivers: a value read after the step differs from the consistent one only
through direct feedthrough, and none of the estimator's sources has any.

The rule gives every algorithm and output sampling the Jacobi values, ``input_delay = step``
and ``fan_cmd_lag = 2``: the system does not know which master will run it (an exported SSP
runs as Jacobi in libcosim and ecos whatever its annotation says).  They are exact under
Jacobi; under Gauss-Seidel they are safe: every sample is still used once and never before it
has arrived (the 100 Hz encoder, IMU and pressure at the instant they arrive, the 10 Hz GNSS
and 20 Hz ultrasonic samples one step after), and the flow balance's fan model runs one step
behind the newest pressure sample (equal to the plenum's fan speed of that step to 2e-13 rad/s).
Measured on the 20 evaluation runs of the default scenario (seeds 0-19, Gauss-Seidel): slip RMSE
0.578 pp, sinkage 1.191 mm, NEES 3.23 with these values; 0.582 pp, 1.247 mm, 3.15 with the
values exact for Gauss-Seidel.  The values exact for Gauss-Seidel, ``0`` and ``1``
(:func:`exact_estimator_timing`), are wrong under Jacobi: with ``input_delay = 0`` the estimator
takes each GNSS and ultrasonic sample when its successor is due (while the input still holds
it), one sample period late (100 ms and 50 ms), and the fan model runs a step ahead of the
plenum.
"""
from __future__ import annotations

from ..engine.description import ALGORITHMS
from ..engine.errors import UsageError

__all__ = ["estimator_input_delay", "estimator_fan_cmd_lag", "estimator_timing", "exact_estimator_timing"]


def _check(algorithm: str) -> None:
    if algorithm not in ALGORITHMS:
        raise UsageError(f"unknown algorithm {algorithm!r}; choose one of {', '.join(ALGORITHMS)}")


def estimator_input_delay(algorithm: str, step: float) -> float:
    """The estimator's ``input_delay`` [s]: the macro step ``step`` for every ``algorithm``.

    A sensor sample taken at the end of the sensors' step ending at ``t_k`` reaches the
    estimator one step later under Jacobi (either output sampling) and the adaptive master,
    and in the same step under Gauss-Seidel, where ``step`` makes the estimator take the 10 Hz
    and 20 Hz samples one step after they arrive (module docstring).
    """
    _check(algorithm)
    return float(step)


def estimator_fan_cmd_lag(algorithm: str) -> int:
    """The estimator's ``fan_cmd_lag`` (sinkage_model 3): ``2`` for every ``algorithm``.

    Under Jacobi the pressure sample the estimator gets at instant ``j`` is of ``t_{j-2}``
    (the sensors' one-step hold plus the exchange), so the command that drove the plenum
    between the samples of instants ``j-1`` and ``j`` arrived at ``j-2``; under Gauss-Seidel it
    arrived at ``j-1`` (the fan model is then one step behind the newest pressure sample).
    """
    _check(algorithm)
    return 2


def estimator_timing(algorithm: str, step: float) -> dict[str, float | int]:
    """The estimator parameters of the timing rule, ``input_delay`` and ``fan_cmd_lag``: the same
    for every ``algorithm`` and output sampling (``step`` and ``2``)."""
    return {"input_delay": estimator_input_delay(algorithm, step),
            "fan_cmd_lag": estimator_fan_cmd_lag(algorithm)}


def exact_estimator_timing(algorithm: str, step: float) -> dict[str, float | int]:
    """The timing that is exact for ``algorithm`` alone in the default system's order (the
    default system's choice before the rule above): Gauss-Seidel ``0`` and ``1``, Jacobi (either
    output sampling) and the adaptive master ``step`` and ``2``.  For comparisons only: a
    system built with the Gauss-Seidel values is wrong under any other master."""
    _check(algorithm)
    if algorithm == "gauss-seidel":
        return {"input_delay": 0.0, "fan_cmd_lag": 1}
    return {"input_delay": float(step), "fan_cmd_lag": 2}
