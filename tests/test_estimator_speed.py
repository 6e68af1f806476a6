"""Estimator after its speed rewrite: the same trajectories as the filterpy-object implementation it
replaced, and a rollback that restores it bit for bit.

The reference predates the plant's ground under the cushion (issue 16), so its configurations run
with ``cushion_soil = 0`` (the flow balance's model as it was).
``tests/reference/estimator_reference.npz`` was written by ``python -m benchmarks.estimator_cost
reference`` with the estimator before the rewrite (git c42825a: filterpy's ExtendedKalmanFilter /
UnscentedKalmanFilter objects and IMMEstimator): the inputs (220 samples at 10 ms: noisy, seeded
sensors with a dropout of each, a fan command with a lost sample, a sinkage step; see
benchmarks/estimator_cost.py), every configuration's full parameter set and its states after every
step.  The component is driven as the FMU drives it (fmus/_slave.py: ``advance`` per step).
"""
from __future__ import annotations

import copy
import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from heactv.components.estimator import Estimator, EstimatorParams

REFERENCE = Path(__file__).resolve().parent / "reference" / "estimator_reference.npz"
#: largest deviation from the reference, relative to each signal's largest magnitude in the run
RTOL = 1e-12


@pytest.fixture(scope="module")
def reference():
    with np.load(REFERENCE) as ref:
        return {k: ref[k] for k in ref.files}


def _params(reference, config: str) -> dict:
    """The configuration's parameters, with the cushion soil the reference did not model."""
    return {**json.loads(str(reference[f"{config}/params"])), "cushion_soil": 0}


def _configs():
    with np.load(REFERENCE) as ref:
        return [str(c) for c in ref["configs"]]


def _run(est: Estimator, h: float, U: np.ndarray, x: np.ndarray | None = None, k0: int = 0, k1: int | None = None):
    """States after each step ``k0 .. k1-1`` (``advance(k h, h, x, U[k])``), starting from ``x``."""
    x = est.initial_state() if x is None else x
    k1 = len(U) if k1 is None else k1
    X = np.empty((k1 - k0, len(Estimator.states)))
    Y = np.empty((k1 - k0, len(Estimator.outputs)))
    for j, k in enumerate(range(k0, k1)):
        x = est.advance(k * h, h, x, U[k])
        X[j] = x
        Y[j] = est.outputs_of((k + 1) * h, x, U[k])
    return X, Y, x


def _same(a, b, path="extra"):
    """Exact equality of two nested saved states (arrays bit for bit)."""
    assert type(a) is type(b), path
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            _same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (u, v) in enumerate(zip(a, b)):
            _same(u, v, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), path
    else:
        assert a == b or (a != a and b != b), path


def test_reference_is_small_and_complete(reference):
    assert REFERENCE.stat().st_size < 300_000
    configs = [str(c) for c in reference["configs"]]
    kinds = {(json.loads(str(reference[f"{c}/params"]))["filter_type"],
              json.loads(str(reference[f"{c}/params"]))["sinkage_model"]) for c in configs}
    assert kinds >= {(ft, sm) for ft in (0, 1) for sm in (0, 1, 2, 3)}
    assert [str(s) for s in reference["states"]] == [s.name for s in Estimator.states]
    assert [str(s) for s in reference["inputs"]] == [s.name for s in Estimator.inputs]


@pytest.mark.parametrize("config", _configs())
def test_matches_the_reference(reference, config):
    params = EstimatorParams(**_params(reference, config))
    h = float(reference[f"{config}/h"])
    ref = reference[f"{config}/x"]
    est = Estimator(params)
    x0 = est.initial_state()
    X, Y, _ = _run(est, h, reference["U"])
    got = np.vstack([x0, X])
    # per signal: |got - ref| <= RTOL max |ref| (an innovation or a rate crossing zero has no relative error)
    scale = np.max(np.abs(ref), axis=0)
    dev = np.abs(got - ref)
    bad = dev > RTOL * scale
    names = [s.name for s in Estimator.states]
    assert not bad.any(), {names[j]: float(np.max(dev[:, j] / np.where(scale[j] > 0, scale[j], 1.0)))
                           for j in np.flatnonzero(bad.any(axis=0))}
    # the outputs are the first states
    np.testing.assert_array_equal(Y, X[:, :len(Estimator.outputs)])
    # the covariance at the end
    P_ref = reference[f"{config}/P"]
    np.testing.assert_allclose(est.P, P_ref, rtol=0, atol=RTOL * np.max(np.abs(P_ref)))
    # and the run moves: the IMM switches, the flow balance works (not a trivially equal trajectory)
    if params.sinkage_model >= 1:
        assert np.ptp(got[:, names.index("mu_manoeuvre")]) > 0.3
    if params.sinkage_model == 3:
        assert np.ptp(got[:, names.index("nis_flow")]) > 0.0


@pytest.mark.parametrize("sinkage_model", [0, 1, 2, 3])
@pytest.mark.parametrize("filter_type", [0, 1])
def test_rollback_is_bit_identical(reference, filter_type, sinkage_model):
    # what the FMU saves (fmus/_slave.py): the state vector and a deep copy of the extra state, pickled;
    # restored into the same instance after running on, and into a new one: the same outputs bit for bit
    U = reference["U"]
    h = 0.01
    params = EstimatorParams(**{**_params(reference, f"ekf_m{sinkage_model}"),
                                "filter_type": filter_type})
    k_save = 120  # before the sinkage step (at 60 % of the record) and in the pressure dropout's wake
    est = Estimator(params)
    X0, Y0, x = _run(est, h, U, k1=k_save)
    saved = pickle.loads(pickle.dumps({"x": x.copy(), "extra": copy.deepcopy(est.get_extra_state())}))
    _, first, _ = _run(est, h, U, x, k0=k_save)
    runs = [first]
    for target in (est, Estimator(params)):
        target.set_extra_state(copy.deepcopy(saved["extra"]))
        _, again, _ = _run(target, h, U, saved["x"].copy(), k0=k_save)
        runs.append(again)
    # uninterrupted
    _, full, _ = _run(Estimator(params), h, U)
    for r in runs:
        assert np.array_equal(r, first)
    assert np.array_equal(full[k_save:], first)
    assert np.array_equal(full[:k_save], Y0)
    # the saved extra state is restored exactly
    est.set_extra_state(copy.deepcopy(saved["extra"]))
    _same(est.get_extra_state(), saved["extra"])


def test_saved_state_has_no_temporaries():
    # what survives a rollback is x and the filter objects' arrays; the closed-form filters keep their
    # constant model outside the saved state, and nothing but constants of the parameters on the instance
    est = Estimator(EstimatorParams(sinkage_model=3))
    x = est.initial_state()
    before = {k: v for k, v in vars(est).items() if k not in ("filter", "imm", "last_K", "z_initialised")}
    u = est.default_inputs()
    for k in range(1, 50):
        x = est.update_discrete(k * 0.01, x, u)
    after = {k: v for k, v in vars(est).items() if k not in ("filter", "imm", "last_K", "z_initialised")}
    assert before.keys() == after.keys()
    for k in before:
        assert before[k] is after[k], k
    extra = est.get_extra_state()
    assert "_model" not in extra["filter"] and "_models" not in extra["imm"] and "_M" not in extra["imm"]
