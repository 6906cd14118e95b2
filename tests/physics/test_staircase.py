"""The isotonic and spring-loaded staircase scenarios: output option, calibration, tracking.

Tracking bounds come from the seed-0 run of each scenario over the first three levels
(numbers in the comments), with a ~1.5x margin; the full five-level staircases, runs
0-3 of seed 0, gave whole-run RMS errors of 0.39-0.52 mm (isotonic) and 2.75-2.86 N
(spring, most of it the first level: the plant starts with the spring not yet in
equilibrium, y(0) = 5.5 N, and the first ~18 heated wires only take the preload over).
"""
import numpy as np
import pytest

from smamuscle import catalog, markov, metrics
from smamuscle.physics.calibrate import CALIBRATION_UNITS, cached_calibration, calibrate
from smamuscle.physics.plant import PhysicsPlant, Rig
from smamuscle.physics.rigs import rig, rig_parameters
from smamuscle.physics.wire import WireParams
from smamuscle.plant import run_seeds
from smamuscle.simulate import simulate

pytestmark = pytest.mark.physics


def _small(scene, output, n_units=4):
    return PhysicsPlant(agent_model=markov.two_state(), n_units=n_units,
                        rig=Rig(scene, output, WireParams(), control_period_s=0.1, physics_step_s=0.005,
                                hold_temperature_C=70.0))


def test_position_output_reads_the_load_slide_in_mm_and_force_the_load_cell():
    position, force = _small("isotonic", "position"), _small("isotonic", "force")
    for plant in (position, force):
        plant.reset(run_seeds(0, range(2)))
    assert position.output_unit == "mm" and force.output_unit == "N"
    np.testing.assert_array_equal(position.measure(), 0.0)          # at the reference
    for _ in range(3):
        for plant in (position, force):
            plant.advance(np.array([[1.0, 0.0], [0.5, 0.0]]))
        slide = position.period_data("qpos")[:, position.bundle.index.load_qpos_adr]
        assert position.bundle.index.position_sensor_adr >= 0
        np.testing.assert_allclose(position.measure(), 1e3 * slide, rtol=1e-12)
        np.testing.assert_array_equal(force.measure(),
                                      force.period_data("sensordata")[:, force.bundle.index.load_cell_adr])


def test_output_option_is_validated():
    with pytest.raises(ValueError, match="output must be one of 'force', 'position'"):
        _small("spring", "lift")
    with pytest.raises(ValueError, match="needs a load slide; scene 'isometric' has none"):
        PhysicsPlant(agent_model=markov.two_state(), n_units=4, rig=Rig("isometric", "position"))


def test_the_isotonic_load_cell_is_refused_as_a_calibration_output():
    from dataclasses import replace
    load_cell = replace(rig("isotonic", rig_parameters("isotonic")), output="force")
    with pytest.raises(RuntimeError, match="hardly changes .* measure another output"):
        calibrate(load_cell, n_units=8)


@pytest.mark.parametrize("scene,delays,contracted,relaxed", [
    # the 4 % stroke plus the modulus change (75 MPa: 0.17 %) less the hot wires' thermal
    # expansion; the cold loaded wires rest at the reference (lift 0)
    ("isotonic", (1, 3, 4), (3.9, 4.3), (-0.05, 0.05)),
    # spring 27.5 N + 10 N/mm x ~2.5 mm (the spring's force lowers the hot wires' stroke)
    ("spring", (1, 2, 3), (48.0, 56.0), (26.0, 29.0)),
])
@pytest.mark.slow
def test_calibration_of_the_staircase_rigs(scene, delays, contracted, relaxed):
    the_rig = rig(scene, rig_parameters(scene))
    cal = cached_calibration(the_rig)
    assert (cal.output, cal.source, cal.control_period_s) == (the_rig.output, "output", the_rig.control_period_s)
    assert (cal.delay_states_heating, cal.delay_states_cooling, cal.K) == delays
    bundle = CALIBRATION_UNITS * cal.unit_output * np.array(cal.force_row)
    d_h = cal.delay_states_heating
    assert contracted[0] < bundle[d_h + 1] < contracted[1] and relaxed[0] < bundle[0] < relaxed[1]
    assert np.all(np.diff(bundle[:d_h + 2]) > 0)                     # heating rises through C1..C
    assert np.all(np.diff(bundle[d_h + 1:]) < 0) and bundle[-1] > bundle[0]   # cooling falls via R1..
    assert all(v >= 0 for v in cal.force_row_variance)
    model = cal.agent_model()
    assert model.K == cal.K and model.force_row[d_h + 1] == pytest.approx(cal.unit_output)


@pytest.mark.parametrize("name,rms_bound,steady_bound", [
    # seed 0, first three levels (72 steps): RMS 0.28 mm; steady (2nd half of each level)
    # errors -0.13, +0.02, +0.20 mm (whole runs 0-3: RMS 0.24-0.30 mm)
    ("sma-isotonic-staircase", 0.45, 0.35),
    # seed 0, 72 steps: RMS 0.99 N, most of it the climb to the first level; steady errors
    # -0.08, -0.03, -0.10 N (whole runs 0-3: RMS 0.93-1.21 N)
    ("sma-spring-staircase", 1.6, 0.3),
])
@pytest.mark.slow
def test_staircase_tracking_seed0(name, rms_bound, steady_bound):
    s = catalog.load(name)
    every = s.parameters.level_steps
    trace = simulate(s, seed=0, runs=[0], n_steps=3 * every)
    y, y_ref = trace.y[:, 0], trace.y_ref
    assert np.all(np.isfinite(y))
    steady = np.array([y[k * every + every // 2:(k + 1) * every].mean() for k in range(3)])
    levels = y_ref[::every]
    assert np.all(np.diff(steady) > 0.5 * np.diff(levels)), (steady, levels)   # follows the staircase up
    assert np.max(np.abs(steady - levels)) < steady_bound, steady - levels
    assert metrics.rms_error(y, y_ref) < rms_bound


def test_staircase_parameters_shape_the_reference():
    s = catalog.load("sma-isotonic-staircase")
    assert s.parameters.y_ref == 3.5 and s.parameters.y_ref_start == 0.5
    assert s.parameters.spec("y_ref_start").unit == "mm" and s.parameters.spec("staircase_levels").unit is None
    setup = s.with_parameters(y_ref=3.0, y_ref_start=1.0, staircase_levels=3, level_steps=2).setup()
    assert setup.reference_values().tolist() == [1.0, 1.0, 2.0, 2.0, 3.0, 3.0] and setup.n_steps == 6
    spring = catalog.load("sma-spring-staircase").setup()
    assert spring.reference_values()[::24].tolist() == [28.0, 32.0, 36.0, 40.0, 44.0]


@pytest.mark.parametrize("n_units", [25, 100])
def test_the_lift_model_holds_for_any_bundle_size(n_units):
    """The rig scales its load with N, so the lift does not grow with N: the calibrated
    (50-unit) row, rescaled, predicts the relaxed and contracted lift of 25 or 100 wires,
    to 0.08 mm (25 contracted wires: 0.065 mm, 1.6 %, measured)."""
    setup = catalog.load("sma-isotonic-staircase").with_parameters(n_units=n_units).setup()
    plant, row = setup.plant, np.array(setup.estimator.model.force_row)
    d_h = setup.estimator.model.state_names.index("C")
    plant.reset(run_seeds(0, range(2)))
    for command, periods, state in (([0.0, 0.0], 3, 0), ([1.0, 0.0], 12, d_h)):
        for _ in range(periods):
            plant.advance(np.tile(command, (2, 1)))
        np.testing.assert_allclose(plant.measure(), n_units * row[state], atol=0.08)   # mm


def test_staircases_must_rise_within_reach(tmp_path):
    from smamuscle.cli import main
    assert main(["run", "sma-isotonic-staircase", "--set", "y_ref_start=3.5"]) == 2
    assert main(["run", "sma-isotonic-staircase", "--set", "y_ref_start=-5"]) == 2
    assert main(["run", "sma-kalman", "--set", "y_ref=2"]) == 2          # 50 relaxed wires pull 5.3 N
    assert main(["run", "sma-kalman", "--set", "ambient_temperature_C=50", "--set", "hold_temperature_C=45"]) == 2
    assert list(tmp_path.iterdir()) == []


def test_a_rig_that_cannot_be_calibrated_exits_1_with_one_line(tmp_path):
    import subprocess
    import sys
    result = subprocess.run([sys.executable, "-m", "smamuscle.cli", "run", "sma-kalman", "--set",
                             "heater_current_A=0.0005", "--json", "out.json"], capture_output=True, text=True)
    assert result.returncode == 1 and "Traceback" not in result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert "calibration failed" in line and "heater current 0.0005 A is too low" in line
    assert list(tmp_path.iterdir()) == []
