"""Errors of the system layer (master, SSP, CLI).

All derive from :class:`heactv.components.errors.HeactvError`, so a caller can tell
"your input is wrong / the simulation failed" from "heactv has a bug".  Every message
names the file, element, variable or value concerned.
"""
from __future__ import annotations

from ...components.errors import HeactvError

__all__ = ["SystemDescriptionError", "FMUFileError", "FMUInstantiationError", "SimulationError", "UsageError",
           "ParameterValueError"]


class SystemDescriptionError(HeactvError):
    """The system description (SSP file, connections, parameters) is invalid."""


class FMUFileError(HeactvError):
    """An FMU file is missing, not an FMU, or cannot be loaded/instantiated."""


class FMUInstantiationError(FMUFileError):
    """``fmi2Instantiate`` failed for a checked FMU (its model raised, or the child process of an
    isolated FMU died while instantiating): a failed run, not bad input."""


class SimulationError(HeactvError):
    """An FMU failed during the run (status, non-finite output, exception).

    Attributes: ``component``, ``time``, ``detail``, ``log`` (the FMU's last messages).
    """

    def __init__(self, message: str, *, component: str | None = None, time: float | None = None,
                 detail: str | None = None, log: list[str] | None = None):
        self.component = component
        self.time = time
        self.detail = detail
        self.log = list(log or [])
        full = message
        if self.log:
            full += "; last FMU log messages: " + " | ".join(
                (m.strip().splitlines() or [""])[0] + (" ... " + m.strip().splitlines()[-1]
                                                       if len(m.strip().splitlines()) > 1 else "")
                for m in self.log[-5:])
        super().__init__(full)


class UsageError(HeactvError, ValueError):
    """Bad arguments to the master or the CLI (step <= 0, stop <= start, unknown name...)."""


class ParameterValueError(SimulationError, ValueError):
    """A parameter value an FMU refused at initialization (its parameter class's
    validation names the parameter, the value and the valid range).

    A :class:`SimulationError` for API callers (the run did not start), but bad input
    to the CLI: exit status 2, like every other usage error."""

    def __init__(self, message: str, *, component: str | None = None, parameter: str | None = None,
                 value: str | None = None, valid: str | None = None, time: float | None = None):
        super().__init__(message, component=component, time=time, detail="invalid parameter")
        self.parameter, self.value, self.valid = parameter, value, valid
