"""FMU shim: Propeller on a DC motor, actuator-disc momentum theory with figure of merit."""
from heactv.fmus._slave import SubsystemSlave
from heactv.components.propeller import Propeller


class HeactvPropeller(SubsystemSlave):
    model_class = Propeller
    description = "Propeller on a DC motor, actuator-disc momentum theory with figure of merit"
