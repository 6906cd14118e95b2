"""Energy and wear of every physics run (issue 19): Joule energy, heater-on fraction,
actuation cycles and peak stress, metered at every physics step; against hand-derived
values, alone or in a batch, on any number of threads, and in the run, Monte Carlo and
recording outputs."""
import json

import numpy as np
import pytest

from smamuscle import catalog, markov
from smamuscle.cli import main
from smamuscle.montecarlo import run_batch
from smamuscle.physics import shards, sma
from smamuscle.physics.faults import FaultSchedule
from smamuscle.physics.plant import ULTIMATE_STRESS_PA, PhysicsPlant, Rig, _Meter, _Wear, _Wires
from smamuscle.physics.wire import ZERO_CELSIUS_K, Variability, WireParams
from smamuscle.plant import WEAR, MarkovPlant, MeteredPlant, run_seeds
from smamuscle.simulate import simulate
from smamuscle.viz import recorder as record
from smamuscle.viz import streams
from tests.rrd import read, scalars

pytestmark = pytest.mark.physics

EXACT = Variability(0.0, 0.0, 0.0)


def _plant(model=None, n_units=4, stuck_on_fraction=0.0, **rig):
    settings = {"control_period_s": 0.2, "physics_step_s": 0.002, "variability": EXACT, **rig}
    return PhysicsPlant(agent_model=model or markov.refractory(), n_units=n_units, rig=Rig(**settings), n_threads=1,
                        faults=FaultSchedule(stuck_on_fraction=stuck_on_fraction))


def _drive(plant, broadcasts, runs=(0,)):
    plant.reset(run_seeds(0, runs))
    for u in broadcasts:
        plant.advance(np.tile(u, (len(runs), 1)))
    return plant.wear()


def test_only_the_physics_plant_meters_its_wear():
    assert isinstance(_plant(), MeteredPlant)
    assert not isinstance(MarkovPlant(markov.refractory(), 10), MeteredPlant)


def test_a_wire_held_at_a_known_current_takes_i_squared_r_t():
    """Stuck heaters, a hold temperature never reached (so the driver gives its whole
    current), resistivity independent of the phase: E = N I² ρ L / A · t exactly."""
    wire = WireParams()
    wire = wire.replace(resistivity_martensite_ohm_m=wire.resistivity_austenite_ohm_m)
    current, periods, n = 0.1, 5, 4
    plant = _plant(n_units=n, stuck_on_fraction=1.0, wire=wire, heater_current_A=current, hold_temperature_C=500.0)
    wear = _drive(plant, np.zeros((periods, 2)))
    seconds = periods * plant.control_period_s
    expected = n * current ** 2 * wire.resistivity_austenite_ohm_m * wire.length_m / wire.area_m2 * seconds
    np.testing.assert_allclose(wear["joule_energy_J"], [expected], rtol=1e-12)
    assert wear["heater_on_fraction"][0] == 1.0
    assert wear["actuation_cycles_mean"][0] == wear["actuation_cycles_max"][0] == 1.0   # one heating, never off
    np.testing.assert_allclose(plant.unit_signals()["power_W"], expected / seconds / n, rtol=1e-12)


def test_a_bundle_never_recruited_takes_no_energy_and_keeps_its_installed_stress():
    plant = _plant()
    wear = _drive(plant, np.zeros((4, 2)))
    installed = plant.tension_N / plant.bundle.wire.area_m2 * 1e-6                 # relaxed: never moved
    assert wear["joule_energy_J"][0] == wear["heater_on_fraction"][0] == 0.0
    assert wear["actuation_cycles_max"][0] == 0.0
    np.testing.assert_allclose(wear["peak_stress_MPa"], installed.max(), rtol=1e-12)
    assert np.all(plant.unit_signals()["power_W"] == 0.0)


def test_cycles_count_the_off_to_on_switches_of_a_hand_made_command():
    """Two-state units with probabilities 0 and 1 obey the command exactly: heated,
    heated, cooled, heated, cooled, cooled, heated is 3 heatings in 4 of 7 periods."""
    on, off = (1.0, 0.0), (0.0, 1.0)
    command = [on, on, off, on, off, off, on]
    wear = _drive(_plant(markov.two_state()), command)
    assert wear["actuation_cycles_mean"][0] == wear["actuation_cycles_max"][0] == 3.0
    assert wear["heater_on_fraction"][0] == 4 / 7
    assert wear["joule_energy_J"][0] > 0


def test_the_meter_counts_every_step_of_a_period():
    """Within a period the current may stop and restart (the driver cuts it above the
    hold temperature): each restart is a cycle. A period with no heater on ends every
    wire's heating; the peak tension is per step."""
    wire, shape = WireParams(), (1, 3)
    wear = _Wear.start(np.zeros(shape))
    resistance = sma.joule_power_W(wire, sma.initial_state(wire, ()), 1.0)         # cold martensite

    def period(max_current, currents, tensions=None):                   # from the last period's wear
        meter = _Meter(_Wires(wire, sma.initial_state(wire, shape), np.zeros(shape), wear),
                       np.array([max_current]) > 0)
        for current, tension in zip(currents, np.zeros((6, 3)) if tensions is None else tensions):
            meter.heat(np.array([current]), np.ones(shape))
            meter.load(np.array([tension]))
        return meter.total(0.01)

    on = [0.1, 0.1, 0.0]
    currents = np.array([[0.0, 0.1, 0.1, 0.0, 0.1, 0.0],      # on at steps 1-2 and 4: two cycles
                         [0.1] * 6,                           # on throughout: one
                         [0.0] * 6]).T                        # never heated
    wear = period(on, currents, np.array([[k, 5 - k, 0.0] for k in range(6)]))
    assert wear.cycles.tolist() == [[2, 1, 0]] and wear.on_steps.tolist() == [[3, 6, 0]]
    assert wear.heater_on.tolist() == [[False, True, False]] and wear.peak_tension_N.tolist() == [[5, 5, 0]]
    np.testing.assert_allclose(wear.energy_J, np.array([[3, 6, 0]]) * resistance * 0.01 * 0.1 ** 2, rtol=1e-12)
    wear = period(on, np.tile(on, (6, 1)))                     # unit 0 heats anew, unit 1 goes on
    assert wear.cycles.tolist() == [[3, 1, 0]] and wear.on_steps.tolist() == [[9, 12, 0]]
    wear = period([0.0] * 3, np.zeros((6, 3)))                 # all off ...
    wear = period(on, np.tile(on, (6, 1)))                     # ... then both heat anew
    assert wear.cycles.tolist() == [[4, 2, 0]] and wear.heater_on.tolist() == [[True, True, False]]


def test_peak_stress_reaches_the_hot_isometric_stress_and_stays_below_the_guard():
    plant = _plant(n_units=3, stuck_on_fraction=1.0)
    wear = _drive(plant, np.zeros((15, 2)))                        # 3 s heated: austenite, held at 90 °C
    wire = plant.bundle.wire
    hot = sma.stress_Pa(wire, wire.pre_strain, plant.rig.hold_temperature_C + ZERO_CELSIUS_K, 0.0, 0.0) * 1e-6
    assert plant.sma_state.martensite_fraction.max() < 1e-3
    assert hot <= wear["peak_stress_MPa"][0] <= ULTIMATE_STRESS_PA * 1e-6
    assert wear["peak_stress_MPa"][0] >= plant.tension_N.max() / wire.area_m2 * 1e-6


@pytest.fixture(scope="module")
def kalman():
    return catalog.load("sma-kalman").with_parameters(n_units=20, y_ref=19.0)


@pytest.mark.parametrize("threads", [1, 2])
def test_run_k_of_a_batch_is_run_k_alone_on_any_threads_with_retirement(kalman, threads, monkeypatch):
    """Runs retire at their own settling; the energy and wear of run k are the same bits
    alone, in a batch of two shards (stepped in two threads), or on one thread."""
    monkeypatch.setattr(shards, "MIN_RUNS_PER_THREAD", shards.MIN_RUNS_THREADED)
    setup = kalman.with_parameters(n_threads=threads).setup()
    y_ref = setup.reference_values(80)
    batch = run_batch(setup, y_ref, 3, np.arange(2 * shards.MIN_RUNS_THREADED + 2))
    assert len(set(batch["steps"])) > 1                                    # they did retire apart
    for k in (4, 25):
        alone = run_batch(kalman.with_parameters(n_threads=1).setup(), y_ref, 3, np.array([k]))
        for key in WEAR:
            assert batch[key][k] == alone[key][0], key
    assert all(np.all(np.isfinite(batch[key])) for key in WEAR)


def test_run_and_montecarlo_json_have_the_energy_and_wear(tmp_path):
    run, mc = tmp_path / "run.json", tmp_path / "mc.json"
    settings = ["--set", "n_units=20", "--set", "y_ref=19"]
    assert main(["run", "sma-kalman", *settings, "--steps", "20", "--json", str(run)]) == 0
    assert main(["montecarlo", "sma-kalman", *settings, "--runs", "4", "--steps", "40", "--json", str(mc)]) == 0
    r, m = json.loads(run.read_text()), json.loads(mc.read_text())
    assert r["joule_energy_J"] > 0 and 0 < r["heater_on_fraction"] < 1 and r["peak_stress_MPa"] > 100
    assert set(r["actuation_cycles_per_unit"]) == {"mean", "max"}
    assert r["actuation_cycles_per_unit"]["mean"] <= r["actuation_cycles_per_unit"]["max"]
    for key in ("joule_energy_J", "heater_on_fraction", "peak_stress_MPa"):
        assert set(m[key]) == {"mean", "p90", "max"} and key in m["definitions"]
    assert set(m["actuation_cycles_per_unit"]) == {"mean", "max"}
    assert set(m["actuation_cycles_per_unit"]["max"]) == {"mean", "p90", "max"}
    assert main(["run", "paper-kalman", "--json", str(run)]) == 0
    assert main(["montecarlo", "paper-kalman", "--runs", "3", "--json", str(mc)]) == 0
    for report in (json.loads(run.read_text()), json.loads(mc.read_text())):
        assert [report[k] for k in ("joule_energy_J", "heater_on_fraction", "actuation_cycles_per_unit",
                                    "peak_stress_MPa")] == [None] * 4


def test_units_power_is_recorded_and_adds_up_to_the_energy(kalman, tmp_path):
    path, seen, n_steps = tmp_path / "sma.rrd", [], 5
    stream = streams.Stream("wear", path=path)
    recorder = record.Recorder(stream.rec, kalman, 0)
    trace = simulate(kalman, seed=0, n_steps=n_steps, observers=(
        recorder, lambda step: seen.append((step.plant.unit_signals()["power_W"][0], step.plant.wear()))))
    recorder.finish(trace)
    stream.close()
    power = scalars(read(str(path)), "/units/power_W")
    np.testing.assert_array_equal(power, [p for p, _ in seen])
    energy = power.sum() * kalman.parameters.control_period_s                   # periods 1 .. n_steps - 1
    np.testing.assert_allclose(energy, seen[-1][1]["joule_energy_J"][0], rtol=1e-12)
    assert power[0].max() == 0 and power[1:].max() > 0
