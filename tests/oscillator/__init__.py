"""Test-only oscillator component and FMU shims (built by tests/oscillator/build.py)."""
