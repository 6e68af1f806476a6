"""The system as data: components (FMU + parameters), connections, and the experiment.

Used by the master (:mod:`.master`), the run recipe (:mod:`.run`), the SSP reader/writer
(:mod:`.ssp`), the vehicle scenario (:mod:`heactv.system.vehicle`) and the CLI.  Names are
``component.variable``.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

from .errors import SystemDescriptionError, UsageError

__all__ = ["Component", "Connection", "Experiment", "System", "split_name", "ALGORITHMS", "OUTPUT_SAMPLINGS",
           "EXTRAPOLATIONS"]

#: the most communication steps one run may take (a step that makes more is a typo)
MAX_STEPS = 1e12
#: co-simulation algorithms (docs/master.md)
ALGORITHMS = ("jacobi", "gauss-seidel", "adaptive")
#: when outputs are read: consistent with the inputs just set (feedthrough order), or right
#: after doStep, before the new inputs are set (libcosim's and ecos' fixed-step semantics)
OUTPUT_SAMPLINGS = ("consistent", "after-step")
#: input extrapolation of the coupling signals (docs/master.md, "Higher-order coupling"): none is
#: the zero-order hold
EXTRAPOLATIONS = ("none", "linear", "quadratic")


def split_name(text: str, what: str = "name") -> tuple[str, str]:
    """``"vehicle.x"`` -> ``("vehicle", "x")`` (split at the first dot)."""
    comp, dot, var = str(text).partition(".")
    if not dot or not comp or not var:
        raise UsageError(f"{what} {text!r} is not of the form component.variable")
    return comp, var


@dataclass
class Component:
    """One FMU instance in the system."""
    name: str
    fmu: Path
    parameters: dict[str, Any] = field(default_factory=dict)
    #: start values of inputs (or other non-parameter variables) set before initialization
    start_values: dict[str, Any] = field(default_factory=dict)
    #: communication step of this component as a multiple of the base step (multi-rate)
    rate: int = 1

    def __post_init__(self):
        self.fmu = Path(self.fmu)


@dataclass(frozen=True)
class Connection:
    """``src_component.src_variable`` (an output) -> ``dst_component.dst_variable`` (an input)."""
    src_component: str
    src_variable: str
    dst_component: str
    dst_variable: str

    @classmethod
    def of(cls, src: str, dst: str) -> "Connection":
        a, b = split_name(src, "connection source")
        c, d = split_name(dst, "connection target")
        return cls(a, b, c, d)

    @property
    def src(self) -> str:
        return f"{self.src_component}.{self.src_variable}"

    @property
    def dst(self) -> str:
        return f"{self.dst_component}.{self.dst_variable}"

    def __str__(self) -> str:
        return f"{self.src} -> {self.dst}"


@dataclass
class Experiment:
    """How a system is run: the time span, the step, the algorithm and its options.

    One record of what :func:`heactv.system.engine.run.run` needs besides the system; the SSP
    reader fills it from ``DefaultExperiment`` and the heactv annotation, the exporter writes
    it back (docs/ssp.md), and every command runs a system's own experiment unless told
    otherwise (:meth:`replace`).
    """
    start_time: float = 0.0
    stop_time: float = 1.0
    #: base communication step [s]; None: the caller must give one
    step: float | None = None
    algorithm: str = "jacobi"
    output_sampling: str = "consistent"
    #: ``"component.variable OP value"``, e.g. ``"vehicle.x >= 50"``
    stop_condition: str | None = None
    iterate_loops: bool = False
    #: the adaptive algorithm's error tolerance (rtol = atol)
    tolerance: float | None = None
    #: input extrapolation of the coupling signals from past communication points (EXTRAPOLATIONS)
    extrapolation: str = "none"

    def replace(self, **changes: Any) -> "Experiment":
        """A copy with ``changes`` (None values are ignored: "not given")."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})

    def check(self, where: str = "experiment") -> "Experiment":
        """Raise :class:`UsageError` naming ``where`` for an experiment that cannot run."""
        if not (math.isfinite(self.start_time) and math.isfinite(self.stop_time)
                and self.stop_time > self.start_time):
            raise UsageError(f"{where}: stop time {self.stop_time!r} must be greater than start time "
                             f"{self.start_time!r}")
        if self.step is not None:
            if not (math.isfinite(self.step) and self.step > 0):
                raise UsageError(f"{where}: step size must be > 0, got {self.step!r}")
            steps = (self.stop_time - self.start_time) / self.step
            if not (self.step >= sys.float_info.min and steps <= MAX_STEPS):
                raise UsageError(f"{where}: step size {self.step!r} s makes {steps:.3g} steps over "
                                 f"{self.stop_time - self.start_time!r} s (at most {MAX_STEPS:.0e})")
            if self.algorithm != "adaptive" and steps < 1 - 1e-9:
                # a fixed-step run shorter than one step would make no step and say "completed"
                raise UsageError(f"{where}: stop - start = {self.stop_time - self.start_time!r} s is shorter "
                                 f"than one step ({self.step!r} s): the run would make no step")
        if self.algorithm not in ALGORITHMS:
            raise UsageError(f"{where}: unknown algorithm {self.algorithm!r}; choose one of "
                             f"{', '.join(ALGORITHMS)}")
        if self.output_sampling not in OUTPUT_SAMPLINGS:
            raise UsageError(f"{where}: output sampling {self.output_sampling!r}; choose one of "
                             f"{', '.join(OUTPUT_SAMPLINGS)}")
        if self.tolerance is not None and not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise UsageError(f"{where}: tolerance must be > 0, got {self.tolerance!r}")
        if self.extrapolation not in EXTRAPOLATIONS:
            raise UsageError(f"{where}: extrapolation {self.extrapolation!r}; choose one of "
                             f"{', '.join(EXTRAPOLATIONS)}")
        if self.extrapolation != "none" and self.algorithm == "adaptive":
            raise UsageError(f"{where}: the adaptive algorithm does not extrapolate the coupling signals "
                             f"(extrapolation {self.extrapolation!r})")
        return self


@dataclass
class System:
    """Components, connections and the default experiment."""
    name: str = "system"
    components: dict[str, Component] = field(default_factory=dict)
    connections: list[Connection] = field(default_factory=list)
    experiment: Experiment = field(default_factory=Experiment)
    #: free-form notes of whoever built the system (e.g. connections left out); the engine
    #: never reads them
    metadata: dict[str, Any] = field(default_factory=dict)
    source: str | None = None  # file the system was read from (for messages)

    def copy(self) -> "System":
        return copy.deepcopy(self)

    def add(self, name: str, fmu: str | Path, parameters: dict[str, Any] | None = None,
            **kw: Any) -> Component:
        if name in self.components:
            raise SystemDescriptionError(f"duplicate component name {name!r}")
        c = Component(name, Path(fmu), dict(parameters or {}), **kw)
        self.components[name] = c
        return c

    def connect(self, src: str, dst: str) -> Connection:
        c = Connection.of(src, dst)
        self.connections.append(c)
        return c

    def component(self, name: str) -> Component:
        try:
            return self.components[name]
        except KeyError:
            raise UsageError(f"unknown component {name!r}; components: "
                             f"{', '.join(self.components) or '(none)'}") from None

    def set(self, name: str, value: Any) -> None:
        """Set a parameter (or start value) ``component.variable = value``."""
        comp, var = split_name(name, "parameter")
        self.component(comp).parameters[var] = value

    def remove(self, name: str) -> None:
        """Remove a component and every connection touching it."""
        self.component(name)
        del self.components[name]
        self.connections = [c for c in self.connections
                            if name not in (c.src_component, c.dst_component)]

    def connections_of(self, comp: str) -> Iterator[Connection]:
        for c in self.connections:
            if comp in (c.src_component, c.dst_component):
                yield c
