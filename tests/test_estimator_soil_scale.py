"""Estimator, sinkage_model 3 with ``cushion_soil = 2``: the soil scale of the heave balance.

The reference is the project's Terrain component (the plant's track support, the plate's soil
contact) on a soil whose k_p and m_m are lambda times the base soil's: the static equilibrium
``F_support + A_C p + F_plate_soil = W`` is solved for the sinkage with brentq, and the
estimator's balance must give lambda back there, with the plate hovering and with it bearing
on the soil.  The other checks compare the estimator's scalar forms with the plenum's and the
terrain's functions they stand for.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import brentq

from heactv.components.estimator import Estimator, EstimatorParams
from heactv.components.plenum import PlenumParams, ground_sinkage
from heactv.components.terrain import SARAWAK, Terrain, TerrainParams, hydraulic_diameter, plate_contact
from heactv.components.vehicle import VehicleParams
from heactv.components.errors import ParameterError

H0 = 0.05  # the default system's plate height
W = VehicleParams().W
A_C = PlenumParams().A_C
EST = Estimator(EstimatorParams(sinkage_model=3, cushion_soil=2, vehicle_H0=H0))
IN = {s.name: i for i, s in enumerate(Terrain.inputs)}
OUT = Terrain.index("outputs")


def _terrain(scale: float) -> Terrain:
    soil = dataclasses.replace(SARAWAK, k_p=scale * SARAWAK.k_p, m_m=scale * SARAWAK.m_m)
    return Terrain(TerrainParams(soil=soil))


def _vertical_load(terrain: Terrain, z: float, p: float, s: float) -> float:
    """What the ground and the air carry at rest: F_support + A_C p + F_plate_soil (the plant)."""
    u = terrain.default_inputs().copy()
    u[IN["z"]], u[IN["F_cushion"]], u[IN["plate_clearance"]] = z, A_C * p, H0 - z + s
    y = terrain.outputs_of(0.0, terrain.initial_state(), u)
    return float(y[OUT["F_support"]] + A_C * p + y[OUT["F_plate_soil"]])


def _equilibrium(scale: float, p: float, s: float) -> tuple[float, float]:
    """(sinkage at rest, the plate's soil load there) on the soil scaled by ``scale``."""
    terrain = _terrain(scale)
    z = brentq(lambda zz: _vertical_load(terrain, zz, p, s) - W, 1e-4, 0.5, xtol=1e-14, rtol=1e-15)
    u = terrain.default_inputs().copy()
    u[IN["z"]], u[IN["F_cushion"]], u[IN["plate_clearance"]] = z, A_C * p, H0 - z + s
    return z, float(terrain.outputs_of(0.0, terrain.initial_state(), u)[OUT["F_plate_soil"]])


@pytest.mark.parametrize("scale", [0.5, 1.0, 1.7])
def test_scale_of_a_hovering_plate(scale):
    # 1.8 kPa and 12 mm of plate compression: the plate rides above the ground the air leaves
    z, F_soil = _equilibrium(scale, 1800.0, 0.012)
    assert F_soil == 0.0
    assert EST.soil_scale(z, 1800.0, 0.012) == pytest.approx(scale, rel=1e-9)


@pytest.mark.parametrize("scale", [0.5, 0.8, 1.0])
def test_scale_of_a_plate_on_the_soil(scale):
    # 300 Pa: the plate is pressed into the soil (the start of the default run; on a stiffer soil
    # than the base it already hovers there)
    z, F_soil = _equilibrium(scale, 300.0, 0.007)
    assert F_soil > 50.0, "the plate must bear on the soil in this case"
    assert EST.soil_scale(z, 300.0, 0.007) == pytest.approx(scale, rel=1e-9)


def test_scale_is_clipped_and_one_without_it():
    assert EST.soil_scale(0.001, 0.0, 0.0) == 5.0       # far too little sinkage for the weight
    assert EST.soil_scale(0.45, 6000.0, 0.0) == 0.2     # far too much
    base = Estimator(EstimatorParams(sinkage_model=3, cushion_soil=1, vehicle_H0=H0))
    assert base.soil_scale(0.07, 1300.0, 0.009) == 1.0


def test_ground_sinkage_and_plate_load_are_the_plant_functions():
    rng = np.random.default_rng(16)
    pp = PlenumParams()
    D_hc = hydraulic_diameter(pp.B_C, pp.L_C_len)
    for _ in range(300):
        z, p, s = rng.uniform(0.03, 0.13), rng.uniform(0.0, 3500.0), rng.uniform(0.0, 0.015)
        lam = EST.soil_scale(z, p, s)
        k, m = lam * SARAWAK.k_p, lam * SARAWAK.m_m
        # z_g: plenum.ground_sinkage on the scaled soil
        assert EST.ground_under_cushion(z, p, s) == pytest.approx(ground_sinkage(p, k, m, pp), rel=1e-12, abs=1e-15)
        # the plate's load and contact: terrain.plate_contact on the scaled soil
        F, gap, _, _ = plate_contact(H0 - z + s, p, k, m, D_hc, pp.L_C_len * pp.B_C)
        assert EST.plate_load(z, p, s) == pytest.approx(A_C * p + F, rel=1e-12, abs=1e-9)
        assert EST.plate_bears(z, p, s) == (gap < 0.0 and F > 0.0)


def test_gate_parameters_validated():
    for bad in ({"flow_gate": -1.0}, {"flow_mu_min": 1.5}, {"flow_models": 2}, {"cushion_soil": 3}):
        with pytest.raises(ParameterError):
            EstimatorParams(**bad)


def _run_sequence(**over) -> np.ndarray:
    """z_hat over 3 s of seeded inputs (ultrasonic noise, a pressure ramp, the fan at 250 rad/s)."""
    est = Estimator(EstimatorParams(sinkage_model=3, cushion_soil=2, vehicle_H0=H0, **over))
    names = [s.name for s in Estimator.inputs]
    out = Estimator.index("outputs")
    rng = np.random.default_rng(5)
    x = est.initial_state()
    u = est.default_inputs().copy()
    for n in ("omega_sprocket_valid", "v_valid", "a_x_valid", "z_valid", "p_cushion_valid"):
        u[names.index(n)] = 1.0
    u[names.index("fan_speed_cmd")] = 250.0
    z_hat = []
    for k in range(300):
        t = 0.01 * k
        u[names.index("z_meas")] = 0.07 + 0.01 * rng.standard_normal()
        u[names.index("p_cushion_meas")] = 1000.0 + 150.0 * t
        x = est.update_discrete(t, x, u)
        z_hat.append(float(est.outputs_of(t, x, u)[out["z_hat"]]))
    return np.asarray(z_hat)


def test_gates_that_close_for_every_sample_agree():
    # a gate no innovation passes and a quiet-model threshold no probability reaches both keep the
    # balance out of every update (its likelihoods still re-weight the modes): the same estimates
    never_gate = _run_sequence(flow_gate=1e-300)
    never_mu = _run_sequence(flow_mu_min=1.0)
    np.testing.assert_array_equal(never_gate, never_mu)
    # and the balance, let in, changes them
    assert np.max(np.abs(_run_sequence() - never_gate)) > 1e-4
