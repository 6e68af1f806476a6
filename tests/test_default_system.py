"""The default system with sensors and estimator: data consistency, no algebraic loop, a short run."""
from __future__ import annotations

import numpy as np
import pytest

from heactv.components.estimator import EstimatorParams
from heactv.components.sensors import SensorParams
from heactv.system.default_system import (ESTIMATED_CONTROLLER_CONNECTIONS, SCENARIO, default_system,
                                          estimation_parameters, estimator_errors, run_default)
from heactv.system.master import find_algebraic_loops


@pytest.fixture(scope="module")
def system():
    return default_system(estimation=True)


def test_components_and_connections(system):
    assert {"sensors", "estimator"} <= set(system.components)
    conns = {(str(c.source) if hasattr(c, "source") else None) for c in system.connections}
    text = "\n".join(str(c) for c in system.connections)
    for a, b in ESTIMATED_CONTROLLER_CONNECTIONS:
        assert a in text and b in text, (a, b)
    assert "vehicle.v -> controller.v" not in text.replace("estimator.v_hat", "")
    plain = default_system(estimation=False)
    assert "sensors" not in plain.components and "estimator" not in plain.components
    assert conns is not None


def test_parameters_from_one_place():
    p = estimation_parameters(SCENARIO)
    s, e = SensorParams(**p["sensors"]), EstimatorParams(**p["estimator"])
    assert (e.sigma_v, e.sigma_omega, e.sigma_z, e.sigma_a) == (s.v_sigma, s.omega_sprocket_sigma,
                                                                s.z_sigma, s.a_x_sigma)
    assert (e.rate_v, e.rate_omega, e.rate_z) == (s.v_rate, s.omega_sprocket_rate, s.z_rate)
    assert e.q_bias == s.a_x_bias_q and e.t0 == s.t0
    assert e.input_delay == 0.0  # Gauss-Seidel, the default: a sample reaches the estimator in its step
    ej = EstimatorParams(**estimation_parameters(SCENARIO, algorithm="jacobi")["estimator"])
    assert ej.input_delay == SCENARIO["step_s"]  # Jacobi: one communication step later


def test_no_algebraic_loop(system):
    assert find_algebraic_loops(system) == []


def test_short_run_tracks_speed():
    res, summary = run_default(estimation=True, stop_time=3.0)
    assert res.status == "completed"
    t = res.column("time")
    cols = {c: np.asarray(res.column(c)) for c in ("vehicle.v", "estimator.v_hat", "estimator.v_std",
                                                    "estimator.slip_hat", "estimator.z_hat", "vehicle.z")}
    for k, v in cols.items():
        assert np.all(np.isfinite(v)), k
    sel = t >= 1.0
    err = cols["estimator.v_hat"][sel] - cols["vehicle.v"][sel]
    # within 4 sigma at every instant after the first second (the estimate lags ~20 ms behind)
    assert np.max(np.abs(err) / cols["estimator.v_std"][sel]) < 4.0, np.max(np.abs(err) / cols["estimator.v_std"][sel])
    assert summary["estimator_slip_rmse_pp"] is not None and summary["estimator_sinkage_rmse_mm"] is not None
    # the summary's RMSE is the RMS of the recorded differences for t >= 1 s
    e = estimator_errors({"time": t, "estimator.z_hat": cols["estimator.z_hat"], "vehicle.z": cols["vehicle.z"]})
    np.testing.assert_allclose(e["estimator_sinkage_rmse_mm"],
                               1000 * np.sqrt(np.mean((cols["estimator.z_hat"][sel] - cols["vehicle.z"][sel]) ** 2)),
                               rtol=1e-12)
    assert e["estimator_sinkage_rmse_mm"] == summary["estimator_sinkage_rmse_mm"]


def test_build_runs_in_a_child_process_and_reports_its_failure(tmp_path):
    """Stale FMUs are built by a child process; a failing build is one FMUFileError that
    names the FMUs, the folder and the child's error."""
    from heactv.system.default_system import build_in_subprocess, ensure_fmus
    from heactv.system.errors import FMUFileError
    paths = ensure_fmus(["propeller"], tmp_path)
    assert paths["propeller"].is_file() and paths["propeller"].parent == tmp_path
    with pytest.raises(FMUFileError, match=r"building the FMUs no_such_shim into .* failed \(exit 1\): .*"):
        build_in_subprocess(["no_such_shim"], tmp_path)


def test_estimator_timing_follows_the_algorithm(system):
    """heactv run / run_default / sweeps give the estimator the input_delay of the algorithm
    they run; a value the user set is kept."""
    from heactv.system.default_system import align_estimator_timing
    s = system.copy()
    assert s.components["estimator"].parameters["input_delay"] == 0.0
    align_estimator_timing(s, "jacobi", 0.005)
    assert s.components["estimator"].parameters["input_delay"] == 0.005
    align_estimator_timing(s, "gauss-seidel")
    assert s.components["estimator"].parameters["input_delay"] == 0.0
    s.set("estimator.input_delay", 0.02)  # the user's value
    align_estimator_timing(s, "jacobi")
    assert s.components["estimator"].parameters["input_delay"] == 0.02
    # the flow balance's fan_cmd_lag the same way: 1 under Gauss-Seidel, 2 under Jacobi, the user's kept
    est = s.components["estimator"].parameters
    assert est["sinkage_model"] == 3 and est["fan_cmd_lag"] == 2
    align_estimator_timing(s, "gauss-seidel")
    assert est["fan_cmd_lag"] == 1
    s.set("estimator.fan_cmd_lag", 2)
    align_estimator_timing(s, "gauss-seidel")
    assert est["fan_cmd_lag"] == 2
    plain = default_system(estimation=False)
    align_estimator_timing(plain, "jacobi")  # no estimator: nothing to do
    assert "estimator" not in plain.components
