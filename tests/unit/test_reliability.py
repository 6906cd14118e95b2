"""The hostile-input battery (docs/reliability.md): every class of bad input the tool was
tried with, driven through the real CLI. Each case must give its exit code and at most one
line on stderr, never a traceback, and leave nothing half-written behind.

``CASES`` is the one-shot battery (argv -> exit code and a message fragment); the tests
after it are the cases that need a process, a pipe or a file prepared first. The
reliability table of docs/reliability.md counts them per class: ``test_the_readme_table_counts_this_battery``
keeps the two equal, counting the tests
marked ``@pytest.mark.hostile(kind)`` across the suite too.
"""
import ast
import json
import os
import re
import subprocess
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest

from smamuscle.cli import main

README = Path(__file__).resolve().parents[2] / "docs" / "reliability.md"


@dataclass(frozen=True)
class Case:
    kind: str                 # the row of the README's reliability table
    argv: tuple[str, ...]
    code: int
    says: str                 # a fragment of the one line on stderr
    files: dict = None        # name -> text, written in the working folder first
    env: dict = None          # environment variables set (None: removed) for the case


SCRIPT_EXIT = "import sys\nsys.exit(3)\n"
LONG_NAME = "a" * 250 + ".json"
CAMPAIGN = ("campaign", "c.toml", "--out", "o")
KALMAN = 'scenario = "paper-kalman"\nruns = 2\n'


def campaign(text: str) -> dict:
    return {"c.toml": text}


CASES = [
    # commands, flags and parameters
    Case("arguments and parameters", ("frobnicate",), 2, "invalid choice: 'frobnicate'"),
    Case("arguments and parameters", ("run", "paper-kalman", "--frob"), 2, "unrecognized arguments: --frob"),
    Case("arguments and parameters", ("montecarlo", "paper-kalman"), 2, "required: --runs"),
    Case("arguments and parameters", ("montecarlo", "paper-kalman", "--runs", "0"), 2, "--runs: value must be >= 1"),
    Case("arguments and parameters", ("run", "paper-kalman", "--run-index", "-3"), 2, "run index must be >= 0"),
    Case("arguments and parameters", ("run", "paper-kalman", "--set", "n_unit=3"), 2, "did you mean n_units?"),
    Case("arguments and parameters", ("run", "paper-kalman", "--set", "n_units"), 2, "--set expects NAME=VALUE"),
    Case("arguments and parameters", ("run", "paper-kalman", "--set", "n_units=abc"), 2, "n_units=abc is not allowed"),
    Case("arguments and parameters", ("run", "paper-kalman", "--set", "n_units=nan"), 2, "n_units=nan is not allowed"),
    Case("arguments and parameters", ("run", "paper-kalman", "--set", "n_units=0"), 2, "an integer >= 1 and <= 1e+09"),
    Case("arguments and parameters", ("run", "paper-kalman", "--set", "y_ref=inf"), 2, "y_ref=inf is not allowed"),
    Case("arguments and parameters", ("run", "paper-kalman", "--set", "y_ref=1e9"), 2, "y_ref=1e+09 is out of reach"),
    Case("arguments and parameters", ("run", "paper-kalman", "--set", "dropout=1"), 2, "<= 0.99"),
    Case("arguments and parameters", ("run", "paper-kalman", "--set", "process_noise=wild"), 2,
         "one of estimated, bound"),
    Case("arguments and parameters", ("run", "paper-kalman", "--set", "y_ref=0\n0"), 2, "y_ref=0\\n0"),
    Case("arguments and parameters", ("run", "paper-kalman", "--set", "sensor_noise_sd=1.3e154"), 2,
         "sensor_noise_sd"),
    Case("arguments and parameters", ("run", "sma-kalman", "--set", "physics_step_s=0.5"), 2, "<= 0.1 (s)"),
    # sizes beyond the machine, refused before any work
    Case("sizes", ("montecarlo", "paper-kalman", "--runs", str(10**15)), 2, "--runs 1,000,000,000,000,000 needs about"),
    Case("sizes", ("run", "paper-kalman", "--steps", str(10**12)), 2, "--steps 1,000,000,000,000 needs about"),
    Case("sizes", ("montecarlo", "paper-kalman", "--runs", "10", "--steps", str(10**15)), 2, "--steps"),
    # output files
    Case("output paths", ("run", "paper-kalman", "--json", "nodir/x.json"), 2, "directory 'nodir' does not exist"),
    Case("output paths", ("run", "paper-kalman", "--json", "x.txt"), 2, "'x.txt' should end in .json"),
    Case("output paths", ("run", "paper-kalman", "--plot", "x.json"), 2, "should end in .png"),
    Case("output paths", ("run", "paper-kalman", "--rrd", "d.rrd"), 2, "is a directory", {"d.rrd/keep": ""}),
    Case("output paths", ("run", "paper-kalman", "--json", LONG_NAME), 2, "is too long: 255 bytes"),
    # where a viewer would go
    Case("displays and ports", ("run", "paper-kalman", "--spawn"), 2, "--spawn needs a display",
         env={"DISPLAY": None, "WAYLAND_DISPLAY": None}),
    Case("displays and ports", ("run", "paper-kalman", "--spawn"), 2, "does not answer",
         env={"DISPLAY": ":93", "WAYLAND_DISPLAY": None}),
    # campaign files
    Case("campaign files", ("campaign", "missing.toml", "--out", "o"), 2, "cannot read the campaign file"),
    Case("campaign files", CAMPAIGN, 2, "c.toml:1: not a valid TOML file", campaign("runs = \n")),
    Case("campaign files", CAMPAIGN, 2, "not a valid TOML file: 'utf-8' codec", {"c.toml": "\udcff"}),
    Case("campaign files", CAMPAIGN, 2, "c.toml:3: unknown key 'foo'", campaign(KALMAN + "foo = 1\n")),
    Case("campaign files", CAMPAIGN, 2, "runs = 0 is not allowed", campaign('scenario = "paper-kalman"\nruns = 0\n')),
    Case("campaign files", CAMPAIGN, 2, "no scenario", campaign("runs = 2\n")),
    Case("campaign files", CAMPAIGN, 2, "scenario must be a scenario name", campaign("scenario = 3\nruns = 2\n")),
    Case("campaign files", CAMPAIGN, 2, "c.toml:1: scenario 'nope': unknown scenario",
         campaign('scenario = "nope"\nruns = 2\n')),
    Case("campaign files", CAMPAIGN, 2, "grid axis n_units must be a non-empty list",
         campaign(KALMAN + "[grid]\nn_units = 3\n")),
    Case("campaign files", CAMPAIGN, 2, "c.toml:4: paper-kalman: unknown parameter 'n_unit'",
         campaign(KALMAN + "[grid]\nn_unit = [3]\n")),
    Case("campaign files", CAMPAIGN, 2, "dropout=2 is not allowed", campaign(KALMAN + "[set]\ndropout = 2\n")),
    # scenario names and scenario scripts
    Case("scenario names and scripts", ("run", "paper-kalmn"), 2, "did you mean paper-kalman or"),
    Case("scenario names and scripts", ("montecarlo", "sma-kalmna", "--runs", "2"), 2, "did you mean sma-kalman"),
    Case("scenario names and scripts", ("run", "nothing-like-it"), 2, "`smamuscle list` shows them all"),
    Case("scenario names and scripts", ("run", "missing.py"), 2, "scenario script missing.py does not exist"),
    Case("scenario names and scripts", ("run", "ex.py"), 2, "scenario script ex.py failed while loading: it called "
         "sys.exit(3)", {"ex.py": SCRIPT_EXIT}),
    Case("scenario names and scripts", ("montecarlo", "ex.py", "--runs", "3"), 2, "it called sys.exit(3)",
         {"ex.py": SCRIPT_EXIT}),
    Case("scenario names and scripts", ("params", "ex.py"), 2, "it called sys.exit(None)",
         {"ex.py": "import sys\nsys.exit()\n"}),
    Case("scenario names and scripts", ("run", "ex.py"), 2, "it raised KeyboardInterrupt",
         {"ex.py": "raise KeyboardInterrupt\n"}),
    Case("scenario names and scripts", ("run", "ex.py"), 2, "ZeroDivisionError", {"ex.py": "1 / 0\n"}),
    Case("scenario names and scripts", ("run", "ex.py"), 2, "ModuleNotFoundError",
         {"ex.py": "import no_such_module_here\n"}),
    Case("scenario names and scripts", ("run", "ex.py"), 2, "ex.py defines no SCENARIO", {"ex.py": "X = 1\n"}),
    Case("scenario names and scripts", ("run", "ex.py"), 1, "the code of ex.py called sys.exit(4) while running",
         {"ex.py": "import dataclasses, sys\nfrom smamuscle import catalog\n"
                   "def build(p):\n    sys.exit(4)\n"
                   "SCENARIO = dataclasses.replace(catalog.load('paper-kalman'), build=build)\n"}),
    # seeds
    Case("seeds", ("run", "paper-kalman", "--seed", "9" * 5000), 2, "seed has 5,000 digits"),
    Case("seeds", ("run", "paper-kalman", "--seed", str(2**128)), 2, "seed 340282366920938463463374607431768211456 "
         "is too large"),
    Case("seeds", ("run", "paper-kalman", "--seed", "-1"), 2, "seed must be >= 0"),
    Case("seeds", ("run", "paper-kalman", "--seed", "1e3"), 2, "expected an integer seed"),
    Case("seeds", ("montecarlo", "paper-kalman", "--runs", "2", "--seed", "x"), 2, "expected an integer seed"),
]


def _write_files(folder: Path, files: dict | None) -> None:
    for name, text in (files or {}).items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(text.encode("utf-8", "surrogateescape"))


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.hostile(c.kind)) for c in CASES],
                         ids=[f"{c.kind.split()[0]}-{' '.join(c.argv)[:40]}" for c in CASES])
def test_the_battery(case, tmp_path, capsys, monkeypatch):
    _write_files(tmp_path, case.files)
    for name, value in (case.env or {}).items():
        monkeypatch.delenv(name, raising=False) if value is None else monkeypatch.setenv(name, value)
    before = set(tmp_path.iterdir())
    assert main(list(case.argv)) == case.code
    err = capsys.readouterr().err
    assert case.says in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert set(tmp_path.iterdir()) == before                       # nothing written, nothing half-written


# --- results before talk: a closed stdout ------------------------------------------------------

def _cli_with_closed_stdout(argv, cwd) -> subprocess.CompletedProcess:
    """Run the CLI with its stdout a pipe whose reader has gone (``| head -0``)."""
    process = subprocess.Popen([sys.executable, "-m", "smamuscle.cli", *argv], cwd=cwd, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    process.stdout.close()
    err = process.stderr.read()
    return subprocess.CompletedProcess(argv, process.wait(timeout=300), None, err)


@pytest.mark.hostile("closed pipes")
@pytest.mark.parametrize("argv", [
    ("montecarlo", "paper-kalman", "--runs", "100", "--json", "x.json", "--plot", "x.png", "--rrd", "x.rrd"),
    ("run", "paper-kalman", "--json", "x.json", "--plot", "x.png", "--rrd", "x.rrd"),
])
def test_a_closed_pipe_costs_no_result_file(argv, tmp_path):
    done = _cli_with_closed_stdout(argv, tmp_path)
    assert done.returncode == 141, done.stderr                     # 128 + SIGPIPE, as a shell pipeline expects
    assert done.stderr == ""
    assert json.loads((tmp_path / "x.json").read_text())["parameters"]["n_units"] == 50
    assert (tmp_path / "x.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "x.rrd").stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json", "x.png", "x.rrd"]   # no temporary left


@pytest.mark.hostile("closed pipes")
@pytest.mark.parametrize("argv", [("params", "paper-kalman", "--json", "x.json"), ("datasheet", "--json", "x.json"),
                                  pytest.param(("calibrate", "--json", "x.json"), marks=pytest.mark.physics)])
def test_tables_write_their_file_before_printing(argv, tmp_path):
    done = _cli_with_closed_stdout(argv, tmp_path)
    assert done.returncode == 141 and done.stderr == ""
    assert json.loads((tmp_path / "x.json").read_text())


@pytest.mark.hostile("closed pipes")
def test_a_reader_that_reads_the_first_line_gets_it(tmp_path):
    """``| head -1``: the first line arrives, the rest of the output goes nowhere, the files are whole."""
    done = subprocess.run(f"{sys.executable} -m smamuscle.cli montecarlo paper-kalman --runs 100 --json x.json "
                          "| head -1; echo ${PIPESTATUS[0]}", shell=True, executable="/bin/bash", cwd=tmp_path,
                          capture_output=True, text=True)
    first, code = done.stdout.splitlines()
    assert first.startswith("paper-kalman: 100 runs") and code in ("0", "141")   # 0: head read before we wrote
    assert json.loads((tmp_path / "x.json").read_text())["runs"] == 100


# --- scenario scripts --------------------------------------------------------------------------

@pytest.mark.hostile("scenario names and scripts")
def test_a_script_outputs_carry_the_script_name(tmp_path, capsys):
    (tmp_path / "heavy.py").write_text("from smamuscle import catalog\n"
                                       "SCENARIO = catalog.load('paper-kalman').with_parameters(n_units=60)\n")
    assert main(["run", "heavy.py", "--json", "r.json"]) == 0
    assert main(["montecarlo", "heavy.py", "--runs", "5", "--json", "m.json"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("heavy.py: seed 0") and "\nheavy.py: 5 runs" in out
    assert json.loads((tmp_path / "r.json").read_text())["scenario"] == "heavy.py"
    assert json.loads((tmp_path / "m.json").read_text())["scenario"] == "heavy.py"


@pytest.mark.hostile("scenario names and scripts")
def test_a_campaign_of_a_script_that_exits_is_refused_naming_it(tmp_path, capsys):
    (tmp_path / "ex.py").write_text(SCRIPT_EXIT)
    (tmp_path / "c.toml").write_text('scenario = "ex.py"\nruns = 2\n')
    assert main(["campaign", str(tmp_path / "c.toml"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "ex.py" in err and "sys.exit(3)" in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


# --- seeds in recordings -----------------------------------------------------------------------

@pytest.mark.hostile("seeds")
def test_a_seed_past_int64_is_kept_in_the_recording(tmp_path, capsys):
    import warnings

    from tests.rrd import read
    seed = 2**64 + 5
    with warnings.catch_warnings(record=True) as caught:          # the old code dropped it with a RerunWarning
        warnings.simplefilter("always")
        assert main(["run", "paper-kalman", "--seed", str(seed), "--steps", "5", "--rrd", "r.rrd"]) == 0
    assert not [w for w in caught if "seed" in str(w.message)]
    assert read(tmp_path / "r.rrd")["/__properties/scenario"]["static"]["seed"] == [[str(seed)]]
    small = tmp_path / "s.rrd"
    assert main(["run", "paper-kalman", "--seed", str(2**63 - 1), "--steps", "5", "--rrd", str(small)]) == 0
    assert read(small)["/__properties/scenario"]["static"]["seed"] == [[str(2**63 - 1)]]


# --- temporaries left by a killed writer -------------------------------------------------------

def _dead_pid() -> int:
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    return int(done.stdout)


@pytest.mark.hostile("killed and interrupted processes")
def test_temporaries_of_a_killed_writer_are_removed_by_the_next_write(tmp_path, capsys):
    dead = _dead_pid()
    stale = [tmp_path / f".r.rrd.{dead}.partial", tmp_path / f".r.json.{dead}.k3j2h1ab.json",
             tmp_path / f".r.png.{dead}.zz9x8c7v.png"]
    for path in stale:
        path.write_bytes(b"half a file")
    alive = tmp_path / f".r.json.{os.getpid()}.inflight.json"       # a live writer's file is left alone
    alive.write_bytes(b"")
    other = tmp_path / ".r.json.notes"                             # not a temporary of ours
    other.write_bytes(b"")
    assert main(["run", "paper-kalman", "--steps", "5", "--rrd", "r.rrd", "--json", "r.json", "--plot", "r.png"]) == 0
    assert not any(p.exists() for p in stale)
    assert alive.exists() and other.exists()
    assert {p.name for p in tmp_path.iterdir() if not p.name.startswith(".")} == {"r.rrd", "r.json", "r.png"}


# --- the README table --------------------------------------------------------------------------

TESTS = Path(__file__).resolve().parents[1]


def hostile_cases() -> Counter:
    """Cases per kind: ``CASES``, and every test marked ``@pytest.mark.hostile(kind)`` in the
    suite, a parametrized one counting its parameter sets (read from the source, not run)."""
    found = Counter(c.kind for c in CASES)
    for path in TESTS.rglob("test_*.py"):
        tree = ast.parse(path.read_text())
        lists = {t.id: node.value for node in tree.body if isinstance(node, ast.Assign)
                 for t in node.targets if isinstance(t, ast.Name)}
        for test in (n for n in tree.body if isinstance(n, ast.FunctionDef)):
            marks = {_mark_name(d): d for d in test.decorator_list if isinstance(d, ast.Call)}
            if "hostile" in marks:
                size = _cases(marks["parametrize"].args[1], lists) if "parametrize" in marks else 1
                found[marks["hostile"].args[0].value] += size
    return found


def _mark_name(decorator: ast.Call) -> str:
    return decorator.func.attr if isinstance(decorator.func, ast.Attribute) else ""


def _cases(values, lists) -> int:
    """The number of parameter sets of a literal list, a module-level one, or a comprehension over one."""
    if isinstance(values, ast.Name):
        return _cases(lists[values.id], lists)
    if isinstance(values, ast.ListComp):
        return _cases(values.generators[0].iter, lists)
    return len(values.elts)


def test_the_readme_table_counts_every_hostile_case():
    """Every kind of hostile input is a row of the README's reliability table with its count."""
    text = README.read_text()
    cases = hostile_cases()
    assert sum(cases.values()) > len(CASES)                           # the marked tests are found too
    for kind, count in cases.items():
        assert re.search(rf"^\| {re.escape(kind)} \| {count} \|", text, re.M), f"README row for {kind!r} ({count})"
    total = re.search(r"^\| \*\*all\*\* \| \*\*(\d+)\*\* \|", text, re.M)
    assert total and int(total.group(1)) == sum(cases.values())
