import json
import subprocess
import sys

import pytest

from smamuscle.cli import main


def test_list_names_the_paper_scenarios(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "paper-two-state" in out and "paper-kalman" in out


def test_run_json_contract(tmp_path, capsys):
    path = tmp_path / "run.json"
    assert main(["run", "paper-kalman", "--seed", "4", "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    for key in ("scenario", "seed", "settling_step", "overshoot", "y", "y_ref"):
        assert key in data
    assert data["scenario"] == "paper-kalman" and data["seed"] == 4
    assert len(data["y"]) == len(data["y_ref"])
    assert "settling step" in capsys.readouterr().out


def test_montecarlo_json_contract(tmp_path):
    path, png = tmp_path / "mc.json", tmp_path / "mc.png"
    assert main(["montecarlo", "paper-two-state", "--runs", "200", "--seed", "1",
                 "--json", str(path), "--plot", str(png)]) == 0
    data = json.loads(path.read_text())
    assert data["runs"] == 200 and data["seed"] == 1 and data["scenario"] == "paper-two-state"
    for key in ("median", "mean", "p90", "p99", "max", "unsettled"):
        assert key in data["settling_step"]
    assert sum(data["histogram"]) + data["settling_step"]["unsettled"] == 200
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_scenario_script_path(tmp_path, capsys):
    script = tmp_path / "custom.py"
    script.write_text(
        "from dataclasses import replace\n"
        "from smamuscle import reference, scenario\n"
        "SCENARIO = replace(scenario.load('paper-kalman'), name='custom', reference=reference.Constant(20))\n")
    assert main(["run", str(script)]) == 0
    assert "custom" in capsys.readouterr().out


@pytest.mark.parametrize("argv,needle", [
    (["run", "no-such-scenario"], "unknown scenario"),
    (["montecarlo", "paper-kalman", "--runs", "0"], "must be >= 1"),
    (["montecarlo", "paper-kalman", "--runs", "ten"], "expected an integer"),
    (["run", "paper-kalman", "--seed", "-3"], "seed must be >= 0"),
    (["run", "paper-kalman", "--json", "/no/such/dir/x.json"], "does not exist"),
    (["montecarlo", "paper-kalman"], "--runs"),
    (["run", "paper-kalman", "--run-index", "-1"], "run index must be >= 0"),
    (["run", "paper-kalman", "--rrd", "x.json"], "should end in .rrd"),
    (["run", "paper-kalman", "--steps", "0"], "must be >= 1"),
])
def test_bad_arguments_exit_2_with_one_line(argv, needle, tmp_path):
    result = subprocess.run([sys.executable, "-m", "smamuscle.cli", *argv],
                            capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], result.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("body,needle", [
    ("raise RuntimeError('boom')\n", "failed: RuntimeError: boom"),
    ("def broken(:\n", "failed: SyntaxError"),
    ("SCENARIO = 3\n", "defines no SCENARIO"),
    ("from dataclasses import replace\nfrom smamuscle import scenario\n"
     "SCENARIO = replace(scenario.load('paper-kalman'), n_steps=0)\n", "n_steps must be an integer >= 1"),
])
def test_broken_scenario_scripts_exit_2(tmp_path, body, needle):
    script = tmp_path / "broken.py"
    script.write_text(body)
    result = subprocess.run([sys.executable, "-m", "smamuscle.cli", "run", str(script)],
                            capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert needle in result.stderr.strip(), result.stderr


def test_output_that_is_a_directory_is_rejected(tmp_path):
    (tmp_path / "out.json").mkdir()
    assert main(["run", "paper-kalman", "--json", str(tmp_path / "out.json")]) == 2


def test_histogram_plot_with_no_settled_run(tmp_path):
    png = tmp_path / "none.png"
    assert main(["montecarlo", "paper-two-state", "--runs", "3", "--steps", "2", "--plot", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
