"""A Monte Carlo on worker processes is the Monte Carlo of this process, run for run."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import smamuscle.montecarlo
from smamuscle import campaign, catalog, scenario
from smamuscle import campaign_executors as executors
from smamuscle.cli import main
from smamuscle.montecarlo import block_runs, montecarlo

ROOT = Path(__file__).resolve().parents[2]


def _same(a, b):
    for name in ("settling_steps", "overshoots", "rms_errors"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.wear.keys() == b.wear.keys()
    for name in a.wear:
        np.testing.assert_array_equal(a.wear[name], b.wear[name])


@pytest.mark.parametrize("source", ["sma-kalman", str(ROOT / "scenarios" / "faults" / "stuck_heaters.py")])
def test_runs_on_worker_processes_are_the_runs_of_this_process(source):
    sc = catalog.load(source).with_parameters(n_units=12, y_ref=10.0)
    here = montecarlo(sc, 6, seed=3, batch_size=6, n_steps=12)
    pool = executors.Processes(2)
    try:
        there = montecarlo(sc, 6, seed=3, batch_size=2, n_steps=12, run_blocks=campaign.montecarlo_blocks(pool))
    finally:
        pool.close()
    _same(here, there)


def test_a_scenario_composed_or_given_another_build_in_python_stays_in_this_process():
    sc = catalog.load("sma-kalman")
    composed = scenario.Scenario(sc.name, sc.description, sc.parameters, sc.build)
    rebuilt = dataclasses.replace(sc, build=lambda p: sc.build(p.with_values(y_ref=14.0)))
    assert sc.with_parameters(n_units=60).source == "sma-kalman"
    for other in (composed, rebuilt):
        assert other.source is None and campaign.montecarlo_workers(other, 1000, cores=2) == 1
        with pytest.raises(ValueError, match="given another build in Python: run it in this process"):
            montecarlo(other, 2, n_steps=2, run_blocks=campaign.montecarlo_blocks(executors.InProcess()))


def test_the_cli_gives_the_same_numbers_on_any_number_of_workers(tmp_path):
    reports = []
    for workers in (1, 2):
        report = tmp_path / f"workers-{workers}.json"
        assert main(["montecarlo", "sma-kalman", "--runs", "5", "--steps", "10", "--set", "n_units=12",
                     "--set", "y_ref=10", "--workers", str(workers), "--json", str(report)]) == 0
        reports.append(json.loads(report.read_text()))
    for report in reports:
        report.pop("wall_time_s")
    assert reports[0] == reports[1]


def test_a_physics_scenario_takes_a_worker_per_core_of_64_runs_and_the_paper_none():
    kalman, paper = catalog.load("sma-kalman"), catalog.load("paper-kalman")
    assert [campaign.montecarlo_workers(kalman, runs, cores=2) for runs in (1, 127, 128, 1000)] == [1, 1, 2, 2]
    assert campaign.montecarlo_workers(paper, 10_000, cores=2) == 1
    assert catalog.load("sma-kalman").source == "sma-kalman"
    script = ROOT / "scenarios" / "faults" / "stuck_heaters.py"
    assert catalog.load(str(script)).source == str(script.resolve())


def test_a_physics_block_holds_ten_thousand_wires_a_thread(monkeypatch):
    """The default block: 10,000 wires for each thread of a physics plant (its arrays stay in
    cache), but at least a shard's 64 runs, and 10,000 runs of any other; a worker's block
    counts its own threads."""
    joint, bench = (catalog.load(name).setup().plant for name in ("sma-joint-step", "sma-kalman"))
    assert (joint.wires_per_run, joint.n_threads, bench.wires_per_run) == (100, 2, 50)
    assert block_runs(joint) == 200 and block_runs(joint, 1) == 100 and block_runs(bench, 3) == 600
    assert block_runs(catalog.load("paper-kalman").setup().plant) == 10_000
    big = catalog.load("sma-kalman").with_parameters(n_units=400).setup().plant
    assert block_runs(big, 1) == 64 and block_runs(big) == 128             # a shard a thread: 64 runs at least
    asked = {}
    monkeypatch.setattr(executors, "cores", lambda: 2)
    monkeypatch.setattr(executors, "Processes", lambda workers: executors.InProcess())
    monkeypatch.setattr(smamuscle.montecarlo, "montecarlo", lambda sc, runs, **options: asked.update(options))
    campaign.montecarlo_on_workers(catalog.load("sma-joint-step"), 1000, workers=2)
    assert asked["batch_size"] == 100                    # one thread a worker: 100 joint runs a block
