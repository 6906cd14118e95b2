"""Campaign files, results and resumption (issue 11), and nothing lost, nothing silent
(issue 18): damaged and foreign chunks, sizes, --out and workers that outlive their
parent. Real runs, real Parquet, real processes; no mocks."""
import contextlib
import hashlib
import json
import os
import pty
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.dataset as ds
import pytest

from smamuscle import campaign as campaigns
from smamuscle import campaign_executors as executors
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
    spec = campaigns.read_checked(path)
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
        campaigns.run(campaigns.read_checked(path), tmp_path / "dask", dask, progress=False)
    finally:
        dask.close()
    _same_results(out, tmp_path / "dask")


@pytest.mark.hostile("campaign files")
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


@pytest.mark.hostile("damaged campaign folders")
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


def _chunk_files(out: Path) -> int:
    return len(list((out / "runs").glob("cell-*.parquet")))


def _wait_for_chunks(out: Path, n: int, process: subprocess.Popen, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while _chunk_files(out) < n:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.02)


@pytest.mark.hostile("killed and interrupted processes")
@pytest.mark.slow
@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_campaign_resumes_to_the_uninterrupted_results(stop, tmp_path):
    path = _write(tmp_path, SLOW)
    reference = tmp_path / "reference"
    campaigns.run(campaigns.read_checked(path), reference, executors.InProcess(), progress=False)
    out = tmp_path / "out"
    process = _start(path, out, "--workers", "2")
    _wait_for_chunks(out, 2, process)
    process.send_signal(stop)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"resume with: smamuscle campaign {path} --out {out} --resume" in lines[0]
    saved = campaigns.chunks_saved(campaigns.read_checked(path), out)
    assert 2 <= saved < 16 and f"interrupted; {saved} of 16 chunks are saved" in lines[0]
    assert main(["campaign", str(path), "--out", str(out), "--resume"]) == 0
    _same_results(reference, out)


@pytest.mark.hostile("killed and interrupted processes")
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


@pytest.mark.physics
def test_an_old_parameter_name_works_as_an_axis(tmp_path):
    path = _write(tmp_path, "scenario = 'sma-kalman'\nruns = 2\n[grid]\nsensor_latency_periods = [0, 1]\n")
    assert main(["campaign", str(path), "--out", str(tmp_path / "out"), "--workers", "1"]) == 0
    assert _rows(tmp_path / "out")["sensor_latency_periods"].tolist() == [0, 0, 1, 1]


@pytest.mark.hostile("killed and interrupted processes")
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


# --- issue 18: nothing lost, nothing silent ------------------------------------------------

def _copy(out: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    return copy


def _campaign(argv, capsys) -> tuple[int, str, str]:
    code = main(["campaign", *map(str, argv)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_campaign_json_lists_every_chunk_and_each_chunk_says_whose_it_is(small_run):
    path, out = small_run
    state = json.loads((out / "campaign.json").read_text())
    assert {"file", "sha256", "runs", "seed", "steps", "chunk_runs", "axes", "set", "cells"} < set(state)
    assert len(state["chunks"]) == 12
    entry = state["chunks"]["cell-0002-runs-00000024.parquet"]
    chunk = out / "runs" / "cell-0002-runs-00000024.parquet"
    assert entry == {"cell": 2, "first_run": 24, "runs": 6, "rows": 6,
                     "sha256": hashlib.sha256(chunk.read_bytes()).hexdigest()}
    identity = json.loads(__import__("pyarrow.parquet").parquet.read_schema(chunk).metadata[b"smamuscle.campaign"])
    assert identity == {"campaign_sha256": state["sha256"], "seed": 7, "cell": 2, "first_run": 24, "runs": 6}


DAMAGES = [("garbage", lambda p: p.write_bytes(b"not a parquet file " * 50), "unreadable"),
           ("truncated", lambda p: p.write_bytes(p.read_bytes()[:-100]), "unreadable"),
           ("emptied", lambda p: p.write_bytes(b""), "empty")]


@pytest.mark.hostile("damaged campaign folders")
@pytest.mark.parametrize("damage, why", [(d, why) for _, d, why in DAMAGES], ids=[name for name, _, _ in DAMAGES])
def test_a_damaged_chunk_is_not_saved_verify_names_it_and_resume_runs_it_again(damage, why, small_run, tmp_path,
                                                                                capsys):
    path, out = small_run
    copy = _copy(out, tmp_path)
    chunk = copy / "runs" / "cell-0002-runs-00000012.parquet"
    damage(chunk)
    code, said, err = _campaign([path, "--out", copy, "--resume", "--workers", "1"], capsys)
    assert code == 0, err
    assert err == f"smamuscle: re-running 1 damaged or foreign chunk: {chunk.name} ({why})\n"
    assert "estimated" in said.splitlines()[0]
    _same_results(out, copy)
    damage(chunk)
    code, _, err = _campaign([path, "--out", copy, "--verify"], capsys)
    assert code == 1 and err.count("\n") == 1, err
    assert f"{copy}: 11 of 12 chunks verified; {chunk.name} ({why})" in err and "summary not checked" in err


@pytest.mark.hostile("damaged campaign folders")
def test_a_chunk_of_another_campaign_is_named_and_run_again(small_run, tmp_path, capsys):
    path, out = small_run
    other = _write(tmp_path, SMALL.replace("seed = 7", "seed = 8").replace("runs = 30", "runs = 12"), "other.toml")
    assert main(["campaign", str(other), "--out", str(tmp_path / "other"), "--workers", "1"]) == 0
    copy = _copy(out, tmp_path)
    name = "cell-0001-runs-00000000.parquet"
    shutil.copyfile(tmp_path / "other" / "runs" / name, copy / "runs" / name)
    capsys.readouterr()
    code, _, err = _campaign([path, "--out", copy, "--resume", "--workers", "1"], capsys)
    assert code == 0 and err == f"smamuscle: re-running 1 damaged or foreign chunk: {name} (from another campaign)\n"
    _same_results(out, copy)
    code, said, _ = _campaign([path, "--out", copy, "--verify"], capsys)
    assert code == 0 and said == f"{copy}: 12 of 12 chunks verified; summary.json and summary.parquet match the " \
                                 "runs; every figure is there\n"
    shutil.copyfile(tmp_path / "other" / "runs" / name, copy / "runs" / name)
    code, _, err = _campaign([path, "--out", copy, "--verify"], capsys)
    assert code == 1 and f"11 of 12 chunks verified; {name} (from another campaign)" in err, err


@pytest.mark.hostile("damaged campaign folders")
def test_a_chunk_written_but_not_yet_listed_is_verified_by_its_content(small_run, tmp_path, capsys):
    """A crash between writing a chunk and listing it: the chunk is kept if it is this
    campaign's, run again if it is not."""
    path, out = small_run
    other = _write(tmp_path, SMALL.replace("seed = 7", "seed = 8").replace("runs = 30", "runs = 12"), "other.toml")
    assert main(["campaign", str(other), "--out", str(tmp_path / "other"), "--workers", "1"]) == 0
    copy = _copy(out, tmp_path)
    state = json.loads((copy / "campaign.json").read_text())
    kept, foreign = "cell-0003-runs-00000012.parquet", "cell-0000-runs-00000000.parquet"
    del state["chunks"][kept], state["chunks"][foreign]
    (copy / "campaign.json").write_text(json.dumps(state))
    shutil.copyfile(tmp_path / "other" / "runs" / foreign, copy / "runs" / foreign)
    before = (copy / "runs" / kept).stat().st_mtime_ns
    capsys.readouterr()
    code, _, err = _campaign([path, "--out", copy, "--resume", "--workers", "1"], capsys)
    assert code == 0 and err == f"smamuscle: re-running 1 damaged or foreign chunk: {foreign} (from another campaign)\n"
    assert (copy / "runs" / kept).stat().st_mtime_ns == before
    assert set(json.loads((copy / "campaign.json").read_text())["chunks"]) == {p.name for p in (out / "runs").iterdir()}
    _same_results(out, copy)


@pytest.mark.hostile("damaged campaign folders")
def test_a_damaged_campaign_json_is_rebuilt_from_the_campaign_file_and_the_chunks(small_run, tmp_path, capsys):
    path, out = small_run
    copy = _copy(out, tmp_path)
    (copy / "campaign.json").write_text('{"sha256": ')
    (copy / "runs" / "cell-0003-runs-00000024.parquet").unlink()
    code, _, err = _campaign([path, "--out", copy, "--resume", "--workers", "1"], capsys)
    assert code == 0, err
    assert err == f"smamuscle: {copy}: campaign.json is damaged (not valid JSON); rebuilt from {path} and the " \
                  "chunks' own identity\n"
    _same_results(out, copy)
    assert json.loads((copy / "campaign.json").read_text()) == json.loads((out / "campaign.json").read_text())


@pytest.mark.hostile("damaged campaign folders")
def test_a_damaged_campaign_json_and_another_campaign_file_is_refused_without_resume_advice(small_run, tmp_path,
                                                                                           capsys):
    path, out = small_run
    other = _write(tmp_path, SMALL.replace("seed = 7", "seed = 8"), "other.toml")
    copy = _copy(out, tmp_path)
    (copy / "campaign.json").write_bytes(b"\xff\xfe garbage")
    before = {p: p.read_bytes() for p in copy.rglob("*") if p.is_file()}
    code, _, err = _campaign([other, "--out", copy, "--resume"], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert "campaign.json is damaged" in err and "cannot be told" in err and "resume with" not in err
    assert {p: p.read_bytes() for p in copy.rglob("*") if p.is_file()} == before


@pytest.mark.hostile("damaged campaign folders")
def test_verify_names_a_summary_that_does_not_match_and_a_missing_figure(small_run, tmp_path, capsys):
    path, out = small_run
    copy = _copy(out, tmp_path)
    summary = json.loads((copy / "summary.json").read_text())
    summary["cells"][1]["settling_step"]["median"] += 1
    (copy / "summary.json").write_text(json.dumps(summary))
    (copy / "figures" / "cell-0003.png").unlink()
    code, _, err = _campaign([path, "--out", copy, "--verify"], capsys)
    assert code == 1 and err.count("\n") == 1, err
    assert "12 of 12 chunks verified; summary.json does not match the runs; missing figures: figures/cell-0003.png" \
        in err


@pytest.mark.hostile("arguments and parameters")
def test_verify_with_resume_is_a_usage_error(small_run, capsys):
    path, out = small_run
    code, _, err = _campaign([path, "--out", out, "--verify", "--resume"], capsys)
    assert code == 2 and "--verify checks a finished --out and --resume runs in it; give one of them" in err


@pytest.mark.hostile("arguments and parameters")
def test_a_bad_scheduler_address_exits_2_in_one_line(small_run, tmp_path, capsys):
    pytest.importorskip("distributed")
    path, _ = small_run
    code, _, err = _campaign([path, "--out", tmp_path / "out", "--scheduler", "not a url"], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert "--scheduler 'not a url' is not a Dask scheduler address" in err and not (tmp_path / "out").exists()


#: a subprocess of the CLI that cannot take more than 4 GiB (the old code grew without bound)
BOUNDED = ("import resource, sys\nresource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))\n"
           "from smamuscle.cli import main\nsys.exit(main(sys.argv[1:]))\n")


@pytest.mark.hostile("sizes")
@pytest.mark.parametrize("text, says", [
    ("runs = 1000000000000000\n", "c.toml:2: runs × cells = 1,000,000,000,000,000 needs about"),
    ("runs = 2\nsteps = 1000000000000\n", "c.toml:3: steps = 1,000,000,000,000 needs about"),
    ("runs = 1000000\nchunk_runs = 1000000\n[set]\nn_units = 1000000\n", "c.toml:3: chunk_runs = 1,000,000 needs"),
    ("runs = 10000000\nchunk_runs = 1\n", "c.toml:3: chunks (cells × runs / chunk_runs) 10,000,000 needs about"),
], ids=["runs", "steps", "chunk", "chunks"])
def test_a_campaign_too_large_for_memory_is_refused_before_anything_is_made(text, says, tmp_path):
    path = _write(tmp_path, "scenario = 'paper-kalman'\n" + text, "c.toml")
    done = subprocess.run([sys.executable, "-c", BOUNDED, "campaign", "c.toml", "--out", "out"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert says in done.stderr and "is available: use at most" in done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]


def test_each_distinct_setup_is_built_once_and_a_script_runs_once(tmp_path):
    """Checking used to run a scenario script several times per cell and build every cell,
    duplicates included (1,000 physics cells took minutes)."""
    log = tmp_path / "counted.log"
    _write(tmp_path, "import dataclasses\nfrom pathlib import Path\nfrom smamuscle import catalog\n"
           f"LOG = Path({str(log)!r})\nLOG.open('a').write('load\\n')\nbase = catalog.load('paper-kalman')\n"
           "def build(p):\n    LOG.open('a').write('build\\n')\n    return base.build(p)\n"
           "SCENARIO = dataclasses.replace(base, name='counted', build=build)\n", "counted.py")
    noise = ", ".join(str(k / 10) for k in range(10))
    path = _write(tmp_path, f"scenario = 'counted.py'\nruns = 2\n[grid]\nlabel = ['a', 'b', 'c']\n"
                  f"sensor_noise_sd = [{noise}]\n")
    campaign = campaigns.read_checked(path)
    assert len(campaign.cells) == 30
    assert sorted(log.read_text().split()) == ["build"] * 10 + ["load"]


def _with_stdin(stdin, path: Path, out: Path, *flags) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "smamuscle.cli", "campaign", str(path), "--out", str(out),
                             "--workers", "1", *flags], stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def _first_line(process: subprocess.Popen, timeout_s: float = 60.0) -> str:
    ready, _, _ = select.select([process.stdout], [], [], timeout_s)
    assert ready, "no line in time"
    return process.stdout.readline()


@pytest.mark.hostile("long work")
@pytest.mark.parametrize("terminal, flags", [(True, ()), (True, ("--yes",)), (False, ())],
                         ids=["terminal", "terminal-yes", "pipe"])
def test_a_campaign_of_many_hours_needs_yes_on_a_terminal(terminal, flags, tmp_path):
    path = _write(tmp_path, SLOW.replace("runs = 16", "runs = 200000"))    # ~0.5 s a run: a day or more
    out = tmp_path / "out"
    main_end, stdin = pty.openpty() if terminal else (None, subprocess.DEVNULL)
    process = _with_stdin(stdin, path, out, *flags)
    try:
        if terminal and not flags:
            _, err = process.communicate(timeout=60)
            assert process.returncode == 2 and err.count("\n") == 1, err
            assert "on 1 worker, over an hour; add --yes to start it" in err and (" h on " in err or " days on " in err)
            assert not out.exists()
        else:
            line = _first_line(process)
            assert f"{path}: 1 cells × 200000 runs" in line and "; estimated " in line, line
            assert process.poll() is None                        # it goes on
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.communicate(timeout=30)
        for fd in (main_end, stdin) if terminal else ():
            os.close(fd)


FAILING_PLANT = """\
import dataclasses
from smamuscle import catalog

base = catalog.load("paper-kalman")


class Failing:
    def __init__(self, plant):
        self.plant = plant

    def __getattr__(self, name):
        return getattr(self.plant, name)

    def advance(self, broadcast):
        raise RuntimeError("the rig caught fire")


def build(p):
    setup = base.build(p)
    return dataclasses.replace(setup, plant=Failing(setup.plant))


SCENARIO = dataclasses.replace(base, build=build)
"""


@pytest.mark.hostile("damaged campaign folders")
def test_a_failure_before_the_start_gives_no_resume_advice_and_makes_no_folder(tmp_path, capsys):
    _write(tmp_path, FAILING_PLANT, "failing.py")
    path = _write(tmp_path, "scenario = 'failing.py'\nruns = 4\nchunk_runs = 2\n")
    code, _, err = _campaign([path, "--out", tmp_path / "out", "--workers", "1"], capsys)
    assert code == 1 and err.count("\n") == 1, err
    assert "the rig caught fire" in err and "no chunk is saved" in err and "resume" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.hostile("damaged campaign folders")
def test_a_stub_left_by_a_failed_start_does_not_block_the_next(small_run, tmp_path, capsys):
    """What a start on a full disk used to leave: campaign.toml and an empty runs/."""
    path, out = small_run
    stub = tmp_path / "stub"
    (stub / "runs").mkdir(parents=True)
    shutil.copyfile(path, stub / "campaign.toml")
    (stub / ".campaign.json.999999999.abcdefgh.json").write_text("{")      # a killed writer's temporary
    code, _, err = _campaign([path, "--out", stub, "--workers", "1"], capsys)
    assert code == 0, err
    _same_results(out, stub)
    assert not [p for p in stub.rglob(".*")]


def _namespace(script: str, *argv) -> subprocess.CompletedProcess:
    """``script`` (sh) then the CLI in a new user and mount namespace: a tmpfs or a read-only
    bind mount of a tmp_path folder, seen by that process alone."""
    if not shutil.which("unshare") or subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "true"],
                                                    capture_output=True).returncode:
        pytest.skip("needs unshare (user and mount namespaces)")
    command = f'{script} && exec "$0" -m smamuscle.cli campaign "$@"'
    return subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "sh", "-c", command, sys.executable,
                           *map(str, argv)], capture_output=True, text=True, timeout=120)


@pytest.mark.hostile("full and read-only disks")
def test_a_full_disk_is_refused_before_anything_is_made(small_run, tmp_path):
    path, _ = small_run
    disk = tmp_path / "disk"
    disk.mkdir()
    done = _namespace(f"mount -t tmpfs -o size=64k tmpfs {disk}", path, "--out", disk / "out", "--workers", "1")
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "its disk has" in done.stderr and "free some space or choose another --out" in done.stderr


@pytest.mark.hostile("full and read-only disks")
@pytest.mark.parametrize("resume", [False, True], ids=["new", "resume"])
def test_a_read_only_out_is_refused_before_anything_runs(resume, small_run, tmp_path):
    path, out = small_run
    folder = tmp_path / "ro"
    folder.mkdir()
    target = folder / "out"
    if resume:
        shutil.copytree(out, target)
        (target / "summary.json").unlink()
    done = _namespace(f"mount --bind {folder} {folder} && mount -o remount,bind,ro {folder}", path, "--out", target,
                      "--workers", "1", *(["--resume"] if resume else []))
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "is not writable; choose another --out" in done.stderr and "resume with" not in done.stderr
    assert target.exists() == resume


def _children(pid: int) -> set[int]:
    """Every descendant of ``pid``, from /proc."""
    found = set()
    for listing in Path(f"/proc/{pid}/task").glob("*/children"):
        with contextlib.suppress(OSError):
            found |= {int(child) for child in listing.read_text().split()}
    return found.union(*(_children(child) for child in found))


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _command(pid: int) -> str:
    with contextlib.suppress(OSError):
        return Path(f"/proc/{pid}/cmdline").read_text()
    return ""


@pytest.mark.hostile("killed and interrupted processes")
@pytest.mark.slow
@pytest.mark.parametrize("executor", [("--workers", "2"), ("--dask-workers", "2")], ids=["processes", "dask"])
def test_workers_and_the_resource_tracker_die_with_a_killed_parent(executor, tmp_path):
    if executor[0] == "--dask-workers":
        pytest.importorskip("dask.distributed")
    path = _write(tmp_path, SLOW.replace("runs = 16", "runs = 60"))
    process = _start(path, tmp_path / "out", *executor)
    family = set()
    try:
        deadline = time.monotonic() + 60
        while len([p for p in _children(process.pid) if "spawn_main" in _command(p)]) < 2:
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        family = _children(process.pid)
        assert any("resource_tracker" in _command(p) for p in family)
        process.kill()
        process.communicate(timeout=15)          # no child holds the parent's stdout and stderr
        deadline = time.monotonic() + 10
        while any(map(_running, family)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [(p, _command(p)) for p in family if _running(p)]
    finally:
        for pid in family | _children(process.pid):
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        process.kill()
        process.communicate()


@pytest.mark.hostile("killed and interrupted processes")
@pytest.mark.slow
def test_an_interrupt_counts_only_the_chunks_that_verify(tmp_path):
    path = _write(tmp_path, SLOW.replace("runs = 16", "runs = 4"))
    out = tmp_path / "out"
    assert main(["campaign", str(path), "--out", str(out), "--workers", "1"]) == 0
    (out / "runs" / "cell-0000-runs-00000000.parquet").write_bytes(b"garbage")
    (out / "runs" / "cell-0000-runs-00000003.parquet").unlink()
    process = _start(path, out, "--resume", "--workers", "1")
    try:
        assert _first_line(process).startswith(f"{path}: 1 cells × 4 runs")
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 130, err
    assert err.strip().splitlines()[-1] == (f"smamuscle: interrupted; 2 of 4 chunks are saved in {out}; resume with: "
                                            f"smamuscle campaign {path} --out {out} --resume")
