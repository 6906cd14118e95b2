"""A kilogram more on the 3 kg hanging load of sma-isotonic-staircase, at control step 60
(the middle of the third level of the staircase); the controller is not told.

Expected: the lift sags when the weight lands (by about 0.15 mm one period later, seed 0,
runs 0-7), and the controller recruits more wires to win it back: the staircase's RMS
error stays within 25 % of the fault-free one (0.25 mm here against 0.30 mm: the heavier
load even damps the upward overshoot of the later levels).

    smamuscle run scenarios/faults/load_step.py --rrd load_step.rrd
"""
from smamuscle import catalog

SCENARIO = catalog.load("sma-isotonic-staircase").with_parameters(load_step_kg=1.0, load_step_at=60)
