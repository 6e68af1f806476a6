"""The system as data: components (FMU + parameters), connections, experiment.

Used by the master (:mod:`.master`), the SSP reader/writer (:mod:`.ssp`), the default
vehicle system (:mod:`.default_system`) and the CLI.  Names are ``component.variable``.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

from .errors import SystemDescriptionError, UsageError

__all__ = ["Component", "Connection", "System", "split_name"]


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
class System:
    """Components, connections and the default experiment."""
    name: str = "system"
    components: dict[str, Component] = field(default_factory=dict)
    connections: list[Connection] = field(default_factory=list)
    start_time: float = 0.0
    stop_time: float = 1.0
    step: float | None = None
    #: free-form extras (e.g. the scenario's stop condition, summary definition)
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
