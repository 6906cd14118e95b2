"""20 % dead units on paper-kalman, estimated online: the Kalman filter's model gives every
state a dead twin (``estimate_dead_fraction``), so it learns the dead count from the force
the recruited units fail to give, and its policy recruits the working units only.

Expected: every run settles, at least as fast on average as without the estimate; the
estimate lies between the prior (0) and the truth (0.2). The run JSON reports it as
``dead_fraction_estimate``, recordings as ``filter/dead_fraction``.

    smamuscle montecarlo scenarios/faults/dead_units_estimated.py --runs 2000
"""
from smamuscle import catalog

SCENARIO = catalog.load("paper-kalman").with_parameters(dead_fraction=0.2, estimate_dead_fraction=True)
