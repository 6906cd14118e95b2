"""Heaters stuck on in 10 % of the wires of sma-kalman: 5 of 50 wires are heated and held
hot whatever their state machine says; the controller is not told.

Expected: those 5 wires always pull (about 8 N of the 47.8 N reference), and the controller
recruits fewer of the others: at most 2 % of runs fail to settle.

    smamuscle montecarlo scenarios/faults/stuck_heaters.py --runs 500
"""
from smamuscle import catalog

SCENARIO = catalog.load("sma-kalman").with_parameters(stuck_on_fraction=0.1)
