"""``smamuscle bench`` says how long it will take before it starts, shows its progress on a
terminal, and has a --quick selection (issue 18). No wall-time assertions."""
import fcntl
import json
import os
import pty
import struct
import subprocess
import sys
import termios

import pytest

from smamuscle import bench
from smamuscle.cli import main

#: a row that takes about a second
CHEAP_ROW = "step_cost_aggregate_50"


def _bench(*args, **kwargs):
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "COLUMNS": "120"}
    return subprocess.Popen([sys.executable, "-m", "smamuscle.cli", "bench", *args], env=env, **kwargs)


def test_every_row_has_an_estimate_and_quick_rows_sum_under_a_minute():
    assert set(bench.ROW_SECONDS) == set(bench.ROWS)
    assert bench.QUICK_ROWS and set(bench.QUICK_ROWS) < set(bench.ROWS)
    assert bench.estimate_seconds(bench.QUICK_ROWS) < 60 < bench.estimate_seconds()
    assert bench.estimate_seconds(["paper_mc_kalman_10k"], runs=1000) == bench.ROW_SECONDS["paper_mc_kalman_10k"] / 10
    both = bench.ROW_SECONDS["paper_mc_both_10k"]                     # free after the two rows it sums
    assert bench.estimate_seconds(["paper_mc_both_10k"]) == both
    assert bench.estimate_seconds() == pytest.approx(sum(bench.ROW_SECONDS.values()) - both)


@pytest.mark.hostile("arguments and parameters")
def test_unknown_rows_and_quick_with_rows_exit_2_before_anything_runs(capsys):
    assert main(["bench", "no_such_row"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown benchmark row 'no_such_row'" in err[0] and CHEAP_ROW in err[0]
    assert main(["bench", "--quick", CHEAP_ROW]) == 2
    assert "either --quick or ROW_IDs" in capsys.readouterr().err


@pytest.mark.hostile("long work")
def test_the_estimate_is_printed_before_the_table_and_the_json_keeps_each_rows_seconds(tmp_path):
    path = tmp_path / "bench.json"
    process = _bench(CHEAP_ROW, "--json", str(path), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out, _ = process.communicate(timeout=300)
    assert process.returncode == 0, out
    lines = out.splitlines()
    assert lines[0].startswith("smamuscle bench: 1 row, about ") and "probe" in lines[0]
    assert lines[1] == "| benchmark | smamuscle | reference | ratio |" and len(lines) == 4
    data = json.loads(path.read_text())
    assert list(data["wall_seconds"]) == [CHEAP_ROW] and data["wall_seconds"][CHEAP_ROW] > 0


@pytest.mark.hostile("long work")
def test_a_terminal_shows_a_progress_bar_naming_the_row():
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))
    process = _bench(CHEAP_ROW, stdout=subprocess.DEVNULL, stderr=follower)
    os.close(follower)
    shown = b""
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:                      # the process closed its end
            break
        if not chunk:
            break
        shown += chunk
    os.close(leader)
    assert process.wait(timeout=300) == 0
    text = shown.decode(errors="replace")
    assert text.startswith("smamuscle bench: 1 row, about ")
    assert "bench:" in text and "0/1 [" in text and CHEAP_ROW in text and "rows" in text


def test_the_single_run_rows_time_a_warm_run(monkeypatch):
    """physics_joint_single_run and sma_kalman_single_run step once before the timed run: the
    first call in a process loads the compiled wire kernels, which a row that runs first
    would otherwise time (docs/benchmarks.md, "Stop 36")."""
    calls = []
    monkeypatch.setattr(bench, "simulate", lambda sc, seed, setup=None, n_steps=None: calls.append((sc, n_steps)))
    bench._timed_warm("scenario", "setup")
    assert calls == [("scenario", 1), ("scenario", None)]
