"""10 % broadcast loss on paper-kalman: each unit misses a broadcast with probability 0.1
and keeps its state.

The controller knows the loss (``controller_knows_faults``, the default) and folds it into
its model, A_eff = 0.9 A + 0.1 I. Expected: at least 98 % of runs settle, median at most
twice the fault-free one.

    smamuscle montecarlo scenarios/faults/broadcast_loss.py --runs 2000
"""
from smamuscle import catalog

SCENARIO = catalog.load("paper-kalman").with_parameters(broadcast_loss=0.1)
