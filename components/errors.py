"""Errors that heactv raises on purpose.

Every error the project raises for bad input derives from :class:`HeactvError`,
so a caller (the CLI, a test, a host tool) can tell "your input is wrong" from
"heactv has a bug".
"""
from __future__ import annotations

__all__ = ["HeactvError", "ParameterError", "ModelError"]


class HeactvError(Exception):
    """Base class of every error heactv raises deliberately."""


class ParameterError(HeactvError, ValueError):
    """A parameter value outside its valid range.

    Parameters
    ----------
    parameter : str
        Name of the parameter, e.g. ``"TerrainParams.phi"``.
    value : object
        The offending value.
    valid : str
        Human-readable valid range, e.g. ``"[0, 90) deg"``.
    """

    def __init__(self, parameter: str, value: object, valid: str):
        self.parameter = parameter
        self.value = value
        self.valid = valid
        super().__init__(f"parameter {parameter} = {value!r} is invalid; valid range: {valid}")


class ModelError(HeactvError, ArithmeticError):
    """The model cannot be evaluated at the given state or input (e.g. a non-finite result)."""
