import importlib.util
import json
import os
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
        "from smamuscle import catalog\n"
        "SCENARIO = replace(catalog.load('paper-kalman').with_parameters(y_ref=20), name='custom')\n")
    assert main(["run", str(script), "--json", str(tmp_path / "r.json")]) == 0
    assert "custom" in capsys.readouterr().out
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["parameters"]["y_ref"] == 20 and data["y_ref"][0] == 20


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
    ("raise RuntimeError('boom')\n", "failed while loading: RuntimeError: boom"),
    ("def broken(:\n", "failed while loading: SyntaxError"),
    ("SCENARIO = 3\n", "defines no SCENARIO"),
    ("from dataclasses import replace\nfrom smamuscle import catalog\nsc = catalog.load('paper-kalman')\n"
     "SCENARIO = replace(sc, build=lambda p: replace(sc.build(p), n_steps=0))\n", "n_steps must be an integer >= 1"),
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




def _cli(*argv, cwd):
    return subprocess.run([sys.executable, "-m", "smamuscle.cli", *argv], capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize("command", ["run", "montecarlo", "params"])
@pytest.mark.parametrize("setting,needles", [
    ("n_unit=3", ["unknown parameter 'n_unit'", "did you mean n_units"]),
    ("process_nois=bound", ["unknown parameter 'process_nois'", "process_noise"]),
    ("n_units=0", ["n_units=0", ">= 1"]),
    ("y_ref=-3", ["y_ref=-3", ">= 0", "unit forces"]),
    ("process_noise=exact", ["process_noise=exact", "one of estimated, bound"]),
    ("sensor_noise_sd=nan", ["sensor_noise_sd=nan", "finite"]),
    ("y_ref=60", ["y_ref=60", "out of reach", "0 to 50 unit forces"]),
    ("n_units", ["NAME=VALUE"]),
])
def test_bad_settings_exit_2_with_one_line_naming_the_problem(command, setting, needles, tmp_path):
    if command == "params" and setting == "y_ref=60":
        pytest.skip("reachability is checked when the scenario is built, which params does not do")
    extra = ["--runs", "3"] if command == "montecarlo" else []
    result = _cli(command, "paper-kalman", "--set", setting, *extra, "--json", "out.json", cwd=tmp_path)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and all(n in lines[0] for n in needles), result.stderr
    assert list(tmp_path.iterdir()) == []


def test_n_units_and_y_ref_from_the_command_line_settle_near_the_new_reference(tmp_path):
    path = tmp_path / "run.json"
    assert main(["run", "paper-kalman", "--set", "n_units=200", "--set", "y_ref=120", "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert data["parameters"]["n_units"] == 200 and data["parameters"]["y_ref"] == 120.0
    assert data["settling_step"] >= 0 and abs(data["y"][-1] - 120) <= 0.02 * 120
    assert data["metadata"]["parameters"] == data["parameters"]


def test_params_lists_and_writes_the_typed_parameters(tmp_path, capsys):
    path = tmp_path / "p.json"
    assert main(["params", "paper-kalman", "--json", str(path)]) == 0
    out = capsys.readouterr().out
    assert "process_noise" in out and "one of estimated, bound" in out
    data = json.loads(path.read_text())
    assert data["scenario"] == "paper-kalman"
    assert data["parameters"]["n_units"] == {"default": 50, "unit": None, "type": "int", "minimum": 1,
                                             "maximum": 10**9, "help": data["parameters"]["n_units"]["help"],
                                             "value": 50}
    assert data["parameters"]["process_noise"]["choices"] == ["estimated", "bound"]
    assert set(data["parameters"]) == {"n_units", "y_ref", "sensor_noise_sd", "process_noise", "plant_mode",
                                       "sensor_bias", "sensor_drift_per_step", "dropout", "latency_periods",
                                       "dead_fraction", "broadcast_loss", "controller_knows_faults",
                                       "estimate_dead_fraction", "dead_fraction_prior_sd", "n_threads"}
    for info in data["parameters"].values():
        assert {"default", "unit", "help"} <= set(info) and info["help"]


def test_montecarlo_json_has_one_horizon_every_overshoot_and_the_parameters(tmp_path, capsys):
    path = tmp_path / "mc.json"
    assert main(["montecarlo", "paper-kalman", "--runs", "30", "--steps", "50", "--set", "n_units=40",
                 "--set", "y_ref=20", "--json", str(path)]) == 0
    text = path.read_text()
    data = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert data["horizon_steps"] == 50 and "n_steps" not in data and "horizon_steps" in data["definitions"]
    assert len(data["overshoots"]) == len(data["settling_steps"]) == 30
    assert data["parameters"] == {"n_units": 40, "y_ref": 20.0, "sensor_noise_sd": 0.0,
                                  "process_noise": "estimated", "plant_mode": "per-agent", "sensor_bias": 0.0,
                                  "sensor_drift_per_step": 0.0, "dropout": 0.0, "latency_periods": 0,
                                  "dead_fraction": 0.0, "broadcast_loss": 0.0, "controller_knows_faults": True,
                                  "estimate_dead_fraction": False, "dead_fraction_prior_sd": 0.2, "n_threads": 2}
    assert "None" not in capsys.readouterr().out


def test_a_campaign_where_nothing_settles_prints_n_a_not_none(tmp_path, capsys):
    png = tmp_path / "none.png"
    assert main(["montecarlo", "paper-two-state", "--runs", "3", "--steps", "2", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "None" not in out and "max n/a" in out
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_a_tracking_reference_is_summarised_by_its_rms_error(tmp_path, capsys):
    script = tmp_path / "sine.py"
    script.write_text(
        "from dataclasses import replace\n"
        "from smamuscle import catalog, reference\n"
        "sc = catalog.load('paper-kalman')\n"
        "sine = reference.Sine(25, 5, 20)\n"
        "SCENARIO = replace(sc, name='sine', build=lambda p: replace(sc.build(p), reference=sine))\n")
    assert main(["run", str(script), "--json", str(tmp_path / "s.json")]) == 0
    out = capsys.readouterr().out
    assert "RMS error" in out and "settling step" not in out
    data = json.loads((tmp_path / "s.json").read_text())
    assert data["reference"] == "tracking" and data["rms_error"] > 0


def test_bench_rows_by_id_as_json(tmp_path, capsys):
    path = tmp_path / "bench.json"
    assert main(["bench", "--runs", "20", "--json", str(path), "paper_mc_two_state_10k"]) == 0
    data = json.loads(path.read_text())
    assert set(data["machine"]) >= {"platform", "cpus", "python", "versions"}
    installed = importlib.util.find_spec("numba") is not None          # the compiled wire step's
    assert (data["machine"]["versions"]["numba"] is not None) == installed
    (row,) = data["rows"]
    assert set(row) == {"id", "what", "value", "unit", "reference", "reference_value", "ratio"}
    assert row["id"] == "paper_mc_two_state_10k" and row["unit"] == "s" and row["value"] > 0
    assert row["ratio"] == pytest.approx(row["reference_value"] / row["value"])
    table = capsys.readouterr().out.splitlines()
    assert table[0] == "| benchmark | smamuscle | reference | ratio |" and len(table) == 3
    assert main(["bench", "no_such_row"]) == 2


def test_the_paper_path_runs_where_mujoco_cannot_be_imported(tmp_path):
    blocker = tmp_path / "blocker"
    (blocker / "mujoco").mkdir(parents=True)
    (blocker / "mujoco" / "__init__.py").write_text("raise ImportError('mujoco is blocked for this test')\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(blocker), *sys.path]))
    def cli(*argv):
        return subprocess.run([sys.executable, "-m", "smamuscle.cli", *argv], capture_output=True, text=True,
                              cwd=tmp_path, env=env)
    for argv in (["run", "paper-kalman", "--set", "n_units=20", "--set", "y_ref=10"],
                 ["montecarlo", "paper-two-state", "--runs", "20"], ["params", "paper-kalman"], ["list"]):
        result = cli(*argv)
        assert result.returncode == 0, result.stderr
    assert "sma-kalman               (cannot be loaded here: mujoco is blocked" in cli("list").stdout
    physics = cli("run", "sma-kalman")
    assert physics.returncode == 2 and physics.stderr.count("\n") == 1
    assert "scenario sma-kalman cannot be loaded here: mujoco is blocked" in physics.stderr
    probe = subprocess.run([sys.executable, "-c", "import mujoco"], capture_output=True, text=True, env=env)
    assert "mujoco is blocked" in probe.stderr        # the blocker really blocks


def test_datasheet_prints_the_rows_and_writes_them_as_json(tmp_path, capsys):
    path = tmp_path / "sheet.json"
    assert main(["datasheet", "--json", str(path)]) == 0
    out = capsys.readouterr().out
    data = json.loads(path.read_text())
    ids = [row["id"] for row in data["rows"]]
    assert ids[:5] == ["resistance_ohm_per_m", "contraction_time_s", "relaxation_time_s", "pull_force_N",
                       "stroke_percent"]
    assert all(set(row) == {"id", "model", "datasheet", "unit", "conditions"} for row in data["rows"])
    assert [s["bias_MPa"] for s in data["stroke_against_bias"]] == [0.0, 35.0, 70.0, 172.0]
    assert "| contraction_time_s |" in out and "| stroke (%) |" in out


def test_ctrl_c_is_one_line_and_exit_code_130(monkeypatch, capsys):
    from smamuscle import cli

    def interrupted(args):
        raise KeyboardInterrupt
    monkeypatch.setitem(cli.COMMANDS, "list", interrupted)
    assert main(["list"]) == 130
    assert capsys.readouterr().err == "smamuscle: interrupted\n"


def test_an_unexpected_error_is_one_line_unless_debug(monkeypatch, capsys):
    from smamuscle import cli

    def broken(args):
        raise ZeroDivisionError("division by zero")
    monkeypatch.setitem(cli.COMMANDS, "list", broken)
    assert main(["list"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ZeroDivisionError: division by zero" in err and "--debug" in err
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "list"])


@pytest.mark.parametrize("flag", ["--steps", "--runs"])
def test_counts_beyond_memory_are_refused_with_the_limit(capsys, flag):
    command = "run" if flag == "--steps" else "montecarlo"
    assert main([command, "paper-kalman", flag, str(10 ** 12)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{flag} 1,000,000,000,000 needs about" in err and "use at most" in err


def test_a_file_name_too_long_is_refused_before_the_computation(tmp_path, capsys):
    assert main(["run", "paper-kalman", "--json", str(tmp_path / ("a" * 240 + ".json"))]) == 2
    assert "is too long" in capsys.readouterr().err and not list(tmp_path.iterdir())


@pytest.mark.hostile("full and read-only disks")
def test_a_write_that_fails_after_the_computation_keeps_the_results(tmp_path, monkeypatch, capsys):
    import errno
    import tempfile

    from smamuscle import files
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "kept"))
    (tmp_path / "kept").mkdir()
    real = files.write_json

    def full_disk(path, payload):
        if path.parent == tmp_path:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(path, payload)
    monkeypatch.setattr(files, "write_json", full_disk)
    assert main(["run", "paper-kalman", "--json", str(tmp_path / "out.json")]) == 1
    err = capsys.readouterr().err
    kept = list((tmp_path / "kept").iterdir())
    assert "No space left on device" in err and str(kept[0]) in err and err.count("\n") == 1
    assert json.loads(kept[0].read_text())["scenario"] == "paper-kalman"
    assert not (tmp_path / "out.json").exists()


def test_serve_with_a_busy_port_names_that_port(capsys):
    import socket

    from smamuscle.viz.streams import SERVE_PORTS
    with socket.socket() as holder:
        try:
            holder.bind(("127.0.0.1", SERVE_PORTS[1]))
        except OSError:
            pytest.skip("the web viewer port is held by something else here")
        holder.listen()
        from smamuscle.viz.streams import busy_port
        if busy_port((SERVE_PORTS[0],)):
            pytest.skip("the gRPC port is held by something else here")
        assert main(["run", "paper-kalman", "--serve"]) == 2
    err = capsys.readouterr().err
    assert f"port {SERVE_PORTS[1]} (web viewer)" in err and err.count("\n") == 1


def test_a_value_with_a_newline_is_reported_on_one_line(capsys):
    assert main(["run", "paper-kalman", "--set", "y_ref=0\n0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "y_ref=0\\n0" in err


def test_an_absurd_noise_level_is_refused_not_overflowed(capsys):
    """Found by hypothesis: a noise SD of 1.3e154 overflowed when squared (exit 1)."""
    assert main(["run", "paper-kalman", "--set", "sensor_noise_sd=1.3407807929942597e+154"]) == 2
    assert "sensor_noise_sd" in capsys.readouterr().err


@pytest.mark.parametrize("raised,code,needle", [
    ("CalibrationError('the wires do not transform')", 1, "calibration failed: the wires do not transform"),
    ("PhysicsError('the physics diverged at t = 1 s')", 1, "the physics failed while calibrating: the physics"),
    ("ConfigError('hold_temperature_C must lie above ambient')", 2, "hold_temperature_C must lie above ambient"),
    ("RuntimeError('a bug of the scenario')", 1, "failed: RuntimeError: a bug of the scenario"),
])
def test_setup_errors_exit_with_their_class_code_and_message(tmp_path, raised, code, needle):
    """The CLI maps smamuscle.errors, not builtin classes: a RuntimeError is not a calibration."""
    script = tmp_path / "setup_fails.py"
    script.write_text("from dataclasses import replace\nfrom smamuscle import catalog\n"
                      "from smamuscle.errors import CalibrationError, ConfigError, PhysicsError\n"
                      "def fail(p):\n    raise " + raised + "\n"
                      "SCENARIO = replace(catalog.load('paper-kalman'), name='setup-fails', build=fail)\n")
    result = _cli("run", str(script), cwd=tmp_path)
    assert result.returncode == code and "Traceback" not in result.stderr, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], result.stderr
    assert ("calibration failed" in lines[0]) == raised.startswith("Calibration"), lines[0]
