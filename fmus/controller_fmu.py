"""FMU shim: the controller subsystem (Track speed/slip, cushion fan and propeller feed-forward control),
as a sampled-data controller: the FMU's outputs are the commands of the end of the last step, held.

The component (:class:`heactv.components.controller.Controller`) is the continuous law: its commands
depend directly on ``v``, ``slip``, ``z`` and ``p_cushion`` (its ``feedthrough``), the form the
monolithic reference integrates.  The FMU samples it once per communication step: at the end of
``fmi2DoStep(t_k, h)`` it evaluates the commands from the state at ``t_k + h`` and the inputs held
over the step, and holds them until the end of the next step; setting inputs does not change them.
So the FMU's outputs depend on its state only (its ModelStructure lists no dependency): a command
computed from the inputs of one step acts over the next, as on real hardware, and every master
(Gauss-Seidel, Jacobi with either output sampling, libcosim, ecos) gives the same commands.  Before
the first step the outputs are the commands of the start time, evaluated when initialization ends.
docs/control.md, section 5.
"""
from typing import Any

from heactv.fmus._slave import SubsystemSlave
from heactv.components.controller import Controller


class HeactvController(SubsystemSlave):
    model_class = Controller
    description = ("Track speed/slip, cushion fan and propeller feed-forward control; commands sampled at "
                   "the end of each step and held (no direct feedthrough)")

    def __init__(self, **kwargs: Any):
        super().__init__(**kwargs)
        #: True from the end of initialization: inputs no longer change the (held) outputs
        self._holding = False

    # -- held outputs: an input set after initialization leaves them as they are -------------
    def _set_input(self, i: int, value: float) -> None:
        self._u[i] = value
        if not self._holding:
            self._y_dirty = True

    def set_real(self, vrs, values):
        dirty = self._y_dirty
        result = super().set_real(vrs, values)
        if self._holding:
            self._y_dirty = dirty
        return result

    def exit_initialization_mode(self):
        super().exit_initialization_mode()
        if self._initialized and self._refresh_outputs():
            # the commands of the start time, from the inputs set until now; held until the first step
            self._holding = True

    # do_step: the base class evaluates the outputs at the end of the step from the new state and the
    # inputs of the step, and clears _y_dirty; they are then held until the next step ends.

    # -- FMU state ------------------------------------------------------------------------------
    def _get_fmu_state(self) -> dict[str, Any]:
        state = super()._get_fmu_state()
        state["holding"] = self._holding
        return state

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        super()._set_fmu_state(state)
        self._holding = state["holding"]

    # -- model description: no output depends directly on an input --------------------------------
    def _add_dependencies(self, root) -> None:
        outputs = root.find("ModelStructure/Outputs")
        if outputs is None:
            return
        for unknown in outputs:
            unknown.set("dependencies", "")
