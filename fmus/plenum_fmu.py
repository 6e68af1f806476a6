"""FMU shim: Air cushion: fan, skirt leakage (P1 Eq. 11), compressible plenum (P1 Eqs. 12, 15-20)."""
from heactv.fmus._slave import SubsystemSlave
from heactv.components.plenum import Plenum


class HeactvPlenum(SubsystemSlave):
    model_class = Plenum
    description = "Air cushion: fan, skirt leakage (P1 Eq. 11), compressible plenum (P1 Eqs. 12, 15-20)"
