"""FMU shim: Quasi-static air cushion: pressure from the fan/leakage balance (P1 Eq. 11)."""
from heactv.fmus._slave import SubsystemSlave
from heactv.components.plenum import QuasiStaticPlenum


class HeactvPlenumQS(SubsystemSlave):
    model_class = QuasiStaticPlenum
    description = "Quasi-static air cushion: pressure from the fan/leakage balance (P1 Eq. 11)"
