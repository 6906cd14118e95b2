"""10 % dropout on paper-kalman: a missing sample arrives as NaN and the Kalman filter
predicts through it (eq 18 without eq 19).

Expected: at least 98 % of runs settle, median at most twice the fault-free one.

    smamuscle montecarlo scenarios/faults/dropout.py --runs 2000
"""
from smamuscle import catalog

SCENARIO = catalog.load("paper-kalman").with_parameters(dropout=0.1)
