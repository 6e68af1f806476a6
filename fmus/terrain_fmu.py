from heactv.fmus._slave import SubsystemSlave
from heactv.components.terrain import Terrain


class HeactvTerrain(SubsystemSlave):
    model_class = Terrain
    description = "Peat terramechanics of tracks and cushion plate (Wong; P1 Eqs. 5-9, P2 Table 1)"
