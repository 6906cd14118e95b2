"""Sensor faults as scenario parameters: the measurement is separate from the true output,
which the metrics use (issue 10). Seeded; bounds from the statistics named below."""
import json

import numpy as np
import pytest

from smamuscle import catalog
from smamuscle.cli import main
from smamuscle.montecarlo import montecarlo
from smamuscle.simulate import simulate


def _paper(**faults):
    return catalog.load("paper-kalman").with_parameters(**faults)


def test_no_fault_means_the_measurement_is_the_true_output():
    trace = simulate(_paper(), seed=3, runs=[0, 1])
    np.testing.assert_array_equal(trace.y, trace.y_true)


def test_a_bias_offsets_the_measurement_and_the_loop_settles_the_measurement():
    """An unknown bias b: y_measured = y_true + b exactly, and the controller, which sees only
    the measurement, holds the true output near y_ref − b."""
    trace = simulate(_paper(sensor_bias=2.0), seed=1, runs=range(20), n_steps=60)
    np.testing.assert_allclose(trace.y - trace.y_true, 2.0, atol=1e-12)
    late = trace.y_true[30:].mean()
    assert abs(late - (30.0 - 2.0)) < 0.5, late


def test_a_drift_grows_by_one_step_each_control_period():
    trace = simulate(_paper(sensor_drift_per_step=0.05), seed=2, runs=[0], n_steps=40)
    np.testing.assert_allclose((trace.y - trace.y_true)[:, 0], 0.05 * np.arange(40), atol=1e-12)


def test_latency_delays_the_measurement_by_whole_periods():
    trace = simulate(_paper(latency_periods=2), seed=4, runs=[0], n_steps=30)
    np.testing.assert_array_equal(trace.y[2:, 0], trace.y_true[:-2, 0])


def test_dropout_arrives_as_nan_at_its_rate_and_the_filter_predicts_through_it():
    p, runs, steps = 0.1, 200, 60
    trace = simulate(_paper(dropout=p), seed=5, runs=range(runs), n_steps=steps)
    n = runs * steps
    dropped = np.isnan(trace.y).sum()
    assert abs(dropped - p * n) < 4 * np.sqrt(n * p * (1 - p)), dropped     # binomial, 4σ
    assert np.all(np.isfinite(trace.estimates)) and np.all(np.isfinite(trace.y_true))


def test_the_run_json_carries_the_true_and_the_measured_output(tmp_path):
    path = tmp_path / "run.json"
    assert main(["run", "paper-kalman", "--set", "sensor_bias=1.5", "--set", "dropout=0.2", "--json",
                 str(path)]) == 0
    data = json.loads(path.read_text())
    y, measured = np.array(data["y"], dtype=float), np.array(data["y_measured"], dtype=float)
    kept = np.isfinite(measured)
    assert (~kept).any() and None in data["y_measured"]                     # NaN is written as null
    np.testing.assert_allclose(measured[kept] - y[kept], 1.5, atol=1e-12)


@pytest.mark.parametrize("name, value", [("dropout", 1.0), ("dropout", -0.1)])
def test_bad_fault_values_are_refused(name, value, capsys):
    assert main(["run", "paper-kalman", "--set", f"{name}={value}"]) == 2
    assert name in capsys.readouterr().err


# --- unit faults -------------------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["per-agent", "aggregate"])
def test_dead_units_run_their_fsm_but_give_no_output(mode):
    every = simulate(_paper(dead_fraction=1.0, plant_mode=mode), seed=0, runs=[0, 1], n_steps=20)
    assert np.all(every.y_true == 0.0) and np.all(every.y == 0.0)
    assert np.any(every.counts[1:, :, 0] < 50)                 # the FSMs still answer the broadcast
    some = simulate(_paper(dead_fraction=0.2, plant_mode=mode), seed=0, runs=range(50), n_steps=40)
    assert some.y_true.max() <= 40 * 1.0 + 1e-12                # only 40 working units can pull


@pytest.mark.parametrize("mode", ["per-agent", "aggregate"])
def test_a_missed_broadcast_keeps_the_unit_in_its_state(mode):
    """All relaxed, broadcast p_RC = 1: a unit moves to C1 unless it misses (probability q),
    so the count left in R after one period is Binomial(N·runs, q)."""
    from smamuscle import markov
    from smamuscle.plant import MarkovPlant, run_seeds
    q, runs = 0.2, 400
    plant = MarkovPlant(markov.refractory(), 50, mode, broadcast_loss=q)
    plant.reset(run_seeds(0, range(runs)))
    plant.advance(np.tile([1.0, 0.0], (runs, 1)))
    stayed, n = plant.counts()[:, 0].sum(), 50 * runs
    assert abs(stayed - q * n) < 4 * np.sqrt(n * q * (1 - q)), stayed


def test_a_known_broadcast_loss_is_folded_into_the_policy():
    from smamuscle import control, markov
    model, counts = markov.refractory(), np.array([[50.0, 0, 0, 0, 0, 0]])
    plain = control.LookAhead(model, "K-step").choose(counts, np.array([30.0]))
    lossy = control.LookAhead(model, "K-step", broadcast_loss=0.25).choose(counts, np.array([30.0]))
    np.testing.assert_allclose(lossy[0, 0], plain[0, 0] / 0.75)                # p_RC reaches 75 % as far


@pytest.mark.physics
def test_physics_dead_wires_carry_no_force():
    from smamuscle import markov
    from smamuscle.physics.faults import FaultSchedule
    from smamuscle.physics.plant import PhysicsPlant, Rig
    from smamuscle.plant import run_seeds
    plant = PhysicsPlant(agent_model=markov.two_state(), n_units=4, rig=Rig(control_period_s=0.2),
                         faults=FaultSchedule(dead_fraction=0.5))
    plant.reset(run_seeds(0, range(2)))
    for _ in range(5):
        plant.advance(np.tile([1.0, 0.0], (2, 1)))
    tension = plant.tension_N
    assert np.all(tension[:, :2] == 0.0) and np.all(tension[:, 2:] > 0.5)
    np.testing.assert_allclose(plant.true_output(), tension.sum(axis=1), rtol=1e-9)
    assert np.all(plant.sma_state.temperature_K[:, :2] > 330.0)               # their heaters still run


def test_latency_compensation_predicts_the_delayed_estimate_forward():
    """With a known latency the estimate is the lagged filter's, moved on by the expected
    transitions of the broadcasts since; told nothing, the loop misses the goal."""
    from smamuscle import estimate
    setup = _paper(latency_periods=2).setup()
    assert isinstance(setup.estimator, estimate.LatencyCompensated) and setup.estimator.latency == 2
    assert not isinstance(_paper(latency_periods=2, controller_knows_faults=False).setup().estimator,
                          estimate.LatencyCompensated)
    blind = montecarlo(_paper(latency_periods=1, controller_knows_faults=False), 500, seed=0).settling_statistics
    told = montecarlo(_paper(latency_periods=1), 500, seed=0).settling_statistics
    assert told["median"] < blind["median"] / 3 and told["unsettled"] < blind["unsettled"] + 1


def test_nis_is_about_one_for_a_right_model_and_grows_under_an_unknown_fault(tmp_path):
    """With sensor noise the force row's NIS is χ²(1) for a consistent filter: mean 1 (an
    iid mean of 11,800 samples has SD 0.013; 0.1 allows the filter's approximate Q). An
    unknown dead fraction breaks the model, and the NIS shows it."""
    right = simulate(_paper(sensor_noise_sd=0.5), seed=0, runs=range(200), n_steps=60)
    wrong = simulate(_paper(sensor_noise_sd=0.5, dead_fraction=0.3), seed=0, runs=range(200), n_steps=60)
    assert abs(np.nanmean(right.nis[1:]) - 1.0) < 0.1, np.nanmean(right.nis[1:])
    assert np.nanmean(wrong.nis[1:]) > 1.1 * np.nanmean(right.nis[1:])      # 1.20 against 0.97
    path = tmp_path / "run.json"
    assert main(["run", "paper-kalman", "--set", "sensor_noise_sd=0.5", "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert len(data["nis"]) == len(data["y"]) and 0.2 < data["nis_mean"] < 5


@pytest.mark.physics
def test_physics_stuck_heaters_heat_whatever_the_broadcast_and_the_controller_copes():
    from smamuscle import markov
    from smamuscle.physics.faults import FaultSchedule
    from smamuscle.physics.plant import PhysicsPlant, Rig
    from smamuscle.plant import run_seeds
    plant = PhysicsPlant(agent_model=markov.two_state(), n_units=4, rig=Rig(control_period_s=0.2),
                         faults=FaultSchedule(stuck_on_fraction=0.5))
    plant.reset(run_seeds(0, range(2)))
    for _ in range(10):
        plant.advance(np.zeros((2, 2)))                          # nobody is told to contract
    T = plant.sma_state.temperature_K - 273.15
    assert np.all(np.abs(T[:, 2:] - 90.0) < 0.5) and np.all(T[:, :2] < 25.0)


@pytest.mark.physics
def test_physics_ambient_step_changes_cooling_without_a_jump_in_force():
    """+20 K of air at step 5: the cold wires warm towards 40 °C over τ = 0.5 s. Their force
    falls by their thermal expansion, E_M α_M ΔT A each, gradually (no jump at the step:
    the installation temperature stays the strain's reference)."""
    from smamuscle import markov
    from smamuscle.physics.faults import FaultSchedule
    from smamuscle.physics.plant import PhysicsPlant, Rig
    from smamuscle.plant import run_seeds
    rig = Rig(control_period_s=0.2, physics_step_s=0.01)
    plant = PhysicsPlant(agent_model=markov.two_state(), n_units=4, rig=rig,
                         faults=FaultSchedule(ambient_step_C=20.0, ambient_step_at=5))
    plant.reset(run_seeds(0, range(2)))
    force = []
    for _ in range(30):
        plant.advance(np.zeros((2, 2)))
        force.append(plant.true_output())
    force = np.array(force)
    wire = rig.wire
    expansion = 4 * wire.modulus_martensite_Pa * wire.thermal_expansion_martensite_per_K * 20.0 * wire.area_m2
    np.testing.assert_allclose(force[4] - force[-1], expansion, rtol=0.05)
    assert np.all(force[5] - force[4] > -0.5 * expansion)         # a third of it in the first 0.2 s
    T = plant.sma_state.temperature_K - 273.15
    assert np.all(np.abs(T - 40.0) < 0.5)                         # 5 s later: the new ambient


@pytest.mark.physics
def test_isotonic_load_step_adds_weight_and_the_lift_drops():
    """+1 kg on the 3 kg hanging load at step 3, all wires held: the load cell reads the new
    weight at rest, (3 + 1) kg · g, and the lift sags by the wires' extra stretch."""
    from smamuscle import markov
    from smamuscle.physics.faults import FaultSchedule
    from smamuscle.physics.plant import PhysicsPlant, Rig
    from smamuscle.plant import run_seeds
    rig = Rig("isotonic", "force", control_period_s=0.6, physics_step_s=0.003, hold_temperature_C=90.0)
    plant = PhysicsPlant(agent_model=markov.two_state(), n_units=50, rig=rig,
                         faults=FaultSchedule(load_step_kg=1.0, load_step_at=3))
    plant.reset(run_seeds(0, range(2)))
    for _ in range(8):
        plant.advance(np.tile([1.0, 0.0], (2, 1)))
    np.testing.assert_allclose(plant.true_output(), 4.0 * 9.81, rtol=2e-3)
    with pytest.raises(ValueError, match="needs the isotonic rig"):
        PhysicsPlant(agent_model=markov.two_state(), n_units=4, rig=Rig(), faults=FaultSchedule(load_step_kg=1.0))


def test_a_non_finite_true_output_stops_the_run_naming_step_and_run():
    """NaN in the measurement is a dropped sample; NaN from the plant itself is a failure."""
    from dataclasses import replace

    from smamuscle.plant import MarkovPlant

    class BrokenPlant(MarkovPlant):
        def true_output(self):
            y = super().true_output()
            return np.where(self._run.step >= 3, np.nan, y)

    scenario = _paper()
    broken = replace(scenario, build=lambda p: replace(scenario.build(p), plant=BrokenPlant(
        scenario.build(p).plant.agent_model, p.n_units)))
    with pytest.raises(RuntimeError, match="not finite at step 3 in run position 0"):
        simulate(broken, seed=0, runs=[0], n_steps=10)


def test_the_montecarlo_json_summarises_the_nis(tmp_path):
    path = tmp_path / "mc.json"
    assert main(["montecarlo", "paper-kalman", "--runs", "300", "--set", "sensor_noise_sd=0.5",
                 "--json", str(path)]) == 0
    nis = json.loads(path.read_text())["nis"]
    assert set(nis) == {"mean", "median", "p90"} and 0.5 < nis["mean"] < 2.0
    assert montecarlo(catalog.load("paper-two-state"), 20, seed=0).nis_statistics is None   # no Kalman filter


def test_the_dead_fraction_estimate_is_reported_in_the_json_and_the_recording(tmp_path):
    from tests.rrd import read, scalars
    path, rrd = tmp_path / "run.json", tmp_path / "run.rrd"
    assert main(["run", "paper-kalman", "--set", "dead_fraction=0.2", "--set", "estimate_dead_fraction=true",
                 "--json", str(path), "--rrd", str(rrd)]) == 0
    data = json.loads(path.read_text())
    assert 0.0 < data["dead_fraction_estimate"] < 0.4
    assert data["metadata"]["model_states"][-1] == "R2_dead"
    recorded = scalars(read(rrd), "/filter/dead_fraction")[:, 0]
    assert recorded.shape == (len(data["y"]),) and recorded[-1] == pytest.approx(data["dead_fraction_estimate"])
    assert main(["run", "paper-kalman", "--json", str(path)]) == 0
    assert json.loads(path.read_text())["dead_fraction_estimate"] is None


def test_dead_twins_move_like_their_working_states_and_give_no_output():
    from smamuscle import markov
    model = markov.refractory()
    twins = markov.with_dead_units(model)
    u = np.array([0.3, 0.6])
    A, A2 = model.transition_matrix(u), twins.transition_matrix(u)
    np.testing.assert_array_equal(A2, np.block([[A, np.zeros_like(A)], [np.zeros_like(A), A]]))
    assert twins.K == model.K and not np.any(twins.force_row[6:])
    assert markov.dead_mask(twins).tolist() == [False] * 6 + [True] * 6
    assert not markov.dead_mask(model).any()
