"""The air around the sma-kalman bundle warms by 15 K at control step 5 (4 s in), which
slows cooling; the controller is not told.

Expected: the cold wires' force falls by their thermal expansion, gradually, and the loop
still settles: at most 2 % of runs fail to settle.

    smamuscle montecarlo scenarios/faults/ambient_step.py --runs 500
"""
from smamuscle import catalog

SCENARIO = catalog.load("sma-kalman").with_parameters(ambient_step_C=15.0, ambient_step_at=5)
