"""Test FMU: a direct-feedthrough gain y = k u + b."""
from heactv.fmus._slave import SubsystemSlave
from heactv.components.oscillator import Gain


class HeactvTestGain(SubsystemSlave):
    model_class = Gain
    description = "test gain with direct feedthrough"
