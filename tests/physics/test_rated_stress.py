"""A run whose peak wire stress passes the wire's rated stress (``WireParams.rated_stress_Pa``,
Dynalloy's 172 MPa for long life) says so in one line on stderr, after its results are
written; the run and Monte Carlo JSON carry the rating beside the peak."""
import json

import pytest

from smamuscle.cli import main
from smamuscle.physics import calibrate
from smamuscle.physics.rigs import rig, rig_parameters
from smamuscle.physics.wire import load_wire

pytestmark = pytest.mark.physics

SHORT = ["--set", "n_units=20", "--set", "y_ref=19", "--steps", "12"]


@pytest.fixture
def strong_wire(tmp_path):
    """The default wire rated at 400 MPa: the same physics, so the same calibration."""
    path = tmp_path / "strong.toml"
    load_wire("flexinol-100-lt").replace(rated_stress_Pa=400e6, name="strong lot").write_toml(path)
    return str(path)


def _warnings(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("smamuscle: warning: ")]


def test_a_run_over_the_rated_stress_warns_in_one_line_after_writing_its_json(tmp_path, capsys):
    # the isometric bundle installed at 0.35 % pulls ~205 MPa hot, more with the length spread
    out = tmp_path / "run.json"
    assert main(["run", "sma-kalman", *SHORT, "--json", str(out)]) == 0
    captured = capsys.readouterr()
    run = json.loads(out.read_text())
    keys = list(run)
    assert keys[keys.index("peak_stress_MPa") + 1] == "rated_stress_MPa" and run["rated_stress_MPa"] == 172.0
    assert run["peak_stress_MPa"] > 172.0
    line, = _warnings(captured.err)
    assert captured.err.count("\n") == 1
    assert f"the peak wire stress {run['peak_stress_MPa']:.0f} MPa exceeds the 172 MPa rated stress" in line
    assert "Flexinol 0.100 mm LT" in line and "lower the load or the pre-strain" in line
    assert "docs/physics.md §6" in line


def test_a_run_within_the_rating_or_without_wires_does_not_warn(tmp_path, capsys, strong_wire):
    out = tmp_path / "run.json"
    assert main(["run", "sma-kalman", *SHORT, "--set", f"wire={strong_wire}", "--json", str(out)]) == 0
    run = json.loads(out.read_text())
    assert run["rated_stress_MPa"] == 400.0 and 172.0 < run["peak_stress_MPa"] < 400.0
    assert main(["run", "paper-kalman", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["rated_stress_MPa"] is None
    assert capsys.readouterr().err == ""


def test_montecarlo_counts_the_runs_over_the_rating_and_warns_once(tmp_path, capsys, strong_wire):
    out = tmp_path / "mc.json"
    assert main(["montecarlo", "sma-kalman", *SHORT, "--runs", "4", "--json", str(out)]) == 0
    mc = json.loads(out.read_text())
    assert mc["rated_stress_MPa"] == 172.0 and mc["peak_stress_MPa"]["max"] > 172.0
    assert 1 <= mc["runs_over_rated_stress"] <= 4
    assert {"rated_stress_MPa", "runs_over_rated_stress"} <= set(mc["definitions"])
    line, = _warnings(capsys.readouterr().err)
    assert f"in {mc['runs_over_rated_stress']} of 4 runs the peak wire stress (up to " in line
    assert main(["montecarlo", "sma-kalman", *SHORT, "--runs", "4", "--set", f"wire={strong_wire}",
                 "--json", str(out)]) == 0
    assert json.loads(out.read_text())["runs_over_rated_stress"] == 0
    assert main(["montecarlo", "paper-kalman", "--runs", "3", "--json", str(out)]) == 0
    paper = json.loads(out.read_text())
    assert paper["rated_stress_MPa"] is None and paper["runs_over_rated_stress"] is None
    assert capsys.readouterr().err == ""


def test_a_campaign_names_its_cells_over_the_rating(tmp_path, capsys, strong_wire):
    path = tmp_path / "c.toml"
    path.write_text(f'scenario = "sma-kalman"\nruns = 2\nseed = 1\nsteps = 10\n\n[set]\nn_units = 20\ny_ref = 19.0\n\n'
                    f'[grid]\nwire = ["flexinol-100-lt", "{strong_wire}"]\n', encoding="utf-8")
    assert main(["campaign", str(path), "--out", str(tmp_path / "out"), "--workers", "1"]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["cells"][0]["peak_stress_MPa"]["max"] > 172.0
    line, = _warnings(capsys.readouterr().err)
    assert "in 1 of 2 cells (0) the peak wire stress (up to " in line and "172 MPa rated stress" in line


def test_the_rating_does_not_enter_the_calibration_key(strong_wire):
    base = rig_parameters("isometric")
    assert calibrate.cache_key(rig("isometric", base.with_values(wire=strong_wire))) == \
        calibrate.cache_key(rig("isometric", base))
