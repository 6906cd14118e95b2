"""The convergence study backs each scene's default physics step (smamuscle.physics.convergence):
under both of its patterns, units switching at random and every unit switching at once."""
import numpy as np
import pytest

from smamuscle.physics import convergence
from smamuscle.physics.rigs import RIGS, rig_parameters
from smamuscle.plant import MarkovPlant, run_seeds


def test_the_together_pattern_switches_every_unit_at_once():
    model, period = convergence.AGENT_MODEL, convergence.TOGETHER_PERIODS
    plant = MarkovPlant(model, convergence.N_UNITS)
    plant.reset(run_seeds(convergence.SEED, [0]))
    heated = []
    for command in convergence.schedule("together"):
        plant.advance(command[None])
        states = plant.unit_states()[0]
        assert np.all(states == states[0]), states                  # one state for every unit
        heated.append(bool(model.heater_mask[states[0]]))
    expected = [(k // period) % 2 == 0 for k in range(convergence.N_PERIODS)]
    assert heated == expected and sum(heated) == convergence.N_PERIODS // 2


def test_the_random_pattern_is_the_seeded_draw():
    commands = convergence.schedule("random")
    assert commands.shape == (convergence.N_PERIODS, 2) and np.all((commands >= 0) & (commands <= 0.6))
    np.testing.assert_array_equal(commands, convergence.schedule("random"))


@pytest.mark.physics
@pytest.mark.slow
@pytest.mark.parametrize("scene", list(RIGS))
def test_default_step_is_the_largest_that_converges_under_both_patterns(scene):
    rows = convergence.study(scene)
    default = rig_parameters(scene).physics_step_s
    table = "\n".join(convergence.row_line(row, convergence.stable_limit_s(scene)) for row in rows)
    assert convergence.chosen_step_s(rows) == default, table
    for pattern in convergence.PATTERNS:
        assert convergence.chosen_step_s(rows, pattern) >= default, table
    assert all(row["passes"] for row in rows if row["physics_step_s"] <= default), table


def _row(step_s, **shares):
    """A study row at ``step_s`` whose patterns deviate by these shares of the tolerance."""
    patterns = {p: {"worst": share, "of_tolerance": share, "passes": share <= 1.0, "period": 0, "failure": None}
                for p, share in shares.items()}
    return {"scene": "isometric", "physics_step_s": step_s, "unit": "N", "patterns": patterns,
            "passes": all(v["passes"] for v in patterns.values())}


def test_the_default_keeps_the_tolerance_margin_in_hand():
    """A step that passes but uses more than TOLERANCE_MARGIN of the tolerance is not chosen,
    nor anything past it; the summary names the margin it is past."""
    assert convergence.TOLERANCE_MARGIN == 0.8
    rows = [_row(0.005, random=0.2, together=0.3), _row(0.01, random=0.4, together=0.79),
            _row(0.02, random=0.5, together=0.98), _row(0.05, random=0.6, together=0.7)]
    assert convergence.chosen_step_s(rows) == 0.01
    assert convergence.chosen_step_s(rows, "random") == 0.05
    assert rows[2]["passes"]                                         # within the tolerance, past the margin
    line = convergence.summary_line("isometric", rows, float("inf"))
    assert "| 10 ms |" in line and "20 ms: together 0.98 N (98 %, past the 80 % margin)" in line, line
