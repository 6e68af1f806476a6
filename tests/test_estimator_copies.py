"""The estimator's copies of plant parameters follow the plant (heactv.system.vehicle.copies):
a --set of a copied plant parameter updates the copy and says so; --estimator-mismatch keeps the
copy; a swapped plant FMU gives its own values where the names match."""
from __future__ import annotations

import subprocess
import sys

import pytest

from heactv.components.plenum import PlenumParams

from heactv.components.estimator import plant_copies
from heactv.system.vehicle.copies import estimator_copies, follow_plant
from heactv.system.vehicle.scenario import default_system

CLI = [sys.executable, "-c", "import sys; from heactv.system.cli import main; sys.exit(main(sys.argv[1:]))"]


@pytest.fixture
def system():
    return default_system()


def test_every_copy_names_a_plant_parameter_of_the_default_system(system):
    from heactv.system.engine.fmu import load_fmu
    copies = estimator_copies()
    assert len(copies) == len(plant_copies()) and copies["vehicle.W"] == "W"
    est = system.components["estimator"].parameters
    for plant, copy in copies.items():
        comp, var = plant.split(".", 1)
        assert var in load_fmu(system.components[comp].fmu).variables, plant
        plant_value = system.components[comp].parameters.get(var, float(
            load_fmu(system.components[comp].fmu).variables[var].start))
        assert est[copy] == pytest.approx(plant_value, rel=1e-15), (plant, copy)   # the default system agrees


def test_a_set_on_the_plant_moves_the_copy(system):
    system.set("vehicle.W", 2450.0)
    system.set("plenum.Q_max", 0.5)
    system.set("estimator.plenum_dp_max", 4000.0)   # the user's own value of a copy
    system.set("plenum.dp_max", 5000.0)
    notes = follow_plant(system, ["vehicle.W", "plenum.Q_max", "plenum.dp_max", "estimator.plenum_dp_max"])
    est = system.components["estimator"].parameters
    assert (est["W"], est["plenum_Q_max"], est["plenum_dp_max"]) == (2450.0, 0.5, 4000.0)
    assert notes == ["estimator.W = 2450.0 (was 3433.5), following --set vehicle.W",
                     f"estimator.plenum_Q_max = 0.5 (was {PlenumParams().Q_max!r}), following --set plenum.Q_max"]


def test_a_replaced_fmu_gives_its_values(system):
    system.components["plenum"].parameters.pop("Q_max", None)
    system.components["estimator"].parameters["plenum_Q_max"] = 0.123   # stale
    notes = follow_plant(system, replaced=["plenum"])
    assert system.components["estimator"].parameters["plenum_Q_max"] == PlenumParams().Q_max  # the FMU's start value
    assert any("plenum_Q_max" in n and "the FMU that replaces plenum" in n for n in notes)


def test_cli_notes_and_the_mismatch_option(tmp_path):
    args = ["run", "--stop-time", "0.02", "--quiet", "--set", "vehicle.W=2450"]
    follow = subprocess.run([*CLI, *args, "--out", str(tmp_path / "a.csv")], capture_output=True, text=True)
    assert follow.returncode == 0, follow.stderr
    assert "heactv: note: estimator.W = 2450.0 (was 3433.5), following --set vehicle.W" in follow.stderr
    keep = subprocess.run([*CLI, *args, "--estimator-mismatch", "--out", str(tmp_path / "b.csv")],
                          capture_output=True, text=True)
    assert keep.returncode == 0, keep.stderr
    assert "estimator.W" not in keep.stderr
