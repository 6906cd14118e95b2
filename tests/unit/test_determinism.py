import io
import sys

import numpy as np
import pytest

from smamuscle import catalog
from smamuscle.montecarlo import montecarlo
from smamuscle.simulate import simulate

FIELDS = ("y", "counts", "estimates", "broadcast")


@pytest.mark.parametrize("name", ["paper-two-state", "paper-kalman"])
def test_same_seed_gives_bit_identical_traces(name):
    sc = catalog.load(name)
    a, b = simulate(sc, seed=7, runs=range(5)), simulate(sc, seed=7, runs=range(5))
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    c = simulate(sc, seed=8, runs=range(5))
    assert not np.array_equal(a.y, c.y)


@pytest.mark.parametrize("name", ["paper-two-state", "paper-kalman"])
def test_run_k_is_the_same_alone_or_in_any_batch(name):
    sc = catalog.load(name)
    batch = simulate(sc, seed=3, runs=range(12))
    for k in (0, 5, 11):
        alone = simulate(sc, seed=3, runs=[k])
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(alone, f)[:, 0], getattr(batch, f)[:, k])


def test_montecarlo_is_independent_of_batch_size():
    sc = catalog.load("paper-kalman")
    whole = montecarlo(sc, 60, seed=11, batch_size=60).settling_steps.tolist()
    for batch_size in (1, 7, 25):
        assert montecarlo(sc, 60, seed=11, batch_size=batch_size).settling_steps.tolist() == whole
    traces = simulate(sc, seed=11, runs=range(60))
    assert traces.settling_step().tolist() == whole


def test_aggregate_mode_is_batch_invariant_too():
    sc = catalog.load("paper-two-state").with_parameters(plant_mode="aggregate")
    assert sc.setup().plant.mode == "aggregate"
    batch = simulate(sc, seed=2, runs=range(6))
    alone = simulate(sc, seed=2, runs=[4])
    np.testing.assert_array_equal(alone.y[:, 0], batch.y[:, 4])


class _Terminal(io.StringIO):
    """A stderr that says it is a terminal, to see the progress bar."""

    def isatty(self):
        return True


def test_montecarlo_progress_goes_to_a_terminal_stderr_only_and_changes_nothing(capsys, monkeypatch):
    sc = catalog.load("paper-kalman")
    quiet = montecarlo(sc, 40, seed=3, batch_size=20).settling_steps.tolist()
    assert montecarlo(sc, 40, seed=3, batch_size=20, progress=True).settling_steps.tolist() == quiet
    assert capsys.readouterr() == ("", "")                 # stderr is not a terminal: nothing shown
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    assert montecarlo(sc, 40, seed=3, batch_size=20, progress=True).settling_steps.tolist() == quiet
    shown = terminal.getvalue()
    assert "/40 [" in shown and "runs" in shown and capsys.readouterr().out == ""     # a bar with ETA


def test_per_agent_threads_change_nothing():
    """2^18 agents are split across threads; one thread gives the same bits."""
    sc = catalog.load("paper-kalman").with_parameters(n_units=2**18, y_ref=0.6 * 2**18)
    one, two = (simulate(sc.with_parameters(n_threads=k), seed=5, runs=[0], n_steps=8) for k in (1, 2))
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(one, f), getattr(two, f))


def test_aggregate_mode_is_the_same_alone_or_in_a_batch_at_a_billion_units():
    sc = catalog.load("paper-kalman").with_parameters(n_units=10**9, y_ref=6e8, plant_mode="aggregate")
    batch = simulate(sc, seed=2, runs=range(6), n_steps=12)
    alone = simulate(sc, seed=2, runs=[4], n_steps=12)
    np.testing.assert_array_equal(batch.counts[:, 4], alone.counts[:, 0])
