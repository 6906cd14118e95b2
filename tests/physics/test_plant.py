"""The SMA physics plant closed in the one loop: contracts, seeds, calibration, policies."""
import dataclasses
import functools
import os

import numpy as np
import pytest

from smamuscle import catalog, markov
from smamuscle.montecarlo import montecarlo
from smamuscle.physics import calibrate, shards
from smamuscle.physics.plant import PhysicsPlant, Rig
from smamuscle.physics.rigs import rig, rig_parameters
from smamuscle.physics.wire import Variability
from smamuscle.plant import PhysicalPlant, Sensor, run_seeds

pytestmark = pytest.mark.physics


def _plant(sensor=None, n_threads=2, **rig_settings):
    rig_ = Rig(**{"control_period_s": 0.1, **rig_settings})
    return PhysicsPlant(agent_model=markov.refractory(), n_units=8, rig=rig_, sensor=sensor or Sensor(),
                        n_threads=n_threads)


def test_control_period_must_be_a_multiple_of_the_physics_step():
    with pytest.raises(ValueError, match="integer multiple"):
        _plant(control_period_s=0.1005)


def test_the_plant_is_frozen_configuration_and_a_physical_plant():
    plant = _plant()
    with pytest.raises(AttributeError):
        plant.n_units = 9
    assert plant.n_sub == 10 and plant.control_period_s == 0.1 and plant.output_unit == "N"   # 10 ms default
    assert isinstance(plant, PhysicalPlant)


def _drive(plant, seeds, periods=6):
    plant.reset(seeds)
    rng = np.random.default_rng(0)
    ys = []
    for _ in range(periods):
        plant.advance(np.tile(rng.uniform(size=2), (len(seeds), 1)))
        ys.append(plant.measure())
    return np.array(ys)


def test_same_seed_bit_identical_and_run_k_independent_of_batch():
    a = _drive(_plant(), run_seeds(5, range(3)))
    b = _drive(_plant(), run_seeds(5, range(3)))
    np.testing.assert_array_equal(a, b)
    alone = _drive(_plant(), run_seeds(5, [2]))
    np.testing.assert_array_equal(alone[:, 0], a[:, 2])


@pytest.mark.parametrize("min_runs_per_thread", [1, None])
def test_results_do_not_depend_on_the_number_of_threads_or_on_retirement(monkeypatch, min_runs_per_thread):
    """Shards step in parallel threads; a run's trace is the same on 1, 2 or 3 of them,
    and after other runs retire (with 1 run per thread allowed, 5 runs make 2-3 shards;
    by default they make one)."""
    if min_runs_per_thread:
        monkeypatch.setattr(shards, "MIN_RUNS_PER_THREAD", min_runs_per_thread)
        monkeypatch.setattr(shards, "MIN_RUNS_THREADED", min_runs_per_thread)
    seeds = run_seeds(4, range(5))
    ys = [_drive(_plant(n_threads=n), seeds) for n in (1, 2, 3)]
    assert all(np.array_equal(ys[0], y) for y in ys[1:])
    plant = _plant(n_threads=2)
    plant.reset(seeds)
    rng = np.random.default_rng(0)
    for period in range(6):
        plant.advance(np.tile(rng.uniform(size=2), (plant.measure().size, 1)))
        if period == 2:
            plant.keep(np.array([0, 3, 4]))                  # runs 1, 2 retire from the first shard
        np.testing.assert_array_equal(plant.measure(), ys[0][period, [0, 3, 4] if period >= 2 else slice(None)])
    assert plant.unit_signals()["tension_N"].shape == (3, 8)
    assert len(plant.shards.shards) == (2 if min_runs_per_thread else 1)
    for bad in (np.array([2, 0]), np.array([-1]), np.array([5])):
        with pytest.raises(ValueError, match="increasing positions"):
            plant.keep(bad)
    plant.keep(np.array([], dtype=int))                      # every run retired
    assert plant.measure().shape == (0,) and plant.unit_signals()["tension_N"].shape == (0, 8)


def test_load_cell_reads_the_sum_of_wire_tensions():
    plant = _plant(variability=Variability.none())
    plant.reset(run_seeds(1, range(2)))
    for _ in range(5):
        plant.advance(np.array([[0.5, 0.0], [0.3, 0.0]]))
        np.testing.assert_allclose(plant.measure(), plant.unit_signals()["tension_N"].sum(axis=1), rtol=1e-9)


def test_sensor_noise_and_latency():
    quiet = _drive(_plant(), run_seeds(2, range(2)))
    late = _drive(_plant(Sensor(latency_periods=1)), run_seeds(2, range(2)))
    np.testing.assert_array_equal(late[1:], quiet[:-1])
    noisy = _drive(_plant(Sensor(noise_sd=0.05)), run_seeds(2, range(2)), periods=6)
    residual = (noisy - quiet).ravel()
    assert 0 < np.abs(residual).max() < 6 * 0.05


def _default_calibration(scene="isometric"):
    return calibrate.cached_calibration(rig(scene, rig_parameters(scene)))


@pytest.mark.slow
def test_default_calibration_has_the_papers_structure():
    cal = _default_calibration()
    assert (cal.delay_states_heating, cal.delay_states_cooling, cal.K) == (2, 2, 3)
    row = cal.force_row
    assert row[3] == 1.0 and row[0] < 0.15           # contracted = 1 unit, relaxed near zero
    assert row[0] < row[1] < row[2] < row[3]          # heating rises through C1, C2
    assert row[3] > row[4] > row[5] > row[0]          # cooling falls through R1, R2
    assert 0.5 < cal.unit_force_N < 4.0               # of the order of the 1.4 N datasheet pull


@pytest.mark.slow
def test_kalman_policy_beats_two_state_on_the_physics():
    """Seeded; unsettled runs count as the horizon (which only favours the two-state policy)."""
    runs, z = 24, 3.0
    steps = {}
    for name in ("sma-kalman", "sma-two-state"):
        result = montecarlo(catalog.load(name), runs, seed=3)
        steps[name] = np.where(result.settling_steps < 0, result.horizon_steps, result.settling_steps)
    k, t = steps["sma-kalman"], steps["sma-two-state"]
    se = np.sqrt(k.var(ddof=1) / runs + t.var(ddof=1) / runs)
    assert t.mean() - k.mean() > z * se, (k, t)
    assert np.median(k) < np.median(t)


def test_step_guard_refuses_a_step_past_the_stable_limit_of_the_scene():
    bundle = PhysicsPlant(agent_model=markov.two_state(), n_units=4,
                          rig=Rig("isotonic", physics_step_s=0.006, control_period_s=0.6)).bundle
    assert 313 < bundle.fastest_mode_rad_s < 314 and abs(bundle.stable_step_s - 2 / bundle.fastest_mode_rad_s) < 1e-15
    with pytest.raises(ValueError, match=r"physics_step_s=0\.01 s is past the stable limit 6\.38 ms of scene "
                                         r"'isotonic' .*use physics_step_s below 0\.00638"):
        PhysicsPlant(agent_model=markov.two_state(), n_units=4,
                     rig=Rig("isotonic", physics_step_s=0.01, control_period_s=0.1))
    isometric = Rig("isometric", physics_step_s=0.05, control_period_s=0.1)
    assert PhysicsPlant(agent_model=markov.two_state(), n_units=4, rig=isometric).bundle.stable_step_s == np.inf


@pytest.mark.parametrize("command", [["run", "sma-isotonic-staircase"], ["calibrate", "--scene", "spring"]])
def test_the_cli_refuses_an_unstable_step_in_one_line_with_exit_code_2(command):
    import subprocess
    import sys
    done = subprocess.run([sys.executable, "-m", "smamuscle.cli", *command, "--set", "physics_step_s=0.01"],
                          capture_output=True, text=True)
    assert done.returncode == 2 and done.stdout == ""
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "physics_step_s=0.01 s is past the stable limit" in lines[0], done.stderr
    assert ("'isotonic'" if command[0] == "run" else "'spring'") in lines[0]


def test_a_divergence_past_the_guard_names_the_time_run_unit_and_quantity():
    class Unguarded(PhysicsPlant):
        @functools.cached_property
        def bundle(self):                       # a geometry whose fastest mode the guard does not see
            return dataclasses.replace(super().bundle, fastest_mode_rad_s=0.0)

    plant = Unguarded(agent_model=markov.two_state(), n_units=4,
                      rig=Rig("isotonic", physics_step_s=0.1, control_period_s=0.1))
    plant.reset(run_seeds(0, range(2)))
    with pytest.raises(RuntimeError, match=r"the physics diverged: wire tension .* N at t = [0-9.]+ s in run "
                                           r"position \d, unit \d .*physics_step_s=0\.1 s"):
        for _ in range(50):
            plant.advance(np.ones((2, 2)) * [1.0, 0.0])


@pytest.mark.slow
def test_calibrate_cli_json(tmp_path, capsys):
    import json

    from smamuscle.cli import main
    path = tmp_path / "calibration.json"
    assert main(["calibrate", "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    for key in ("delay_states_heating", "delay_states_cooling", "K", "force_row", "force_row_variance",
                "unit_force_N", "control_period_s"):
        assert key in data
    assert (data["delay_states_heating"], data["delay_states_cooling"], data["K"]) == (2, 2, 3)
    assert "paper: [0.0, 0.65, 0.9, 1.0, 0.35, 0.1]" in capsys.readouterr().out
    assert data["parameters"]["control_period_s"] == 0.4
    assert main(["calibrate", "--control-period", "0.4005"]) == 2
    assert main(["calibrate", "--set", "hold_temperature_C=500"]) == 2
    assert main(["calibrate", "--scene", "vertical"]) == 2


def test_kalman_output_variance_follows_variability_and_sensor_noise():
    cal = _default_calibration()
    kalman = catalog.load("sma-kalman").with_parameters(sensor_noise_sd=0.2).setup().estimator
    assert kalman.sensor_variance == pytest.approx(0.04)
    np.testing.assert_allclose(kalman.unit_output_variance,
                               np.array(cal.force_row_variance) * cal.unit_output ** 2)
    assert max(kalman.unit_output_variance) > 0                     # the spread is on by default


def test_n_units_sizes_plant_estimator_policy_and_the_mjcf():
    setup = catalog.load("sma-kalman").with_parameters(n_units=12, y_ref=10.0).setup()
    assert setup.plant.n_units == 12 and setup.estimator.n_total == 12
    assert setup.plant.bundle.model.nu == 12 and setup.plant.bundle.index.n_units == 12
    assert setup.reference_values(3).tolist() == [10.0] * 3


def test_calibration_is_keyed_on_what_affects_it(calibration_cache):
    base = rig_parameters("isometric")
    key = calibrate.cache_key(rig("isometric", base))
    for changed in (base.with_values(hold_temperature_C=85.0), base.with_values(diameter_cv=0.0),
                    base.with_values(ambient_temperature_C=25.0), base.with_values(control_period_s=1.0)):
        assert calibrate.cache_key(rig("isometric", changed)) != key
    assert calibrate.cache_key(rig("isometric", rig_parameters("isometric"))) == key   # equal values, same key
    sc = catalog.load("sma-kalman")
    for other in (sc.with_parameters(sensor_noise_sd=0.3), sc.with_parameters(n_threads=1),
                  sc.with_parameters(n_units=20, y_ref=20.0)):      # calibration ignores these
        assert calibrate.cache_key(rig("isometric", other.parameters)) == key


@pytest.mark.slow
def test_a_changed_rig_is_calibrated_anew_in_memory_and_on_disk(calibration_cache):
    base = rig_parameters("isometric").with_values(control_period_s=0.6)
    warm = rig("isometric", base.with_values(hold_temperature_C=80.0))
    first = calibrate.cached_calibration(rig("isometric", base))
    second = calibrate.cached_calibration(warm)
    assert first.unit_output != second.unit_output          # a cooler hold pulls less
    assert calibrate.cached_calibration(rig("isometric", base)) is first
    files = {p.name for p in calibration_cache.glob("calibration-*.json")}
    assert {f"calibration-{calibrate.cache_key(r)}.json" for r in (rig("isometric", base), warm)} <= files


def test_mujoco_warnings_leave_no_log_file_and_print_nothing(capfd):
    import mujoco

    from smamuscle.physics import plant as physics_plant
    # a plant collects MuJoCo's warnings
    PhysicsPlant(agent_model=markov.two_state(), n_units=2, rig=Rig(control_period_s=0.1))
    model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><joint name="j" type="slide"/>'
                                           '<geom size=".1"/></body></worldbody></mujoco>')
    data = mujoco.MjData(model)
    data.qpos[0] = np.nan
    mujoco.mj_step(model, data)
    assert data.warning[mujoco.mjtWarning.mjWARN_BADQPOS].number == 1
    assert not os.path.exists("MUJOCO_LOG.TXT")              # the test runs in its own temporary folder
    assert "WARNING" not in capfd.readouterr().out
    assert "QPOS" in physics_plant.MUJOCO_WARNINGS[-1]


SPRING = Rig("spring", "force", control_period_s=0.6, physics_step_s=0.005, hold_temperature_C=70.0)


def _spring_force(fascicles: int, commands) -> np.ndarray:
    plant = PhysicsPlant(agent_model=markov.two_state(), n_units=20, rig=SPRING, fascicles=fascicles)
    plant.reset(run_seeds(0, range(3)))
    forces = []
    for command in commands:
        plant.advance(np.tile(command, (3, 1)))
        forces.append(plant.true_output())
    return np.array(forces)


def test_fascicles_pull_like_one_tendon_per_wire():
    """20 wires on the bias spring as 4 fascicles (and as 1) against 20 tendons. Every wire keeps
    its own state and the wires are parallel, so the force is the same to 1e-4 when all move
    together (contract 6 periods, relax 6: 1e-12 while heating, the cooling transformation
    amplifies the round-off to 4e-5), and within 0.5 % of the force when a random half
    is heated every period (a wire at a hysteresis threshold can flip on a round-off of the
    summed tensions, which then changes the path: 0.08 % of the force measured)."""
    together = [(1.0, 0.0)] * 6 + [(0.0, 1.0)] * 6
    wires = _spring_force(0, together)
    for fascicles in (4, 1):
        np.testing.assert_allclose(_spring_force(fascicles, together), wires, rtol=1e-4)
    mixed = [(0.5, 0.5)] * 12
    assert np.max(np.abs(_spring_force(4, mixed) - _spring_force(0, mixed))) < 5e-3 * np.max(wires)


def test_ten_thousand_wires_need_only_a_hundred_tendons():
    sc = catalog.load("sma-kalman").with_parameters(n_units=10_000, y_ref=0.6 * 10_000 * 1.592)
    setup = sc.setup()
    assert setup.plant.bundle.model.ntendon == 100 and setup.plant.n_units == 10_000
    assert np.bincount(setup.plant.bundle.fascicle_of).tolist() == [100] * 100
    from smamuscle.simulate import simulate
    trace = simulate(sc, seed=0, runs=[0], n_steps=8, setup=setup)
    assert trace.counts.shape == (8, 1, setup.plant.agent_model.n_states)
    assert np.isclose(trace.y_true[-1, 0], 0.6 * 10_000 * 1.592, rtol=0.1)
    with pytest.raises(ValueError, match="fascicles must be"):
        PhysicsPlant(agent_model=markov.two_state(), n_units=4, rig=Rig(), fascicles=5)


def test_the_mujoco_warning_handler_is_installed_by_a_plant_not_by_the_import():
    import subprocess
    import sys
    code = ("import mujoco; import smamuscle.physics.plant as p; from smamuscle import markov\n"
            "assert mujoco.get_mju_user_warning() is None, 'installed at import'\n"
            "p.PhysicsPlant(agent_model=markov.two_state(), n_units=2, rig=p.Rig(control_period_s=0.1))\n"
            "assert mujoco.get_mju_user_warning() is not None, 'not installed by the plant'\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
