"""FMU shim: 12 V bus: lead-acid pack (Thevenin), track DC motors, IC-engine recharger."""
from heactv.fmus._slave import SubsystemSlave
from heactv.components.electrical import Electrical


class HeactvElectrical(SubsystemSlave):
    model_class = Electrical
    description = "12 V bus: lead-acid pack (Thevenin), track DC motors, IC-engine recharger"
