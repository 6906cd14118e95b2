"""Every fault's scenario script in scenarios/faults/ does what its docstring says (issue 10).

Each script sets its fault on a registered scenario; each test below checks the behaviour
the script states. A script without a test here fails ``test_every_fault_script_is_tested``.
Seeded Monte Carlo; the paper goal (≥ 98 % settle, median ≤ 2 × fault-free) is the issue's.
"""
import functools
from pathlib import Path

import numpy as np
import pytest

from smamuscle import catalog
from smamuscle.montecarlo import montecarlo
from smamuscle.simulate import simulate

FAULTS = Path(__file__).resolve().parents[2] / "scenarios" / "faults"
PAPER_GOAL = ("dead_units", "broadcast_loss", "dropout", "latency", "sensor_bias", "sensor_drift")
PHYSICS_SETTLE = ("stuck_heaters", "ambient_step")
OTHERS = ("dead_units_estimated", "load_step")


def _script(name: str):
    return catalog.load(str(FAULTS / f"{name}.py"))


@functools.cache
def _montecarlo(name: str, runs: int):
    scenario = catalog.load(name) if name in catalog.names() else _script(name)
    return montecarlo(scenario, runs, seed=0)


@pytest.mark.physics
def test_every_fault_script_is_tested_and_sets_a_fault():
    scripts = {p.stem for p in FAULTS.glob("*.py")}
    assert scripts == set(PAPER_GOAL + PHYSICS_SETTLE + OTHERS)
    for name in scripts:
        scenario = _script(name)
        assert scenario.parameters.changed(), name
        assert "Expected" in Path(FAULTS / f"{name}.py").read_text(), name


@pytest.mark.parametrize("name", PAPER_GOAL)
def test_paper_faults_keep_the_goal(name):
    """Issue 10's goal on paper-kalman, 2,000 runs: ≥ 98 % settle within the horizon and the
    median is at most twice the fault-free median."""
    clean = _montecarlo("paper-kalman", 2000).settling_statistics
    faulty = _montecarlo(name, 2000).settling_statistics
    assert faulty["unsettled"] <= 0.02 * 2000 and faulty["median"] <= 2 * clean["median"], (clean, faulty)


@pytest.mark.parametrize("name", PHYSICS_SETTLE)
@pytest.mark.physics
def test_physics_faults_still_settle(name):
    assert _montecarlo(name, 100).settling_statistics["unsettled"] <= 2


def test_an_estimated_dead_fraction_settles_faster_and_lies_between_prior_and_truth():
    """With the dead twins the filter's estimate is a posterior mean between the prior (0) and
    the truth (0.2), and knowing it helps: the mean settling step is not worse than blind
    (the difference of two means of 2,000 runs, sd ≈ 2.5 each, has se ≈ 0.08)."""
    aware, blind = _montecarlo("dead_units_estimated", 2000), _montecarlo("dead_units", 2000)
    assert aware.settling_statistics["unsettled"] == 0
    assert aware.settling_statistics["mean"] < blind.settling_statistics["mean"] + 3 * 0.08
    d = aware.dead_fraction_statistics
    assert 0.05 < d["mean"] < 0.2 + 3 * d["sd"] / np.sqrt(2000), d
    healthy = _montecarlo("paper-kalman", 2000).dead_fraction_statistics
    assert healthy is None                                      # not estimated unless asked


def test_a_healthy_ensemble_is_estimated_nearly_healthy():
    trace = simulate(catalog.load("paper-kalman").with_parameters(estimate_dead_fraction=True), seed=0,
                     runs=range(100), n_steps=40)
    assert trace.dead_fraction.shape == (40, 100)
    assert trace.dead_fraction[-1].mean() < 0.06 and trace.dead_fraction.min() >= 0.0


@pytest.mark.physics
def test_a_load_step_sags_the_lift_and_the_controller_wins_it_back():
    """+1 kg at step 60 (runs 0-7, seed 0): one period later the lift is lower than without
    the weight, and the staircase's RMS error stays within 25 % of the fault-free one."""
    runs = range(8)
    loaded = simulate(_script("load_step"), seed=0, runs=runs)
    clean = simulate(catalog.load("sma-isotonic-staircase"), seed=0, runs=runs)
    np.testing.assert_array_equal(loaded.true_output[:61], clean.true_output[:61])     # nothing before
    assert (loaded.true_output[61] - clean.true_output[61]).mean() < -0.05
    assert loaded.rms_error().mean() < 1.25 * clean.rms_error().mean()
