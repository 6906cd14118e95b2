"""Scenarios: typed parameters, and how a plant, a controller and a reference are built from them.

A :class:`Scenario` is a name, a description, a frozen :class:`~smamuscle.params.Parameters`
set and a ``build`` function that turns those parameters into a :class:`Setup` (the
plant, estimator, policy and reference of one closed-loop experiment). Changing a
parameter (``Scenario.with_parameters``, the CLI's ``--set``) changes everything built
from it together: ``n_units`` sizes the plant, the estimator and the policy at once.

Scenarios are found by name in :mod:`smamuscle.catalog`; a scenario script is any
Python file that defines a module-level ``SCENARIO``, for example::

    from smamuscle import catalog
    SCENARIO = catalog.load("paper-kalman").with_parameters(n_units=200, y_ref=120)
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from . import markov
from .params import Param, ParameterError, Parameters
from .plant import Sensor


@dataclass(frozen=True)
class Setup:
    """Everything one closed-loop experiment runs, built from a scenario's parameters.

    ``n_steps`` is the default horizon of a single run, ``montecarlo_steps`` that of a
    Monte Carlo campaign (settled runs retire early), both in control steps.
    """

    plant: object
    estimator: object
    policy: object
    reference: object
    n_steps: int
    montecarlo_steps: int | None = None

    def __post_init__(self):
        for name in ("n_steps", "montecarlo_steps"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer))
                                      or value < 1):
                raise ValueError(f"Setup: {name} must be an integer >= 1, got {value!r}")
        if not callable(getattr(self.reference, "values", None)):
            raise ValueError("Setup: reference needs a values(n_steps) method "
                             "(use smamuscle.reference.Constant, Steps, Ramp or Sine)")
        for name, method in (("plant", "advance"), ("estimator", "step"), ("policy", "choose")):
            if not callable(getattr(getattr(self, name), method, None)):
                raise ValueError(f"Setup: {name} has no {method}() method")

    @property
    def horizon(self) -> int:
        """The Monte Carlo horizon (``montecarlo_steps``, else ``n_steps``)."""
        return self.montecarlo_steps or self.n_steps

    def reference_values(self, n_steps: int | None = None) -> np.ndarray:
        return np.asarray(self.reference.values(self.n_steps if n_steps is None else n_steps), dtype=float)


@dataclass(frozen=True)
class Scenario:
    """A named experiment: typed parameters and the function that builds it from them."""

    name: str
    description: str
    parameters: Parameters
    build: Callable[[Parameters], Setup]

    def __post_init__(self):
        if not isinstance(self.parameters, Parameters):
            raise ValueError(f"Scenario {self.name!r}: parameters must be a smamuscle.params.Parameters")
        if not callable(self.build):
            raise ValueError(f"Scenario {self.name!r}: build must be a function of its parameters")

    def with_parameters(self, **values) -> Scenario:
        """The same scenario with some parameter values changed (validated)."""
        return dataclasses.replace(self, parameters=self._named(lambda: self.parameters.with_values(**values)))

    def with_settings(self, settings: Iterable[str]) -> Scenario:
        """The same scenario with ``NAME=VALUE`` settings (the CLI's ``--set``) applied."""
        return dataclasses.replace(self, parameters=self._named(lambda: self.parameters.with_settings(settings)))

    def _named(self, make):
        try:
            return make()
        except ParameterError as problem:
            raise ParameterError(f"{self.name}: {problem}") from None

    def setup(self) -> Setup:
        """Build the plant, estimator, policy and reference from the parameters."""
        setup = self.build(self.parameters)
        if not isinstance(setup, Setup):
            raise ValueError(f"Scenario {self.name!r}: build returned {type(setup).__name__}, not a Setup")
        return setup


# --- parameters every scenario has -------------------------------------------------------

N_UNITS = Param("n_units", int, 50, "motor units in the ensemble (N_total): plant, estimator and policy",
                minimum=1, maximum=10**9)
Y_REF = Param("y_ref", float, 30.0, "the reference output y_ref", unit="unit forces", minimum=0.0)
SENSOR_NOISE_SD = Param("sensor_noise_sd", float, 0.0, "standard deviation of additive Gaussian sensor "
                        "noise on the measured output (the Kalman filter's R includes it, eq 17)",
                        unit="unit forces", minimum=0.0, maximum=1e6)
#: sensor faults (issue: faults as scenario parameters); the controller does not know them
SENSOR_FAULTS = (
    Param("sensor_bias", float, 0.0, "constant offset added to every measurement (a sensor fault the "
          "controller does not know)", unit="unit forces", minimum=-1e6, maximum=1e6),
    Param("sensor_drift_per_step", float, 0.0, "offset that grows by this much every control step (a "
          "drifting sensor)", unit="unit forces", minimum=-1e6, maximum=1e6),
    Param("dropout", float, 0.0, "probability that a sample is missing; it arrives as NaN, and the "
          "estimator predicts through it", minimum=0.0, maximum=0.99),
)
#: unit faults, for every plant
UNIT_FAULTS = (
    Param("dead_fraction", float, 0.0, "fraction of broken units: they give no output but their FSM still "
          "runs (unknown to the controller)", minimum=0.0, maximum=1.0),
    Param("broadcast_loss", float, 0.0, "per-unit probability of missing a broadcast, in which case the "
          "unit keeps its state", minimum=0.0, maximum=0.99),
    Param("controller_knows_faults", bool, True, "whether the controller folds the known faults into its "
          "model: the broadcast loss (A_eff = (1 − q) A + q I) and the latency (predicted forward)"),
)
LATENCY_PERIODS = Param("latency_periods", int, 0, "whole control periods by which the measurement lags",
                        unit="control periods", minimum=0, maximum=1000)

#: the Kalman scenarios' online estimate of an unknown dead fraction
DEAD_ESTIMATE = (
    Param("estimate_dead_fraction", bool, False, "whether the Kalman filter estimates the dead fraction "
          "online: every state of its model gets a dead twin that gives no output (the run JSON and "
          "recordings report the estimate)"),
    Param("dead_fraction_prior_sd", float, 0.2, "the filter's prior standard deviation of the dead "
          "fraction (prior mean 0)", above=0.0, maximum=1.0),
)


def dead_aware(p: Parameters, model: markov.AgentModel, unit_output_variance=None):
    """The Kalman filter's model, its r_j (eq 17) and dead-fraction prior sd: ``model`` itself,
    or, with ``estimate_dead_fraction``, ``model`` with dead twins (zero output, zero variance)."""
    if not p.estimate_dead_fraction:
        return model, unit_output_variance, 0.0
    r = None if unit_output_variance is None else tuple(unit_output_variance) + (0.0,) * model.n_states
    return markov.with_dead_units(model), r, p.dead_fraction_prior_sd


def known_latency(p: Parameters, latency_periods: int) -> int:
    """The latency the estimator compensates (0 if it is told nothing)."""
    return latency_periods if p.controller_knows_faults else 0


def known_broadcast_loss(p: Parameters) -> float:
    """The broadcast loss the controller's model includes (0 if it is told nothing)."""
    return p.broadcast_loss if p.controller_knows_faults else 0.0


def sensor(p: Parameters, latency_periods: int):
    """The Sensor of a scenario's parameters (noise and the sensor faults)."""
    return Sensor(p.sensor_noise_sd, latency_periods, p.sensor_bias, p.sensor_drift_per_step, p.dropout)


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
PROCESS_NOISE = Param("process_noise", str, "estimated", "the Kalman prediction's Q: eq 20 with N̂ "
                      "substituted ('estimated') or the conservative bound with N_total ('bound', eq 21 "
                      "corrected)", choices=("estimated", "bound"))


def check_reachable(parameters: Parameters, force_row) -> None:
    """Refuse a reference the units cannot reach: y_ref (and a staircase's y_ref_start) must
    lie between n_units times the lowest and the highest output of one unit (``force_row``)."""
    n = parameters.n_units
    low, high = n * min(force_row), n * max(force_row)
    unit = parameters.spec("y_ref").unit or ""
    for name in ("y_ref_start", "y_ref"):
        value = parameters.get(name)
        if value is not None and not low - 1e-12 <= value <= high + 1e-12:
            raise ParameterError(f"parameter {name}={value:g} is out of reach: {n} units give {low:.4g} to "
                                 f"{high:.4g} {unit}; choose {name} in that range or change n_units")
