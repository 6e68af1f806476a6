"""FMU shim: the controller subsystem (Track speed/slip, cushion fan and propeller feed-forward control)."""
from heactv.fmus._slave import SubsystemSlave
from heactv.components.controller import Controller


class HeactvController(SubsystemSlave):
    model_class = Controller
    description = "Track speed/slip, cushion fan and propeller feed-forward control"
