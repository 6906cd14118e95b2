"""20 % dead units on paper-kalman: 10 of the 50 units give no force; their FSM still runs.

The controller is not told. Expected (README fault table): at least 98 % of runs settle
within the horizon, and the median settling step is at most twice the fault-free one.

    smamuscle montecarlo scenarios/faults/dead_units.py --runs 2000
"""
from smamuscle import catalog

SCENARIO = catalog.load("paper-kalman").with_parameters(dead_fraction=0.2)
