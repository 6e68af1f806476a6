"""The exchange plan's operations, with named fields.

A plan is a list of :class:`PortOp`: one batched ``fmi2SetReal`` of a component's inputs
(``is_input``, values gathered from the published outputs by ``refs``) or one ``fmi2GetReal``
of its outputs (published under ``keys``), built by the master
(:meth:`~.master.Master.exchange_plan`, :meth:`~.master.Master.component_ports`).

The lean loops (:mod:`.algorithms`) run a step as one precomputed program: a list of
:class:`FlatOp` (a ``fmi2DoStep``, ``fmi2SetReal`` or ``fmi2GetReal`` with its argument
arrays, ``kind`` one of :data:`STEP`, :data:`SET`, :data:`GET`) on two flat lists, the values
of every output and of every connected input (:class:`FlatLayout`: which slot holds which
``(component, variable)``).
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

from .fmu import Instance, RealPort

__all__ = ["PortOp", "ComponentPorts", "FlatOp", "FlatLayout", "Extrapolated", "STEP", "SET", "GET", "XSET"]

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


#: :attr:`FlatOp.kind`: fmi2DoStep, fmi2SetReal of inputs gathered from the outputs, fmi2GetReal,
#: fmi2SetReal (and fmi2SetRealInputDerivatives) of extrapolated inputs (:class:`Extrapolated`)
STEP, SET, GET, XSET = 0, 1, 2, 3

#: the four histories an extrapolated input is made of, in :attr:`Extrapolated.weights` order:
#: the latest published value (Gauss-Seidel: at t+h for a source already stepped), the value at
#: the communication point t_k, at t_k-1, at t_k-2
HISTORY = ("latest", "t_k", "t_k-1", "t_k-2")


class Extrapolated(NamedTuple):
    """How an XSET op makes a component's inputs for its step from the coupling history: per
    input, the weights of its source's values (:data:`HISTORY`)."""
    #: the source slots (flat list of outputs) of the inputs, in port order
    sources: tuple[int, ...]
    #: per input, the weights of the value set (the mean of the extrapolation polynomial over the
    #: step for an FMU that holds its inputs; the value at t_k for one that interpolates)
    weights: tuple[tuple[float, float, float, float], ...]
    #: whether the values are set (False: they already are, from the exchange at t_k)
    set_values: bool
    #: canInterpolateInputs: fmi2SetRealInputDerivatives (status returned) and per input the
    #: weights of its first derivative [1/s]; None: the FMU holds its inputs
    set_derivatives: Callable[..., int] | None
    derivative_weights: tuple[tuple[float, float, float, float], ...] | None
    #: the order (1) per input and the derivative buffer of fmi2SetRealInputDerivatives
    orders: Any
    derivatives: Any


class FlatOp(NamedTuple):
    """One FMI call of a lean loop's step program, with everything it needs precomputed.

    The field order is the order the lean loops unpack (one ``for ... in program``)."""
    kind: int
    component: str
    instance: Instance
    #: the raw FMI function (ctypes, or the isolation proxy's): fmi2DoStep / fmi2SetReal / fmi2GetReal
    call: Callable[..., int]
    #: the fmi2Component handle
    handle: Any
    #: value references, their number and the value buffer of the port (None for STEP)
    vrs: Any
    n: int
    values: Any
    #: GET: the ``n`` values as a ``memoryview`` of ``values`` (``view.tolist()`` is the fastest read)
    view: Any
    #: the variable names of the port (messages)
    names: tuple[str, ...]
    #: SET: ``operator.itemgetter`` of the source slots in the flat list of outputs
    gather: Callable[[list[float]], Any] | None
    #: where the port's values live in the flat list (outputs for GET, inputs for SET):
    #: ``[lo:hi]`` when contiguous, else the slots one by one in ``scattered``
    lo: int
    hi: int
    scattered: tuple[int, ...] | None
    #: STEP: the component's index (timing and counts) and its communication step ``rate * h`` [s]
    index: int
    step: float
    #: messages and failures are at the end of the step (t+h) rather than its start
    at_end: bool
    #: XSET: how the inputs are extrapolated
    extrapolated: Extrapolated | None = None


class FlatLayout(NamedTuple):
    """The slots of the lean loops' flat lists: every output, every connected input."""
    out_keys: list[Key]
    in_keys: list[Key]
    out_slot: dict[Key, int]
    in_slot: dict[Key, int]
