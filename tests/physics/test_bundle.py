"""The physics plant's parts: the frozen bundle geometry, the fault schedule, the pure wire
kernel, and a plant that composes them, built with keywords only."""
import dataclasses

import numpy as np
import pytest

from smamuscle import markov
from smamuscle.physics import sma
from smamuscle.physics.bundle import BundleGeometry
from smamuscle.physics.faults import FaultSchedule
from smamuscle.physics.plant import PhysicsPlant, Rig, wire_step
from smamuscle.physics.wire import WireParams
from smamuscle.plant import run_seeds

pytestmark = pytest.mark.physics


def test_the_geometry_groups_wires_into_fascicles_and_is_read_only():
    bundle = BundleGeometry.build("spring", WireParams(), 10, physics_step_s=0.005, fascicles=3)
    assert bundle.n_tendons == 3 and bundle.model.ntendon == 3
    assert bundle.fascicle_of.tolist() == [0, 0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert bundle.fascicle_starts.tolist() == [0, 4, 7]
    tension = np.arange(20.0).reshape(2, 10)
    np.testing.assert_array_equal(bundle.tendon_tension(tension), [[6, 15, 24], [46, 45, 54]])
    lengths = np.array([[0.1, 0.2, 0.3]])
    np.testing.assert_array_equal(bundle.wire_lengths(lengths)[0], [0.1] * 4 + [0.2] * 3 + [0.3] * 3)
    with pytest.raises(ValueError, match="read-only"):
        bundle.fascicle_of[0] = 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        bundle.n_units = 3                                          # type: ignore[misc]
    # a loaded scene's bias stretches the cold wire: the strain at the reference is its cold strain
    stress = bundle.bias_tension_N / float(np.mean(WireParams().area_m2))
    assert bundle.wire.pre_strain == pytest.approx(float(sma.cold_strain_for_stress(WireParams(), stress)))
    with pytest.raises(ValueError, match="fascicles must be an integer from 0"):
        BundleGeometry.build("spring", WireParams(), 10, physics_step_s=0.005, fascicles=11)


def test_the_fault_schedule_is_validated_and_says_when():
    faults = FaultSchedule(dead_fraction=0.25, stuck_on_fraction=0.5, ambient_step_C=5.0, ambient_step_at=3)
    assert faults.n_dead(8) == 2 and faults.n_stuck(8) == 4
    assert [faults.ambient_change_K(k) for k in range(5)] == [0, 0, 0, 5.0, 0]
    assert FaultSchedule().load_change_kg(0) == 0.0
    for bad, match in (({"dead_fraction": 1.5}, "dead_fraction"), ({"broadcast_loss": 1.0}, "broadcast_loss"),
                       ({"stuck_on_fraction": -0.1}, "stuck_on_fraction"), ({"ambient_step_at": -1}, "ambient"),
                       ({"load_step_kg": float("nan")}, "load_step_kg")):
        with pytest.raises(ValueError, match=match):
            FaultSchedule(**bad)
    with pytest.raises(TypeError):
        FaultSchedule(0.1)                                          # type: ignore[misc]


def test_the_plant_is_built_with_keywords_only():
    with pytest.raises(TypeError):
        PhysicsPlant(markov.two_state(), 4)                         # type: ignore[misc]
    plant = PhysicsPlant(agent_model=markov.two_state(), n_units=4, faults=FaultSchedule(dead_fraction=0.5))
    plant.reset(run_seeds(0, range(2)))
    assert np.all(plant.tension_N[:, :2] == 0.0)


@pytest.mark.parametrize("drive", ["current", "voltage"])
def test_the_wire_kernel_is_pure_and_is_the_plant_s_step(drive):
    """The same inputs give the same outputs and are left as they were; one control period of
    the isometric plant (its wires cannot move) is n_sub kernel steps from the installed wires."""
    rig = Rig(control_period_s=0.02, physics_step_s=0.005, drive=drive)
    plant = PhysicsPlant(agent_model=markov.two_state(), n_units=3, rig=rig, n_threads=1)
    plant.reset(run_seeds(0, range(2)))
    shard = plant.shards.shards[0]
    params, state = shard.state.params, shard.state.state
    strain = plant.bundle.strain(shard.fields["ten_length"][:, :3], params)
    heater_on = np.array([[True, False, True], [False, True, True]])
    before = [a.copy() for a in (state.temperature_K, state.martensite_fraction, strain, heater_on)]
    first, second = (wire_step(params, state, heater_on, strain, rig) for _ in range(2))
    for a, b in ((first[0], second[0]), (first[2], second[2]), (first[1].temperature_K, second[1].temperature_K)):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(before, (state.temperature_K, state.martensite_fraction, strain, heater_on)):
        np.testing.assert_array_equal(a, b)
    assert np.all(first[0][~heater_on] == 0.0) and np.all(first[0][heater_on] > 0.0)

    everyone = np.ones((2, 3), bool)
    for _ in range(rig.n_sub):
        _, state, tension = wire_step(params, state, everyone, strain, rig)
    plant.advance(np.array([[1.0, 0.0], [1.0, 0.0]]))             # two-state: every unit contracts
    assert plant.agent_model.heater_mask[plant.unit_states()].all()
    np.testing.assert_array_equal(plant.sma_state.temperature_K, state.temperature_K)
    np.testing.assert_array_equal(plant.tension_N, tension)
