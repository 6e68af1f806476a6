"""The default system with sensors and estimator: data consistency, no algebraic loop, a short run."""
from __future__ import annotations

import numpy as np
import pytest

from heactv.components.estimator import EstimatorParams
from heactv.components.sensors import SensorParams
from heactv.system.engine.graph import find_algebraic_loops
from heactv.system.engine.run import run
from heactv.system.vehicle.scenario import (ESTIMATED_CONTROLLER_CONNECTIONS, SCENARIO, default_system,
                                            estimation_parameters)
from heactv.system.vehicle.summary import estimator_errors, summarize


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
    # the timing right under every master (a sample one step later, as any Jacobi delivers it):
    # the exported system is run after-step by libcosim and ecos whatever its annotation says
    assert e.input_delay == SCENARIO["step_s"]
    ej = EstimatorParams(**estimation_parameters(SCENARIO, algorithm="jacobi")["estimator"])
    assert ej.input_delay == SCENARIO["step_s"]


def test_no_algebraic_loop(system):
    assert find_algebraic_loops(system) == []


def test_short_run_tracks_speed():
    system = default_system(estimation=True)
    res = run(system, system.experiment.replace(stop_time=3.0))
    summary = summarize({c: res.column(c) for c in res.columns}, res.status, res.steps)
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
    # the energy split (issue 16): the loads' energy is what the battery (net) and the recharger gave
    loads = summary["energy_tracks_Wh"] + summary["energy_fan_Wh"] + summary["energy_propeller_Wh"]
    supplied = summary["energy_used_Wh"] + summary["energy_recharger_Wh"]
    assert loads > 0.0 and summary["energy_tracks_Wh"] > 0.0
    # trapezoid of 10 ms power samples against the electrical FMU's RK4 energy states
    assert loads == pytest.approx(supplied, rel=2e-2), (loads, supplied)


def test_cushion_contact_wiring(system):
    """Issue 16: the plate's soil reaction reaches the vehicle and the plenum adds the ground's
    sinkage with the terrain's soil; in the first second the plate, pressed 36 mm into the peat at
    rest (H0 = 50 mm, z0 = 85.6 mm), carries a soil reaction and its drag."""
    text = "\n".join(str(c) for c in system.connections)
    for a, b in (("vehicle.plate_clearance", "terrain.plate_clearance"), ("vehicle.plate_clearance", "plenum.plate_gap"),
                 ("terrain.ground_k_p", "plenum.ground_k_p"), ("terrain.ground_m_m", "plenum.ground_m_m"),
                 ("terrain.F_plate_soil", "vehicle.F_plate_soil")):
        assert a in text and b in text, (a, b)
    res = run(system, system.experiment.replace(stop_time=1.0))
    F = np.asarray(res.column("terrain.F_plate_soil"))
    R = np.asarray(res.column("terrain.R_drag"))
    assert F[0] > 1000.0 and np.all(F >= 0.0)
    np.testing.assert_allclose(R, F * np.tan(np.radians(20.0)), rtol=1e-12, atol=1e-9)
    gap = np.asarray(res.column("terrain.plate_gap"))
    np.testing.assert_allclose(np.asarray(res.column("plenum.gap_to_ground")), gap, rtol=0, atol=1e-12)


def test_build_runs_in_a_child_process_and_reports_its_failure(tmp_path):
    """Stale FMUs are built by a child process; a failing build is one BuildError that
    names the FMUs, the folder and the child's error."""
    from heactv.fmus.build import BuildError, build_in_subprocess, ensure_fmus
    paths = ensure_fmus(["propeller"], tmp_path)
    assert paths["propeller"].is_file() and paths["propeller"].parent == tmp_path
    with pytest.raises(BuildError, match=r"building the FMUs no_such_shim into .* failed \(exit 1\): .*"):
        build_in_subprocess(["no_such_shim"], tmp_path)


def test_estimator_timing_follows_the_algorithm(system):
    """The default system built for an algorithm and step gives the estimator the input_delay and
    fan_cmd_lag of the rule of heactv.system.vehicle.timing (applied once, where the system is
    built): one step and 2 under every algorithm; a value the user sets afterwards is kept."""
    est = system.components["estimator"].parameters
    assert system.experiment.algorithm == "gauss-seidel"
    assert est["input_delay"] == SCENARIO["step_s"] and est["sinkage_model"] == SCENARIO["estimation"]["sinkage_model"]
    assert est["fan_cmd_lag"] == 2
    j = default_system(algorithm="jacobi", step=0.005)
    assert j.experiment.algorithm == "jacobi" and j.experiment.step == 0.005
    assert j.components["estimator"].parameters["input_delay"] == 0.005
    assert j.components["estimator"].parameters["fan_cmd_lag"] == 2
    a = default_system(algorithm="adaptive")   # exchanges Jacobi-style
    assert a.components["estimator"].parameters["input_delay"] == SCENARIO["step_s"]
    j.set("estimator.input_delay", 0.02)  # the user's value
    assert j.components["estimator"].parameters["input_delay"] == 0.02
    plain = default_system(estimation=False, algorithm="jacobi")  # no estimator: nothing to do
    assert "estimator" not in plain.components
