"""heactv.components: pure physics of the HEACTV subsystems (numpy/scipy, SI units, no FMI)."""
