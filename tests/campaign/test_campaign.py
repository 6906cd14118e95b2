"""Campaign files, results and resumption (issue 11): real runs, real Parquet, real processes."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.dataset as ds
import pytest

from smamuscle import campaign as campaigns
from smamuscle import executors
from smamuscle.cli import main

SMALL = """\
scenario = "paper-kalman"   # a registered name or a scenario script
runs = 30
seed = 7
steps = 300
chunk_runs = 12

[set]
sensor_noise_sd = 0.3

[grid]
n_units = [40, 60]
dead_fraction = [0.0, 0.1]
"""

#: never settles (half the units dead, y_ref out of their reach): every run costs the horizon
SLOW = """\
scenario = "paper-kalman"
runs = 16
seed = 3
steps = 200
chunk_runs = 1

[set]
n_units = 50000
y_ref = 30000.0
dead_fraction = 0.5
"""


def _write(folder: Path, text: str, name: str = "campaign.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def _rows(out: Path) -> dict:
    table = campaigns.read_runs(out)
    return {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}


def _same_results(a: Path, b: Path) -> None:
    ra, rb = _rows(a), _rows(b)
    assert ra.keys() == rb.keys()
    for name in ra:
        np.testing.assert_array_equal(ra[name], rb[name], err_msg=name)
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert sa["cells"] == sb["cells"]


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("campaign")
    path = _write(folder, SMALL)
    assert main(["campaign", str(path), "--out", str(folder / "out"), "--workers", "1"]) == 0
    return path, folder / "out"


def test_results_are_a_parquet_dataset_with_a_summary_and_figures(small_run):
    path, out = small_run
    table = ds.dataset(out / "runs").to_table()
    assert {"cell", "run", "settling_step", "overshoot", "rms_error", "n_units", "dead_fraction"} <= set(
        table.column_names)
    assert table.num_rows == 4 * 30
    frame = __import__("pandas").read_parquet(out / "runs")
    assert len(frame) == 120 and sorted(frame["n_units"].unique()) == [40, 60]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["campaign"]["sha256"] and summary["campaign"]["axes"] == ["n_units", "dead_fraction"]
    cell = summary["cells"][3]
    assert cell["parameters"] == {"scenario": "paper-kalman", "sensor_noise_sd": 0.3, "n_units": 60,
                                  "dead_fraction": 0.1}
    assert cell["runs"] == 30 and set(cell["settling_step"]) == {"median", "mean", "p90", "p99", "max", "unsettled"}
    assert set(cell["overshoot"]) == set(cell["rms_error"]) == {"median", "mean", "p90", "p99", "max"}
    flat = __import__("pandas").read_parquet(out / "summary.parquet")
    assert list(flat["cell"]) == [0, 1, 2, 3] and "settling_step_median" in flat
    assert sorted(p.name for p in (out / "figures").iterdir()) == [f"cell-000{k}.png" for k in range(4)]
    assert (out / "overview.png").stat().st_size > 1000
    assert not [p for p in out.rglob(".*")]                              # no temporary file left


def test_run_k_of_a_cell_is_smamuscle_run_with_the_same_settings(small_run, tmp_path):
    _, out = small_run
    rows = _rows(out)
    for cell, run in ((3, 0), (3, 17), (0, 29)):
        settings = {1: [], 3: ["n_units=60", "dead_fraction=0.1"], 0: ["n_units=40", "dead_fraction=0.0"]}[cell]
        report = tmp_path / f"run-{cell}-{run}.json"
        argv = ["run", "paper-kalman", "--set", "sensor_noise_sd=0.3", "--seed", "7", "--run-index", str(run),
                "--steps", "300", "--json", str(report)]
        for s in settings:
            argv += ["--set", s]
        assert main(argv) == 0
        expected = json.loads(report.read_text())["settling_step"]
        got = rows["settling_step"][(rows["cell"] == cell) & (rows["run"] == run)]
        assert got.tolist() == [expected]


def test_every_executor_gives_the_same_results(small_run, tmp_path):
    path, out = small_run
    spec = campaigns.load(path)
    processes = executors.Processes(2)
    try:
        campaigns.run(spec, tmp_path / "processes", processes, progress=False)
    finally:
        processes.close()
    _same_results(out, tmp_path / "processes")


def test_dask_local_cluster_gives_the_same_results(small_run, tmp_path):
    pytest.importorskip("dask.distributed")
    path, out = small_run
    dask = executors.Dask(workers=2)
    try:
        campaigns.run(campaigns.load(path), tmp_path / "dask", dask, progress=False)
    finally:
        dask.close()
    _same_results(out, tmp_path / "dask")


@pytest.mark.parametrize("text, line, words", [
    ("runs = 3\nscenario = 'paper-kalman'\ncolour = 1\n", 3, "unknown key 'colour'"),
    ("runs = 0\nscenario = 'paper-kalman'\n", 1, "runs = 0 is not allowed"),
    ("runs = 3\nscenario = 'paper-kalman'\n[set]\nn_unit = 40\n", 4, "did you mean n_units"),
    ("runs = 3\nscenario = 'paper-kalman'\n[grid]\ndropout = [0.1, 2.0]\n", 4, "dropout=2.0 is not allowed"),
    ("runs = 3\nscenario = 'paper-kalman'\n[[cells]]\nn_units = 40\n[[cells]]\nn_units = 'many'\n", 6,
     "n_units='many'"),
    ("runs = 3\nscenario = 'paper-kalman'\n[grid]\nn_units = [10, 40]\n", 3, "out of reach"),
    ("runs = 3\nscenario = 'no-such'\n", 2, "unknown scenario 'no-such'"),
    ("runs = 3\nscenario = 'paper-kalman'\n[grid\n", 3, "not a valid TOML file"),
    ("runs = 3\n[grid]\nscenario = ['paper-kalman', 'paper-two-state']\nprocess_noise = ['bound']\n", 4,
     "unknown parameter 'process_noise'"),
    ("runs = 3\n[grid]\nscenario = ['paper-kalman', 3]\n", 2, "scenario 3 must be a scenario name"),
])
def test_a_bad_campaign_file_exits_2_naming_the_line_before_anything_runs(text, line, words, tmp_path, capsys):
    path = _write(tmp_path, text)
    assert main(["campaign", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"campaign.toml:{line}:" in err and words in err, err
    assert not (tmp_path / "out").exists()


def test_a_scenario_axis_compares_policies(tmp_path):
    path = _write(tmp_path, "runs = 20\nchunk_runs = 7\n[grid]\nscenario = ['paper-two-state', 'paper-kalman']\n")
    assert main(["campaign", str(path), "--out", str(tmp_path / "out"), "--workers", "1"]) == 0
    rows = _rows(tmp_path / "out")
    assert rows["scenario"].tolist() == ["paper-two-state"] * 20 + ["paper-kalman"] * 20
    assert rows["run"].tolist() == list(range(20)) * 2


def test_resume_refuses_another_campaign_file_and_a_fresh_start_refuses_a_full_folder(small_run, tmp_path, capsys):
    path, out = small_run
    other = _write(tmp_path, SMALL.replace("runs = 30", "runs = 31"))
    assert main(["campaign", str(other), "--out", str(out), "--resume"]) == 2
    assert "differs from the campaign file that started" in capsys.readouterr().err
    assert main(["campaign", str(path), "--out", str(out)]) == 2
    assert "add --resume" in capsys.readouterr().err
    assert main(["campaign", str(path), "--out", str(tmp_path / "none"), "--resume"]) == 2


def test_resume_of_a_finished_campaign_changes_nothing(small_run, tmp_path):
    path, out = small_run
    before = {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}
    assert main(["campaign", str(path), "--out", str(out), "--resume", "--workers", "1"]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()} == before


def _start(path: Path, out: Path, *flags) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "smamuscle.cli", "campaign", str(path), "--out", str(out), *flags],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_chunks(out: Path, n: int, process: subprocess.Popen, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while campaigns.chunks_saved(out) < n if (out / "runs").exists() else True:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.02)


@pytest.mark.slow
@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_campaign_resumes_to_the_uninterrupted_results(stop, tmp_path):
    path = _write(tmp_path, SLOW)
    reference = tmp_path / "reference"
    campaigns.run(campaigns.load(path), reference, executors.InProcess(), progress=False)
    out = tmp_path / "out"
    process = _start(path, out, "--workers", "2")
    _wait_for_chunks(out, 2, process)
    process.send_signal(stop)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"resume with: smamuscle campaign {path} --out {out} --resume" in lines[0]
    saved = campaigns.chunks_saved(out)
    assert 2 <= saved < 16
    assert main(["campaign", str(path), "--out", str(out), "--resume"]) == 0
    _same_results(reference, out)


@pytest.mark.slow
def test_a_killed_worker_fails_in_one_line_and_the_campaign_resumes(tmp_path):
    path = _write(tmp_path, SLOW)
    out = tmp_path / "out"
    process = _start(path, out, "--workers", "2")
    _wait_for_chunks(out, 1, process)
    children = Path(f"/proc/{process.pid}/task/{process.pid}/children").read_text().split()
    workers = [int(pid) for pid in children if "spawn_main" in Path(f"/proc/{pid}/cmdline").read_text()]
    assert workers
    os.kill(workers[0], signal.SIGKILL)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 1, err
    assert "a worker process died" in err and "--resume" in err and "Traceback" not in err
    assert main(["campaign", str(path), "--out", str(out), "--resume", "--workers", "1"]) == 0
    assert campaigns.read_runs(out).num_rows == 16


def test_an_old_parameter_name_works_as_an_axis(tmp_path):
    path = _write(tmp_path, "scenario = 'sma-kalman'\nruns = 2\n[grid]\nsensor_latency_periods = [0, 1]\n")
    assert main(["campaign", str(path), "--out", str(tmp_path / "out"), "--workers", "1"]) == 0
    assert _rows(tmp_path / "out")["sensor_latency_periods"].tolist() == [0, 0, 1, 1]


@pytest.mark.slow
def test_ctrl_c_on_a_dask_campaign_prints_one_line_and_leaves_no_worker(tmp_path):
    """Ctrl-C reaches the whole process group; the Dask workers ignore it, the parent stops them."""
    pytest.importorskip("dask.distributed")
    path = _write(tmp_path, SLOW.replace("runs = 16", "runs = 60"))
    out = tmp_path / "out"
    process = subprocess.Popen([sys.executable, "-m", "smamuscle.cli", "campaign", str(path), "--out", str(out),
                                "--dask-workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    _wait_for_chunks(out, 2, process)
    os.killpg(process.pid, signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert err.strip().splitlines() == [line for line in err.strip().splitlines() if line.startswith("smamuscle:")]
    assert len(err.strip().splitlines()) == 1 and "--resume" in err
