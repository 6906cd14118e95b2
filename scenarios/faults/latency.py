"""A one-period measurement latency on paper-kalman: the controller sees the force of the
previous control period.

The controller knows the latency and predicts its estimate forward through the broadcast
sent since. Expected: at least 98 % of runs settle, median at most twice the fault-free
one. Told nothing (``--set controller_knows_faults=false``), the loop oscillates.

    smamuscle montecarlo scenarios/faults/latency.py --runs 2000
"""
from smamuscle import catalog

SCENARIO = catalog.load("paper-kalman").with_parameters(latency_periods=1)
