"""Master algorithms on the coupled-oscillator test FMUs (tests/oscillator/)."""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from heactv.system.engine.errors import SimulationError, SystemDescriptionError, UsageError
from heactv.system.engine.checks import check_system
from heactv.system.engine.graph import find_algebraic_loops, gauss_seidel_order
from heactv.system.engine.master import Master, StopCondition, simulate
from heactv.system.engine.results import read_csv

from oscillator.fixtures import P, exact, gain_loop_system, oscillator_system, test_fmus  # noqa: F401


def max_error(res):
    t = res.column("time")
    ex = exact(t)
    return max(np.abs(res.column("m1.x") - ex[:, 0]).max(), np.abs(res.column("m2.x") - ex[:, 1]).max())


def test_jacobi_first_order(test_fmus):
    steps = [0.04, 0.02, 0.01]
    errs = [max_error(simulate(oscillator_system(test_fmus, stop=2.0), step=h)) for h in steps]
    orders = [math.log(errs[i] / errs[i + 1]) / math.log(steps[i] / steps[i + 1]) for i in range(2)]
    print("jacobi errors", errs, "orders", orders)
    for p in orders:
        assert 0.8 <= p <= 1.2
    assert errs[-1] < 5e-3


def test_gauss_seidel_better_than_jacobi(test_fmus):
    h = 0.02
    ej = max_error(simulate(oscillator_system(test_fmus, stop=10.0), step=h, algorithm="jacobi"))
    eg = max_error(simulate(oscillator_system(test_fmus, stop=10.0), step=h, algorithm="gauss-seidel"))
    print("jacobi", ej, "gauss-seidel", eg)
    assert eg < ej


def test_gauss_seidel_order_deterministic(test_fmus):
    s = oscillator_system(test_fmus)
    assert gauss_seidel_order(s) == ["m1", "m2"]
    s2 = oscillator_system(test_fmus)
    s2.components = {k: s2.components[k] for k in ("m2", "m1")}
    assert gauss_seidel_order(s2) == ["m2", "m1"]


def test_multirate(test_fmus):
    h, m, stop = 0.005, 4, 2.0
    res = simulate(oscillator_system(test_fmus, stop=stop), step=h, rates={"m2": m})
    assert res.status == "completed"
    assert res.dosteps["m2"] == round(stop / (m * h))
    assert res.dosteps["m1"] == round(stop / h)
    # compare at the slow communication points (the slow outputs are held in between)
    t = res.column("time")
    ex = exact(t)
    slow = slice(0, None, m)
    err = max(np.abs(res.column("m1.x")[slow] - ex[slow, 0]).max(),
              np.abs(res.column("m2.x")[slow] - ex[slow, 1]).max())
    # tolerance from the slow step: first-order coupling error ~ C * (m h)
    print("multirate error at the slow points", err, "slow step", m * h)
    assert 0.0 < err < 0.3 * (m * h)
    # with zero-order-hold inputs the fast mass sees the slow one held over m*h, so at the
    # slow points the result equals Jacobi at the slow step (same internal RK4 sub-steps)
    ref = simulate(oscillator_system(test_fmus, stop=stop), step=m * h)
    assert np.allclose(res.column("m2.x")[slow], ref.column("m2.x"), rtol=0, atol=1e-9)
    assert np.allclose(res.column("m1.x")[slow], ref.column("m1.x"), rtol=0, atol=1e-9)
    # the slow component's outputs are held between its communication points
    v2 = res.column("m2.v")
    assert v2[1] == v2[2] == v2[3] == v2[0]
    assert v2[4] != v2[3]


def test_multirate_refuses_non_multiple(test_fmus):
    with pytest.raises(UsageError, match="whole multiple"):
        Master(oscillator_system(test_fmus), step=0.01, rates={"m2": 2.5})
    with pytest.raises(UsageError, match="m2"):
        Master(oscillator_system(test_fmus, stop=0.03), step=0.01, rates={"m2": 2})


def test_algebraic_loop_refused_and_named(test_fmus):
    s = gain_loop_system(test_fmus)
    loops = find_algebraic_loops(s)
    assert loops == [["g1.u", "g1.y", "g2.u", "g2.y"]]
    with pytest.raises(SystemDescriptionError, match=r"g1\.u -> g1\.y -> g2\.u -> g2\.y -> g1\.u"):
        simulate(s, step=0.01)


def test_algebraic_loop_iteration_converges(test_fmus):
    k1, b1, k2, b2 = 0.5, 1.0, -0.8, 2.0
    res = simulate(gain_loop_system(test_fmus, k1, b1, k2, b2), step=0.01, iterate_loops=True,
                   tolerance=1e-13)
    y1 = (k1 * b2 + b1) / (1 - k1 * k2)
    y2 = k2 * y1 + b2
    assert np.allclose(res.column("g1.y"), y1, atol=1e-11)
    assert np.allclose(res.column("g2.y"), y2, atol=1e-11)


def test_no_loop_for_non_feedthrough(test_fmus):
    assert find_algebraic_loops(oscillator_system(test_fmus)) == []


def test_csv_incremental_and_complete(test_fmus, tmp_path):
    out = tmp_path / "r.csv"
    res = simulate(oscillator_system(test_fmus, stop=0.5), step=0.01, out=out)
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time", "m1.x", "m1.v", "m1.F_c", "m2.x", "m2.v", "m2.F_c"]
    assert len(rows) == 1 + 51 == 1 + res.steps + 1
    data = read_csv(out)
    assert np.allclose(data["time"], np.arange(51) * 0.01, rtol=0, atol=1e-15)
    assert data["time"][-1] == 0.5
    assert res.wall_time_s > 0 and set(res.dostep_time_s) == {"m1", "m2"}


def test_record_selection(test_fmus, tmp_path):
    res = simulate(oscillator_system(test_fmus, stop=0.1), step=0.01, record=["m2.x", "m1.x_other"])
    assert res.columns == ["time", "m2.x", "m1.x_other"]
    assert np.allclose(res.column("m1.x_other"), res.column("m2.x"))
    with pytest.raises(UsageError, match="nope"):
        simulate(oscillator_system(test_fmus, stop=0.1), step=0.01, record=["m2.nope"])


def test_stop_condition(test_fmus):
    res = simulate(oscillator_system(test_fmus, stop=5.0), step=0.01, stop_condition="m1.x <= 0.5")
    assert res.status == "stopped"
    x = res.column("m1.x")
    assert x[-1] <= 0.5 and np.all(x[:-1] > 0.5)
    assert StopCondition.parse("vehicle.x >= 50")(50.0)


# A Python exception escaping a pythonfmu callback (fmi2Fatal from do_step, the invalid
# parameter raised in exit_initialization_mode) leaves pythonfmu 0.7.0's reference counts
# corrupted: a later garbage collection in the same process may segfault (reproduced with
# gc.collect() after such runs).  Those cases run in a child process.
_CHILD = r"""
import json, sys
sys.path.insert(0, {tests!r})
from oscillator.fixtures import oscillator_system
from heactv.system.engine.master import Master
from heactv.system.engine.errors import SimulationError
from heactv.system.engine.results import read_csv
fmus = {fmus!r}
s = oscillator_system(fmus, stop=2.0, **{extra!r})
for k, v in {params!r}.items():
    s.components["m1"].parameters[k] = v
m = Master(s, step=0.1, out={out!r})
try:
    m.run()
    print(json.dumps({{"raised": False}}))
except SimulationError as e:
    import os
    # a run refused before its first row writes no CSV (an earlier file stays untouched)
    t = read_csv({out!r})["time"] if os.path.exists({out!r}) else []
    print(json.dumps({{"raised": True, "msg": str(e), "component": e.component, "time": e.time,
                      "status": e.result.status, "rows": len(t),
                      "last_t": float(t[-1]) if len(t) else None, "freed": m.instances == {{}}}}))
# results printed: end without the interpreter's teardown, where pythonfmu FMUs can abort
# (docs/fmus.md, "Teardown"), as the heactv console script does
import os
sys.stdout.flush()
os._exit(0)
"""


def _child(test_fmus, tmp_path, extra, params=None):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path
    code = _CHILD.format(tests=str(Path(__file__).parent), fmus={k: str(v) for k, v in test_fmus.items()},
                         extra=extra, params=params or {}, out=str(tmp_path / "fail.csv"))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_failure_mid_run_keeps_rows_discard(test_fmus, tmp_path):
    out = tmp_path / "fail.csv"
    s = oscillator_system(test_fmus, stop=2.0, fail_time=0.5, fail_mode=1)
    m = Master(s, step=0.1, out=out)
    with pytest.raises(SimulationError) as ei:
        m.run()
    e = ei.value
    assert e.component == "m1" and "Discard" in str(e) and "t=0.5" in str(e)
    assert "planned failure" in str(e)  # the FMU's own log message
    assert e.result.status == "failed" and m.result.status == "failed"
    data = read_csv(out)
    assert len(data["time"]) == 6 and data["time"][-1] == pytest.approx(0.5)
    assert m.instances == {}


def test_failure_mid_run_keeps_rows_fatal(test_fmus, tmp_path):
    r = _child(test_fmus, tmp_path, dict(fail_time=0.5, fail_mode=2))
    assert r["raised"] and r["component"] == "m1" and "Fatal" in r["msg"] and "t=0.5" in r["msg"]
    assert "planned crash" in r["msg"]
    assert r["status"] == "failed" and r["rows"] == 6 and r["last_t"] == pytest.approx(0.5) and r["freed"]


def test_invalid_parameter_reported(test_fmus, tmp_path):
    r = _child(test_fmus, tmp_path, {}, {"m": -1.0})
    assert r["raised"] and "MassParams.m = -1.0" in r["msg"] and r["component"] == "m1"
    assert r["rows"] == 0 and r["freed"]


def test_checks(test_fmus):
    s = oscillator_system(test_fmus)
    s.connect("m2.x", "m2.x_other")
    with pytest.raises(SystemDescriptionError, match="two sources"):
        check_system(s)
    s = oscillator_system(test_fmus)
    s.connect("m1.x_other", "m2.x")
    with pytest.raises(SystemDescriptionError, match="causality"):
        check_system(s)
    s = oscillator_system(test_fmus)
    s.connections[0] = type(s.connections[0])("m1", "nope", "m2", "x_other")
    with pytest.raises(SystemDescriptionError, match="nope"):
        check_system(s)
    s = oscillator_system(test_fmus)
    s.add("g", test_fmus["gain"])
    s.connect("m1.v", "g.u")  # 'g.u' declares no unit: nothing to compare, no error
    check_system(s)
    with pytest.warns(UserWarning, match="not connected"):
        s2 = oscillator_system(test_fmus)
        s2.connections.pop()
        check_system(s2)


def test_unit_mismatch(test_fmus):
    s = oscillator_system(test_fmus)
    s.connections[0] = type(s.connections[0])("m1", "v", "m2", "x_other")
    with pytest.raises(SystemDescriptionError, match="unit mismatch 'm/s' -> 'm'"):
        check_system(s)


def test_bad_usage(test_fmus):
    with pytest.raises(UsageError, match="step"):
        Master(oscillator_system(test_fmus), step=0.0)
    with pytest.raises(UsageError, match="stop time"):
        Master(oscillator_system(test_fmus), step=0.1, stop_time=0.0)
    with pytest.raises(UsageError, match="algorithm"):
        Master(oscillator_system(test_fmus), step=0.1, algorithm="rk4")


def test_state_serialize_roundtrip(test_fmus):
    from heactv.system.engine.fmu import Instance, load_fmu
    fmu = load_fmu(test_fmus["mass"])
    inst = Instance(fmu, "solo")
    try:
        inst.set("x0", 1.0)
        inst.setup_experiment(0.0)
        inst.enter_initialization_mode()
        inst.exit_initialization_mode()
        st = inst.get_state()
        data = inst.serialize_state(st)
        assert isinstance(data, bytes) and data
        assert inst.do_step(0.0, 0.1) == 0
        x1 = inst.get("x")
        st2 = inst.deserialize_state(data)
        inst.set_state(st2)
        assert inst.do_step(0.0, 0.1) == 0
        assert inst.get("x") == x1
        inst.free_state(st)
        inst.free_state(st2)
    finally:
        inst.free()
    # loading again uses the cache (same extraction)
    assert load_fmu(test_fmus["mass"]) is fmu


def test_default_system_short_run(tmp_path):
    """The default vehicle system runs (2 s) with its loops iterated; summary from the columns."""
    import warnings
    from heactv.system.vehicle.scenario import default_system
    from heactv.system.vehicle.summary import SUMMARY, summarize
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = default_system(estimation=False)
    assert set(s.components) == {"vehicle", "terrain", "plenum", "propeller", "electrical", "controller"}
    assert s.components["terrain"].parameters["patch1.k_p"] == 59650.0 / 2
    assert s.experiment.stop_condition == "vehicle.x >= 50"
    res = simulate(s, step=0.01, stop_time=2.0, iterate_loops=True, out=tmp_path / "v.csv")
    assert res.status == "completed" and res.steps == 200
    summ = summarize({c: res.column(c) for c in res.columns}, res.status, res.steps)
    assert list(summ) == list(SUMMARY)
    assert summ["distance_m"] > 0 and 0 < summ["final_soc"] <= 1 and summ["energy_used_Wh"] > 0
