"""The FMI shim re-evaluates outputs only after an input that some output depends on directly
changed (fmus/_slave.py, ``set_real``).  That is right only if every model's ``feedthrough``
lists every input its outputs read: checked here numerically for every FMU's model, at its
default state and inputs and at seeded random perturbations of them.
"""
from __future__ import annotations

import numpy as np
import pytest

from heactv.fmus.catalog import model_classes

MODELS = model_classes()


@pytest.mark.parametrize("name", sorted(MODELS))
def test_inputs_outside_the_feedthrough_change_no_output(name):
    cls = MODELS[name]
    model = cls(cls.params_class())
    feeds = {i for deps in cls.feedthrough.values() for i in deps}
    silent = [j for j, s in enumerate(cls.inputs) if s.name not in feeds]
    if not silent:
        pytest.skip(f"{name}: every input feeds some output")
    rng = np.random.default_rng(17)
    x = model.initial_state()
    for trial in range(20):
        u = model.default_inputs().astype(float).copy()
        if trial:
            u = u + rng.normal(0.0, 1.0, u.shape) * (np.abs(u) + 0.1)
        y0 = np.asarray(model.outputs_of(0.0, x, u), dtype=float)
        for j in silent:
            v = u.copy()
            v[j] = v[j] + rng.normal(0.0, 1.0) * (abs(v[j]) + 1.0)
            y1 = np.asarray(model.outputs_of(0.0, x, v), dtype=float)
            same = (y1 == y0) | (np.isnan(y1) & np.isnan(y0))
            assert same.all(), (f"{name}: input {cls.inputs[j].name} is in no feedthrough but changes "
                                f"{[s.name for s, ok in zip(cls.outputs, same) if not ok]}")
