"""FMU shim: the sensors subsystem (Seeded sampled sensor models (GNSS, encoder, IMU, ultrasonic, pressure, bus))."""
from heactv.fmus._slave import SubsystemSlave
from heactv.components.sensors import Sensors


class HeactvSensors(SubsystemSlave):
    model_class = Sensors
    description = "Seeded sampled sensor models (GNSS, encoder, IMU, ultrasonic, pressure, bus)"
