"""Error-controlled variable step (heactv.system.engine.adaptive) on the coupled oscillators."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from heactv.system.engine.adaptive import AdaptiveMaster, run_adaptive
from heactv.system.engine.errors import SimulationError, UsageError
from heactv.system.engine.master import simulate

from oscillator.fixtures import exact, oscillator_system, test_fmus  # noqa: F401

REC = ["m1.x", "m2.x", "m1.v", "m2.v"]


def _err(res) -> float:
    t = np.asarray(res.column("time"))
    ex = exact(t)
    return float(max(np.max(np.abs(res.column("m1.x") - ex[:, 0])), np.max(np.abs(res.column("m2.x") - ex[:, 1]))))


def test_meets_tolerance_with_fewer_steps_than_fixed(test_fmus):
    s = oscillator_system(test_fmus, stop=10.0)
    res = run_adaptive(s, tolerance=1e-5, h_min=1e-4, h_max=0.5, h0=0.01, record=REC)
    assert res.status == "completed"
    np.testing.assert_allclose(res.column("time")[-1], 10.0, rtol=0, atol=1e-12,
                               err_msg="the last step ends at the stop time")
    # every accepted step met the local tolerance (no step forced at h_min)
    assert res.adaptive["forced"] == 0
    assert max(e for _, _, e in res.adaptive["history"]) <= 1.0
    assert res.steps == len(res.adaptive["history"]) == len(res.column("time")) - 1
    err_a = _err(res)
    assert err_a <= 0.05, f"global error {err_a:.4g} m against the exact solution"
    # a fixed step with twice the number of macro-steps is still less accurate
    n_fixed = 2 * res.steps
    fixed = simulate(s, step=10.0 / n_fixed, record=REC)
    err_f = _err(fixed)
    assert err_f > err_a, (n_fixed, err_f, res.steps, err_a)
    # the step varies (grows where the coupling is smooth, shrinks where it is not)
    hs = [h for _, h, _ in res.adaptive["history"]]
    assert max(hs) > 3 * min(hs[:-1])


def test_rejected_step_restores_state_exactly(test_fmus):
    s = oscillator_system(test_fmus, stop=2.0)
    # a first step far too large: rejected, rolled back, retried smaller
    a = run_adaptive(s, tolerance=1e-6, h_min=1e-4, h_max=0.5, h0=0.5, record=REC)
    assert a.adaptive["rejected"] >= 1 and a.adaptive["rejections"][0][0] == 0.0
    h1 = a.adaptive["history"][0][1]
    # the same run started directly with the step that was accepted: bit-identical results,
    # so the rejected attempts left no trace in the FMUs (states restored exactly)
    b = run_adaptive(s, tolerance=1e-6, h_min=1e-4, h_max=0.5, h0=h1, record=REC)
    assert not [r for r in b.adaptive["rejections"] if r[0] == 0.0]
    ta, tb = np.asarray(a.column("time")), np.asarray(b.column("time"))
    n = min(len(ta), len(tb))
    # identical as long as the controllers agree (they do: same state after the first step)
    same = int(np.argmax(ta[:n] != tb[:n])) if np.any(ta[:n] != tb[:n]) else n
    assert same >= 2
    for name in REC:
        np.testing.assert_array_equal(a.column(name)[:same], b.column(name)[:same],
                                      err_msg=f"{name} after a rollback differs from a run without one")


def test_discard_shrinks_the_step_and_retries(test_fmus):
    # m1 discards every step that reaches past t = 1 s (fmi2Discard, state unchanged)
    s = oscillator_system(test_fmus, stop=2.0, fail_time=1.0, fail_mode=1)
    m = AdaptiveMaster(s, tolerance=1e-3, h_min=1e-3, h_max=0.2, h0=0.2, record=REC)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(SimulationError, match="discarded the step .* even at h_min") as exc:
            m.run()
    res = exc.value.result
    assert res.status == "failed"
    disc = [(t, h) for t, h, e in res.adaptive["rejections"] if e == "discard"]
    assert len(disc) >= 3 and res.adaptive["discards"] == len(disc)
    # the step was shrunk and retried: smaller and smaller steps got the run up to just before 1 s
    assert disc[-1][1] < disc[0][1]
    assert 1.0 - 2e-3 <= res.end_time <= 1.0, res.end_time
    np.testing.assert_allclose(res.column("time")[-1], res.end_time, rtol=0, atol=0)


def test_usage_errors(test_fmus):
    s = oscillator_system(test_fmus, stop=1.0)
    with pytest.raises(UsageError, match="h0"):
        run_adaptive(s, tolerance=1e-3, h_min=1e-3, h_max=0.1, h0=1.0)
    with pytest.raises(UsageError, match="tolerance"):
        run_adaptive(s, tolerance=0.0, h_min=1e-3, h_max=0.1)
    with pytest.raises(UsageError, match="h_min"):
        run_adaptive(s, tolerance=1e-3, h_min=0.2, h_max=0.1)


def test_a_forced_step_widened_to_the_remainder_ends_the_run(test_fmus, tmp_path):
    """At h_min with the remainder just above it, the step widened to the remainder is accepted
    (it cannot shrink further), not rejected for ever: run in a child process with a deadline,
    since the old rule never returned."""
    import json
    import subprocess
    import sys
    from heactv.system.engine.ssp import export_ssp
    ssp = export_ssp(oscillator_system(test_fmus, stop=1.0), tmp_path / "osc.ssp")
    code = ("import json, sys, warnings; warnings.simplefilter('ignore')\n"
            "from heactv.system.engine.adaptive import run_adaptive\n"
            "from heactv.system.engine.ssp import read_ssp\n"
            "r = run_adaptive(read_ssp(sys.argv[1]), tolerance=1e-12, h_min=0.3, h_max=0.45, h0=0.45)\n"
            "print(json.dumps({'status': r.status, 'end': r.end_time, 'forced': r.adaptive['forced'],\n"
            "                  'history': r.adaptive['history']}))\n")
    proc = subprocess.run([sys.executable, "-c", code, str(ssp)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["status"] == "completed" and out["end"] == 1.0
    # 0.3 + 0.3 forced at h_min, then the remaining 0.4 (> h_min, < h_max) forced too
    assert [round(h, 12) for _, h, _ in out["history"]] == [0.3, 0.3, 0.4]
    assert out["forced"] == 3


def test_extrapolation_estimate_takes_one_dostep_per_step(test_fmus):
    """estimate="extrapolation": the error is the difference between the coupling outputs at t+H
    and the values the inputs were held at over the step (zero-order hold), so each attempt is
    one doStep per FMU instead of step doubling's three."""
    s = oscillator_system(test_fmus, stop=10.0)
    res = run_adaptive(s, tolerance=0.01, h_min=1e-4, h_max=0.5, h0=0.01, record=REC, estimate="extrapolation")
    assert res.status == "completed" and res.adaptive["forced"] == 0
    assert max(e for _, _, e in res.adaptive["history"]) <= 1.0
    attempts = res.steps + res.adaptive["rejected"] + res.adaptive["discards"]
    assert res.dosteps == {"m1": attempts, "m2": attempts}
    err = _err(res)
    # the held values change by at most 1 % (+ 0.01 absolute) per step: a global error of 0.0144 m
    # here, below the fixed 20 ms step's (0.0254 m with 500 doSteps per FMU; this run: ~800)
    assert err <= 0.02, err
    fixed = simulate(s, step=0.02, record=REC)
    assert _err(fixed) > err
    with pytest.raises(UsageError, match="estimate"):
        AdaptiveMaster(s, tolerance=0.01, h_min=1e-4, h_max=0.5, estimate="halving")


def test_without_rollback_no_state_is_saved_and_each_error_sizes_the_next_step(test_fmus):
    """rollback=False: one doStep per FMU and step, no fmi2GetFMUstate, every step accepted; the
    run equals the rollback run wherever that one rejected nothing, and its error stays bounded."""
    s = oscillator_system(test_fmus, stop=10.0)
    kw = dict(tolerance=0.01, h_min=1e-4, h_max=0.5, h0=0.01, record=REC, estimate="extrapolation")
    with_rb = run_adaptive(s, **kw)
    m = AdaptiveMaster(s, rollback=False, **{k: v for k, v in kw.items() if k != "record"}, record=REC)
    saved = []
    m._prepare()
    for inst in m.instances.values():
        orig = inst.get_state
        inst.get_state = lambda orig=orig: saved.append(1) or orig()
    res = m.run()
    assert res.status == "completed" and not saved, "no FMU state may be saved without rollback"
    assert res.adaptive["rejected"] == 0 and res.adaptive["forced"] == 0
    assert res.dosteps == {"m1": res.steps, "m2": res.steps}
    # the same steps as the rollback run up to its first rejection (identical decisions there)
    first_reject = with_rb.adaptive["rejections"][0][0]
    n = sum(1 for t, _, _ in with_rb.adaptive["history"] if t < first_reject)
    assert n >= 3 and res.adaptive["history"][:n] == with_rb.adaptive["history"][:n]
    # and where the rollback run rejects nothing at all, the two runs are the same run
    loose = dict(kw, tolerance=0.5, h_max=0.05)
    a, b = run_adaptive(s, **loose), run_adaptive(s, rollback=False, **loose)
    assert a.adaptive["rejected"] == 0 and a.adaptive["history"] == b.adaptive["history"]
    np.testing.assert_array_equal(a.column("m1.x"), b.column("m1.x"))
    # steps above the tolerance are counted, not repeated; the error stays that of the rollback run's order
    over = [e for _, _, e in res.adaptive["history"] if e > 1.0]
    assert res.adaptive["over"] == len(over)
    assert _err(res) <= 2.0 * _err(with_rb) + 1e-3, (_err(res), _err(with_rb))
    with pytest.raises(UsageError, match="rollback"):
        AdaptiveMaster(s, tolerance=0.01, h_min=1e-4, h_max=0.5, rollback=False)  # step doubling
