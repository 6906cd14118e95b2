"""The paper's experiment (Odhner & Asada 2009, Sec. V) on its own abstract plant.

The plant is the six-state refractory Markov chain of eq 24-25 (:class:`MarkovPlant`);
plant and estimator start with every unit relaxed; by default N_total = 50, y_ref = 30
and no measurement noise. Policy 1 (``paper-two-state``) uses the two-state model, the
algebraic inverse (eq 6) and the one-step look-ahead (eq 4-5); policy 2
(``paper-kalman``) the six-state model, the Kalman filter (eq 18-20) and the K-step
look-ahead (eq 26-28). Neither imports MuJoCo.
"""
from __future__ import annotations

from . import control, estimate, markov, optimal, reference
from .params import Param, Parameters
from .plant import PLANT_MODES, MarkovPlant, Sensor
from .scenario import (
    DEAD_ESTIMATE,
    LATENCY_PERIODS,
    MPC_PARAMETERS,
    N_UNITS,
    OVERSHOOT_WEIGHT,
    PROCESS_NOISE,
    SENSOR_FAULTS,
    SENSOR_NOISE_SD,
    UNIT_FAULTS,
    VARIANCE_WEIGHT,
    Y_REF,
    Scenario,
    Setup,
    check_reachable,
    dead_aware,
    known_broadcast_loss,
    known_latency,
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
TWO_STATE_PARAMETERS = Parameters((N_UNITS, Y_REF, SENSOR_NOISE_SD, PLANT_MODE, *FAULTS, N_THREADS))
KALMAN_PARAMETERS = Parameters((N_UNITS, Y_REF, SENSOR_NOISE_SD, PROCESS_NOISE, PLANT_MODE, *FAULTS,
                                *DEAD_ESTIMATE, N_THREADS))


def _plant(p: Parameters) -> MarkovPlant:
    plant_model = markov.refractory()
    check_reachable(p, plant_model.force_row)
    return MarkovPlant(plant_model, p.n_units, p.plant_mode, sensor(p, p.latency_periods),
                       dead_fraction=p.dead_fraction, broadcast_loss=p.broadcast_loss, n_threads=p.n_threads)


MMSE_PARAMETERS = Parameters((*KALMAN_PARAMETERS.specs, VARIANCE_WEIGHT))
CAUTIOUS_PARAMETERS = Parameters((*KALMAN_PARAMETERS.specs, OVERSHOOT_WEIGHT))
MPC_SCENARIO_PARAMETERS = Parameters((*KALMAN_PARAMETERS.specs, *MPC_PARAMETERS))
#: the two-state plant of the exact optimum: no sensor faults (with no noise, the output reveals N_C)
TWO_STATE_PLANT_PARAMETERS = Parameters((N_UNITS.replace(maximum=optimal.MAX_UNITS), Y_REF, SENSOR_NOISE_SD,
                                         PLANT_MODE, N_THREADS))


def build_two_state(p: Parameters) -> Setup:
    model = markov.two_state()
    inverse = estimate.compensating(estimate.PseudoInverse(model, p.n_units, known_broadcast_loss(p)),
                                    known_latency(p, p.latency_periods))
    return Setup(_plant(p), inverse,
                 control.LookAhead(model, "one-step", known_broadcast_loss(p)), reference.Constant(p.y_ref),
                 N_STEPS, MONTECARLO_STEPS)


def build_kalman(p: Parameters) -> Setup:
    model, _, dead_sd = dead_aware(p, markov.refractory())
    kalman = estimate.Kalman(model, p.n_units, p.process_noise, sensor_variance=p.sensor_noise_sd ** 2,
                             broadcast_loss=known_broadcast_loss(p), dead_prior_sd=dead_sd)
    kalman = estimate.compensating(kalman, known_latency(p, p.latency_periods))
    return Setup(_plant(p), kalman, control.LookAhead(model, "K-step", known_broadcast_loss(p)),
                 reference.Constant(p.y_ref), N_STEPS, MONTECARLO_STEPS)


def build_mmse(p: Parameters) -> Setup:
    """Policy 2 with the variance-aware K-step look-ahead in place of the K-step one."""
    setup = build_kalman(p)
    policy = control.MeanSquare(setup.estimator.model, p.variance_weight, known_broadcast_loss(p))
    return Setup(setup.plant, setup.estimator, policy, setup.reference, N_STEPS, MONTECARLO_STEPS)


def build_cautious(p: Parameters) -> Setup:
    """Policy 2 with the overshoot-aware K-step look-ahead in place of the K-step one."""
    setup = build_kalman(p)
    policy = control.Cautious(setup.estimator.model, p.overshoot_weight, known_broadcast_loss(p))
    return Setup(setup.plant, setup.estimator, policy, setup.reference, N_STEPS, MONTECARLO_STEPS)


def cautious_scenario() -> Scenario:
    return Scenario("paper-cautious", "policy 2 with the overshoot-aware K-step look-ahead: while the units just "
                    "switched on could not be switched off, it aims at the quantile of the settled output that "
                    "costs least, below y_ref, on the six-state Markov plant", CAUTIOUS_PARAMETERS, build_cautious)


def build_mpc(p: Parameters) -> Setup:
    """Policy 2 with the receding-horizon plan in place of the K-step look-ahead."""
    setup = build_kalman(p)
    policy = control.RecedingHorizon(setup.estimator.model, p.mpc_horizon, p.mpc_variance_weight,
                                     p.transition_weight, broadcast_loss=known_broadcast_loss(p))
    return Setup(setup.plant, setup.estimator, policy, setup.reference, N_STEPS, MONTECARLO_STEPS)


def mpc_scenario() -> Scenario:
    return Scenario("paper-mpc", "policy 2 with receding-horizon stochastic MPC: the first broadcast searched on "
                    "a grid, then the K-step look-ahead on the predicted means, costing the settled output's "
                    "squared error and variance over the horizon, on the six-state Markov plant",
                    MPC_SCENARIO_PARAMETERS, build_mpc)


def _two_state_plant(p: Parameters) -> MarkovPlant:
    model = markov.two_state()
    check_reachable(p, model.force_row)
    return MarkovPlant(model, p.n_units, p.plant_mode, Sensor(p.sensor_noise_sd), n_threads=p.n_threads)


def build_two_state_onestep(p: Parameters) -> Setup:
    model = markov.two_state()
    return Setup(_two_state_plant(p), estimate.PseudoInverse(model, p.n_units), control.LookAhead(model, "one-step"),
                 reference.Constant(p.y_ref), N_STEPS, MONTECARLO_STEPS)


def build_two_state_dp(p: Parameters) -> Setup:
    model = markov.two_state()
    policy = optimal.ExactOptimum(model, p.n_units)
    policy.solution(p.y_ref)                      # built now: an unreachable band is refused here
    return Setup(_two_state_plant(p), estimate.PseudoInverse(model, p.n_units), policy,
                 reference.Constant(p.y_ref), N_STEPS, MONTECARLO_STEPS)


def mmse_scenario() -> Scenario:
    return Scenario("paper-mmse", "policy 2 with the variance-aware K-step look-ahead: the broadcast minimising "
                    "E[(y(t+K) − y_ref)²], the squared mean error plus the multinomial variance (eq 15), on the "
                    "six-state Markov plant", MMSE_PARAMETERS, build_mmse)


def two_state_onestep_scenario() -> Scenario:
    return Scenario("two-state-onestep", "policy 1 (algebraic inverse, one-step look-ahead) on a plant of N equal "
                    "two-state units, whose output reveals N_C", TWO_STATE_PLANT_PARAMETERS, build_two_state_onestep)


def two_state_dp_scenario() -> Scenario:
    return Scenario("two-state-dp", "the exact optimum on a plant of N equal two-state units: value iteration on "
                    "N_C minimises the expected settling step (without sensor noise, a bound no policy beats there)",
                    TWO_STATE_PLANT_PARAMETERS, build_two_state_dp)


def two_state_scenario() -> Scenario:
    return Scenario("paper-two-state", "Odhner & Asada 2009, Sec. V, policy 1: two-state model, algebraic "
                    "inverse (eq 6), one-step look-ahead (eq 4-5), on the six-state Markov plant",
                    TWO_STATE_PARAMETERS, build_two_state)


def kalman_scenario() -> Scenario:
    return Scenario("paper-kalman", "Odhner & Asada 2009, Sec. V, policy 2: six-state model, Kalman filter "
                    "(eq 18-20), K-step look-ahead (eq 26-28), on the six-state Markov plant",
                    KALMAN_PARAMETERS, build_kalman)
