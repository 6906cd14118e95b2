"""A drifting sensor on paper-kalman: the offset grows by 0.01 % of full scale (0.005 unit
forces) every control step, unknown to the controller.

Expected: the drift is small over a settling time, so at least 98 % of runs settle and the
median is at most twice the fault-free one.

    smamuscle montecarlo scenarios/faults/sensor_drift.py --runs 2000
"""
from smamuscle import catalog

SCENARIO = catalog.load("paper-kalman").with_parameters(sensor_drift_per_step=0.005)
