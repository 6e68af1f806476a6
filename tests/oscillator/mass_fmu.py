"""Test FMU: one mass of the coupled oscillators."""
from heactv.fmus._slave import SubsystemSlave
from heactv.components.oscillator import Mass


class HeactvTestMass(SubsystemSlave):
    model_class = Mass
    description = "test mass on a wall spring, coupled to another mass"
