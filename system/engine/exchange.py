"""The exchange plan's operations, with named fields.

A plan is a list of :class:`PortOp`: one batched ``fmi2SetReal`` of a component's inputs
(``is_input``, values gathered from the published outputs by ``refs``) or one ``fmi2GetReal``
of its outputs (published under ``keys``).  The lean after-step loop runs one
:class:`AfterStepOp` per component.  Both are built by the master
(:meth:`~.master.Master.exchange_plan`, :meth:`~.master.Master.component_ports`,
:meth:`~.master.Master.after_step_plan`).
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

from .fmu import Instance, RealPort

__all__ = ["PortOp", "ComponentPorts", "AfterStepOp"]

Key = tuple[str, str]


class PortOp(NamedTuple):
    """One batched value transfer of one component."""
    #: True: set the component's inputs; False: get (publish) its outputs
    is_input: bool
    component: str
    port: RealPort
    #: inputs: a C-level gather (``operator.itemgetter``) of the source keys from the published
    #: values; outputs: the keys the values are published under
    refs: Any
    #: ``(component, variable)`` of each value of the port
    keys: list[Key]


class ComponentPorts(NamedTuple):
    """A component's exchange as two batched ops: its connected inputs (None if it has none) and
    all its outputs."""
    inputs: PortOp | None
    outputs: PortOp


class AfterStepOp(NamedTuple):
    """One component's calls in the lean after-step Jacobi step."""
    component: str
    instance: Instance
    #: the raw FMI calls (ctypes functions, or the isolation proxy's)
    do_step: Callable[..., int]
    get_real: Callable[..., int]
    set_real: Callable[..., int]
    out_port: RealPort
    #: the connected inputs' port and the gather of their values from the step's flat list of
    #: outputs (None: no connected input)
    in_port: RealPort | None
    gather: Callable[[list[float]], Any] | None
