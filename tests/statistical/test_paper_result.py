"""The paper's Sec. V result on its own Markov plant: policy 2 settles sooner, with a thinner tail.

Seeded; the comparisons use the standard error of each sample mean and the binomial
standard error of the fraction of runs beyond a tail step.
"""
import numpy as np

from smamuscle import catalog
from smamuscle.montecarlo import montecarlo

RUNS, Z = 2000, 4.5


def _steps(name):
    steps = montecarlo(catalog.load(name), RUNS, seed=12).settling_steps
    assert np.all(steps >= 0), "every run settles within the Monte Carlo horizon"
    return steps


def test_kalman_k_step_settles_sooner_with_a_thinner_tail():
    two, kalman = _steps("paper-two-state"), _steps("paper-kalman")
    se = np.sqrt(two.var(ddof=1) / RUNS + kalman.var(ddof=1) / RUNS)
    assert two.mean() - kalman.mean() > Z * se, (two.mean(), kalman.mean(), se)
    assert np.median(kalman) < np.median(two)
    tail = np.percentile(two, 90)                      # policy 1's own p90
    p_two, p_kalman = (np.mean(s > tail) for s in (two, kalman))
    se_tail = np.sqrt(p_two * (1 - p_two) / RUNS + p_kalman * (1 - p_kalman) / RUNS)
    assert p_two - p_kalman > Z * se_tail, (p_two, p_kalman, se_tail)
