"""The estimator's timing rule: when a sensor sample and a fan command reach the estimator.

Written once here; :func:`heactv.system.vehicle.scenario.default_system` applies it for the
experiment the system is built for.
"""
from __future__ import annotations

__all__ = ["estimator_input_delay", "estimator_fan_cmd_lag", "estimator_timing"]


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


def estimator_timing(algorithm: str, step: float) -> dict[str, float | int]:
    """The estimator parameters of the timing rule for ``algorithm`` at ``step``: ``input_delay``
    and ``fan_cmd_lag`` (the adaptive master exchanges Jacobi-style)."""
    algorithm = "jacobi" if algorithm == "adaptive" else algorithm
    return {"input_delay": estimator_input_delay(algorithm, step),
            "fan_cmd_lag": estimator_fan_cmd_lag(algorithm)}
