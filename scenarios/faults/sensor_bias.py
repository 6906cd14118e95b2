"""A sensor bias of 1 % of full scale (0.5 unit forces of 50) on paper-kalman, unknown to
the controller.

The controller settles the *measurement* on y_ref, so the true output sits near
y_ref − 0.5, 1.7 % below the reference, inside the 2 % band. Expected: at least 98 % of
runs settle, median at most twice the fault-free one.

    smamuscle montecarlo scenarios/faults/sensor_bias.py --runs 2000
"""
from smamuscle import catalog

SCENARIO = catalog.load("paper-kalman").with_parameters(sensor_bias=0.5)
