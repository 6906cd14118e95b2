"""A calibration that identifies no usable model exits 1 in one line naming the likely
cause (issue 18), and the shipped rigs pass the same checks with a margin."""
import pytest

from smamuscle.cli import main
from smamuscle.errors import CalibrationError
from smamuscle.physics import calibrate
from smamuscle.physics.rigs import rig, rig_parameters

pytestmark = pytest.mark.physics


def _one_line_failure(capsys, argv) -> str:
    assert main(argv) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and captured.out == "", captured
    return lines[0]


@pytest.mark.hostile("calibrations that find nothing")
@pytest.mark.parametrize("settings, cause", [
    # the defect: this exited 0 with a force row of about 1.00 in every state
    (["heater_current_A=0.05"], "heater current 0.05 A is too low for the 90 °C hold"),
    (["hold_temperature_C=55"], "hold temperature 55 °C is below their A_f"),
    (["control_period_s=0.05"], "control period 0.05 s is too short to cool them"),
    (["control_period_s=0.02"], "control period 0.02 s is too short to heat them"),
    (["ambient_temperature_C=45"], "ambient 45 °C is too warm for them to turn back"),
])
def test_a_calibration_whose_wires_do_not_transform_exits_1_naming_the_cause(capsys, settings, cause):
    line = _one_line_failure(capsys, ["calibrate", *(a for s in settings for a in ("--set", s))])
    assert line.startswith("smamuscle: calibration failed: ") and cause in line
    assert f"(a usable model needs {calibrate.MIN_TRANSFORMED:.0%})" in line


@pytest.mark.hostile("calibrations that find nothing")
def test_a_row_without_contrast_exits_1_naming_the_threshold_and_the_cause(capsys):
    # the wires transform, but in 39 °C air they turn back too little: the spring keeps most of the force
    line = _one_line_failure(capsys, ["calibrate", "--scene", "spring", "--set", "ambient_temperature_C=39"])
    assert f"below the {calibrate.MIN_CONTRAST:g} a usable model needs" in line
    assert "ambient 39 °C is too warm" in line


@pytest.mark.hostile("calibrations that find nothing")
def test_a_physics_scenario_that_cannot_calibrate_exits_1_naming_the_cause(capsys):
    # before: exit 2, "y_ref=47.8 is out of reach: 50 units give 4.789 to 5.196 N", no cause named
    line = _one_line_failure(capsys, ["run", "sma-kalman", "--set", "heater_current_A=0.05"])
    assert "sma-kalman" in line and "heater current 0.05 A is too low" in line and "heater_current_A" in line


def test_the_calibration_error_is_a_runtime_error_of_its_own():
    the_rig = rig("isometric", rig_parameters("isometric").with_settings(["heater_current_A=0.05"]))
    with pytest.raises(CalibrationError, match="heater current"):
        calibrate.calibrate(the_rig)
    assert issubclass(CalibrationError, RuntimeError) and calibrate.CalibrationError is CalibrationError


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["isometric", "isotonic", "spring"])
def test_the_shipped_rigs_pass_with_a_margin(scene):
    cal = calibrate.cached_calibration(rig(scene, rig_parameters(scene)))
    assert 1 - cal.force_row[0] >= calibrate.MIN_CONTRAST + 0.2          # 0.94, 1.00 and 0.48
