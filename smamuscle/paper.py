"""The paper's plants (Odhner & Asada 2009, Sec. V): abstract Markov ensembles, no MuJoCo.

:data:`REFRACTORY` is the six-state refractory chain of eq 24-25 (:class:`MarkovPlant`),
with every fault a scenario can inject; plant and estimator start with every unit
relaxed; by default N_total = 50, y_ref = 30 and no measurement noise. Its controller is
given the same chain, so policy 2 (``paper-kalman``: Kalman filter, K-step look-ahead)
knows the plant, and policy 1 (``paper-two-state``) its two-state reduction.
:data:`TWO_STATE` is a plant of N equal two-state units (eq 22-23), whose output reveals
N_C: the exact optimum's home. The scenarios themselves are rows of :mod:`smamuscle.catalog`.
"""
from __future__ import annotations

from . import markov, optimal
from .params import Param, Parameters
from .plant import PLANT_MODES, MarkovPlant, Sensor
from .scenario import (
    LATENCY_PERIODS,
    N_UNITS,
    SENSOR_FAULTS,
    SENSOR_NOISE_SD,
    UNIT_FAULTS,
    Y_REF,
    PlantBuild,
    PlantRecipe,
    check_reachable,
    sensor,
)

PLANT_MODE = Param("plant_mode", str, "per-agent", "how the plant moves its units: each with its own "
                   "stream ('per-agent') or only the counts, one multinomial per state ('aggregate')",
                   choices=PLANT_MODES)
N_THREADS = Param("n_threads", int, 2, "threads that move the agents in per-agent mode, for large "
                  "ensembles (results do not depend on it)", minimum=1, maximum=64)
#: horizons: one run (a figure), and a Monte Carlo, whose settled runs retire early
N_STEPS, MONTECARLO_STEPS = 60, 1000
FAULTS = (*SENSOR_FAULTS, LATENCY_PERIODS, *UNIT_FAULTS)


def _refractory(p: Parameters) -> PlantBuild:
    model = markov.refractory()
    check_reachable(p, model.force_row)
    plant = MarkovPlant(model, p.n_units, p.plant_mode, sensor(p, p.latency_periods), dead_fraction=p.dead_fraction,
                        broadcast_loss=p.broadcast_loss, n_threads=p.n_threads)
    return PlantBuild(plant, model)


def _two_state(p: Parameters) -> PlantBuild:
    model = markov.two_state()
    check_reachable(p, model.force_row)
    return PlantBuild(MarkovPlant(model, p.n_units, p.plant_mode, Sensor(p.sensor_noise_sd), n_threads=p.n_threads),
                      model)


REFRACTORY = PlantRecipe("refractory", (N_UNITS, SENSOR_NOISE_SD, PLANT_MODE, *FAULTS, N_THREADS), Y_REF,
                         _refractory, N_STEPS, MONTECARLO_STEPS)
#: no sensor faults: with no noise, the output reveals N_C (what the exact optimum needs)
TWO_STATE = PlantRecipe("two-state", (N_UNITS.replace(maximum=optimal.MAX_UNITS), SENSOR_NOISE_SD, PLANT_MODE,
                                      N_THREADS), Y_REF, _two_state, N_STEPS, MONTECARLO_STEPS)
