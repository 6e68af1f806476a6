"""Test FMU: the fault-injection component (mode 2 logs at status Error and refuses)."""
from pythonfmu.enums import Fmi2Status

from heactv.fmus._slave import SubsystemSlave
from heactv.components.faulty import Faulty


class HeactvTestFaulty(SubsystemSlave):
    model_class = Faulty
    description = "fault injection"

    def do_step(self, current_time, step_size):
        p = self._model.params
        if p.fail_mode == 2 and current_time + step_size > p.fail_time:
            self.log(f"{self.instance_name}: planned error at t={current_time!r} s", Fmi2Status.error)
            return False
        return super().do_step(current_time, step_size)
