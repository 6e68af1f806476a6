from heactv.fmus._slave import SubsystemSlave
from heactv.components.vehicle import VehicleBody


class HeactvVehicle(SubsystemSlave):
    model_class = VehicleBody
    description = "Vehicle body longitudinal and heave dynamics with sprung cushion plate (P1 Eqs. 1-4, 10; P2 Eq. 14)"
