"""Controller recipes: one row per policy, built the same way on every plant.

A :class:`~smamuscle.scenario.ControllerRecipe` turns the agent model a plant recipe
hands over (the paper's chain, or the calibrated model of a physics rig), the ensemble
size, the scenario's parameters and the per-state output variance r_j of eq 17 into
an (estimator, policy) pair. A new policy costs its class, one row in :data:`RECIPES`
and the catalog rows that use it (:mod:`smamuscle.catalog`).

The controller folds into its model only the faults it is told of
(``controller_knows_faults``): the broadcast loss (A_eff = (1 − q) A + q I) and the
latency (the estimate predicted forward).
"""
from __future__ import annotations

import dataclasses

from . import control, estimate, joint_control, markov, optimal
from .params import Param, Parameters
from .scenario import ControllerRecipe, Estimator, Policy

# --- the controllers' parameters ---------------------------------------------------------

PROCESS_NOISE = Param("process_noise", str, "estimated", "the Kalman prediction's Q: eq 20 with N̂ "
                      "substituted ('estimated') or the conservative bound with N_total ('bound', eq 21 "
                      "corrected)", choices=estimate.PROCESS_NOISE_CHOICES)
#: the Kalman filter's online estimate of an unknown dead fraction
DEAD_ESTIMATE = (
    Param("estimate_dead_fraction", bool, False, "whether the Kalman filter estimates the dead fraction "
          "online: every state of its model gets a dead twin that gives no output (the run JSON and "
          "recordings report the estimate)"),
    Param("dead_fraction_prior_sd", float, 0.2, "the filter's prior standard deviation of the dead "
          "fraction (prior mean 0)", above=0.0, maximum=1.0),
)
VARIANCE_WEIGHT = Param("variance_weight", float, 1.0, "weight w of the predicted multinomial variance in "
                        "the MMSE policy's cost (c A(u) N̂ − y_ref)² + w c Q(u) cᵀ; 0 gives the K-step look-ahead",
                        minimum=0.0, maximum=1e6)
OVERSHOOT_WEIGHT = Param("overshoot_weight", float, 1.0, "beta of the overshoot-aware look-ahead: a miss "
                         "above y_ref costs 1 + beta W steps against 1 below, W the steps before an overshoot "
                         "could be undone; 0 gives the K-step look-ahead", minimum=0.0, maximum=1e6)
MPC_PARAMETERS = (
    Param("mpc_horizon", int, 5, "steps the receding-horizon plan looks ahead (>= K)", unit="control steps",
          minimum=1, maximum=50),
    Param("mpc_variance_weight", float, 0.3, "weight of the predicted output variance in the plan's cost",
          minimum=0.0, maximum=1e6),
    Param("transition_weight", float, 0.0, "cost per unit of broadcast probability (fewer transitions)",
          minimum=0.0, maximum=1e6),
)
KALMAN_PARAMETERS = (PROCESS_NOISE, *DEAD_ESTIMATE)
JOINT_PARAMETERS = (
    Param("co_contraction", float, 0.3, "fraction of each bundle's units the joint controller keeps recruited "
          "at zero angle error: both bundles pull against each other, which makes the angle follow the counts "
          "(it stiffens the joint only with the wires installed low, e.g. joint_pre_strain_percent 0.5: "
          "scenarios/joint_stiffness.py measures)", minimum=0.0,
          maximum=1.0),
    Param("angle_gain_per_deg", float, 0.1, "the joint controller's feedback: fraction of the pulling bundle's "
          "units recruited per degree of angle error (the antagonist stays at co_contraction)", unit="1/deg",
          minimum=0.0, maximum=10.0),
    Param("angle_integral_gain_per_deg", float, 0.03, "the joint controller's integral action while the "
          "reference holds a set-point (a value held for at least the 3-step settling window): fraction of the "
          "pulling bundle's units recruited per degree of angle error and control step, summed since the "
          "set-point began (at most a whole bundle); it pushes through the wires' hysteresis, and a moving "
          "reference (a sine) has none", unit="1/(deg step)",
          minimum=0.0, maximum=1.0),
    Param("angle_integral_band_deg", float, 3.0, "the errors the joint controller's integral sums: those within "
          "this many degrees of the set-point (a larger one is the move, the proportional law's to close; summed "
          "through the wires' heating delay it would wind the integral up)", unit="deg", above=0.0,
          maximum=1e3),
    Param("preview_steps", int, 0, "control steps the joint controller looks ahead on the reference, a "
          "planned trajectory known in advance: its feed-forward and error aim there, which makes up for the "
          "wires' heating delay", unit="control steps", minimum=0, maximum=100),
)


def known_latency(p: Parameters) -> int:
    """The latency the estimator compensates (0 if the plant has none or it is told nothing)."""
    return (p.get("latency_periods") or 0) if p.get("controller_knows_faults", True) else 0


def known_broadcast_loss(p: Parameters) -> float:
    """The broadcast loss the controller's model includes (0 if there is none or it is told nothing)."""
    return (p.get("broadcast_loss") or 0.0) if p.get("controller_knows_faults", True) else 0.0


def dead_aware(p: Parameters, model: markov.AgentModel, unit_output_variance=None):
    """The Kalman filter's model, its r_j (eq 17) and dead-fraction prior sd: ``model`` itself,
    or, with ``estimate_dead_fraction``, ``model`` with dead twins (zero output, zero variance)."""
    if not p.estimate_dead_fraction:
        return model, unit_output_variance, 0.0
    r = None if unit_output_variance is None else tuple(unit_output_variance) + (0.0,) * model.n_states
    return markov.with_dead_units(model), r, p.dead_fraction_prior_sd


def two_state_model(model: markov.AgentModel) -> markov.AgentModel:
    """The two-state (R, C) model with the relaxed and the contracted outputs of ``model``."""
    row = dict(zip(model.state_names, model.force_row))
    return markov.two_state((row["R"], row["C"]))


def _inverse(model: markov.AgentModel, n_units: int, p: Parameters) -> Estimator:
    """The algebraic inverse (eq 6), compensated for a known latency."""
    return estimate.compensating(estimate.PseudoInverse(model, n_units, known_broadcast_loss(p)), known_latency(p))


def _kalman(model: markov.AgentModel, n_units: int, p: Parameters, unit_variance):
    """The Kalman filter (eq 18-20) on ``model`` (with dead twins if asked), latency-compensated,
    and the model it runs on."""
    model, r, dead_sd = dead_aware(p, model, unit_variance)
    kalman = estimate.Kalman(model, n_units, p.process_noise, r, sensor_variance=p.sensor_noise_sd ** 2,
                             broadcast_loss=known_broadcast_loss(p), dead_prior_sd=dead_sd)
    return estimate.compensating(kalman, known_latency(p)), model


def two_state(model, n_units, p, unit_variance) -> tuple[Estimator, Policy]:
    """Policy 1: the two-state model, the algebraic inverse (eq 6), the one-step look-ahead (eq 4-5)."""
    model = two_state_model(model)
    return _inverse(model, n_units, p), control.LookAhead(model, "one-step", known_broadcast_loss(p))


def kalman(model, n_units, p, unit_variance) -> tuple[Estimator, Policy]:
    """Policy 2: the Kalman filter and the K-step look-ahead (eq 26-28)."""
    estimator, model = _kalman(model, n_units, p, unit_variance)
    return estimator, control.LookAhead(model, "K-step", known_broadcast_loss(p))


def mmse(model, n_units, p, unit_variance) -> tuple[Estimator, Policy]:
    """Policy 2 with the variance-aware K-step look-ahead."""
    estimator, model = _kalman(model, n_units, p, unit_variance)
    return estimator, control.MeanSquare(model, p.variance_weight, known_broadcast_loss(p))


def mpc(model, n_units, p, unit_variance) -> tuple[Estimator, Policy]:
    """Policy 2 with the receding-horizon plan."""
    estimator, model = _kalman(model, n_units, p, unit_variance)
    return estimator, control.RecedingHorizon(model, p.mpc_horizon, p.mpc_variance_weight, p.transition_weight,
                                              broadcast_loss=known_broadcast_loss(p))


def cautious(model, n_units, p, unit_variance) -> tuple[Estimator, Policy]:
    """Policy 2 with the overshoot-aware K-step look-ahead."""
    estimator, model = _kalman(model, n_units, p, unit_variance)
    return estimator, control.Cautious(model, p.overshoot_weight, known_broadcast_loss(p))


def exact_optimum(model, n_units, p, unit_variance) -> tuple[Estimator, Policy]:
    """The exact optimum of the two-state plant (value iteration on N_C), on the algebraic inverse."""
    model = two_state_model(model)
    policy = optimal.ExactOptimum(model, n_units)
    policy.solution(p.y_ref)                      # built now: an unreachable band is refused here
    return _inverse(model, n_units, p), policy


def contracted_count_model(model: markov.AgentModel) -> markov.AgentModel:
    """``model`` whose output is 1 in the contracted state C and 0 elsewhere: its K-step
    output (eq 28) is the count of units contracted once the forced steps have run."""
    return dataclasses.replace(model, force_row=tuple(float(s == "C") for s in model.state_names))


def joint(model, n_units, p, unit_variance, *, limb) -> tuple[Estimator, Policy]:
    """The joint's cascade (:mod:`smamuscle.joint_control`): the angle sets each bundle's count
    of contracted units, which the K-step look-ahead (eq 26-28) steers on the Kalman
    filter's prediction (eq 18, Q of eq 20) of that bundle. A known broadcast loss is folded
    in; a latency is not compensated (the cascade has no model of the angle's motion)."""
    counting = contracted_count_model(model)
    q = known_broadcast_loss(p)
    bundle = estimate.Kalman(counting, n_units, "estimated", broadcast_loss=q)     # predictions only: Q, not R
    policy = joint_control.JointPolicy(control.LookAhead(counting, "K-step", q), n_units, limb, max(model.force_row),
                                       p.co_contraction, p.angle_gain_per_deg, p.preview_steps,
                                       p.angle_integral_gain_per_deg, p.angle_integral_band_deg)
    return joint_control.JointEstimator(bundle), policy


#: name -> recipe
RECIPES = {recipe.name: recipe for recipe in (
    ControllerRecipe("two-state", (), two_state),
    ControllerRecipe("kalman", KALMAN_PARAMETERS, kalman),
    ControllerRecipe("mmse", (*KALMAN_PARAMETERS, VARIANCE_WEIGHT), mmse),
    ControllerRecipe("mpc", (*KALMAN_PARAMETERS, *MPC_PARAMETERS), mpc),
    ControllerRecipe("cautious", (*KALMAN_PARAMETERS, OVERSHOOT_WEIGHT), cautious),
    ControllerRecipe("dp", (), exact_optimum),
    ControllerRecipe("joint", JOINT_PARAMETERS, joint, needs_limb=True),
)}
