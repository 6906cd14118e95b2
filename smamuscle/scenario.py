"""Scenarios: typed parameters, and how a plant, a controller and a reference are built from them.

A :class:`Scenario` is a name, a description, a frozen :class:`~smamuscle.params.Parameters`
set and a ``build`` function that turns those parameters into a :class:`Setup` (the
plant, estimator, policy and reference of one closed-loop experiment). Changing a
parameter (``Scenario.with_parameters``, the CLI's ``--set``) changes everything built
from it together: ``n_units`` sizes the plant, the estimator and the policy at once.

Every registered scenario is a product of three recipes (:func:`compose`):

- a :class:`PlantRecipe` (its parameters, and build → the plant, the agent model the
  controller is given and the per-state output variance r_j of eq 17);
- a :class:`ControllerRecipe` (its parameters, and build(agent model, n_units,
  parameters, r_j) → estimator and policy; the rows are in :mod:`smamuscle.controllers`);
- a :class:`ReferenceRecipe` (a constant y_ref or a rising staircase).

Scenarios are found by name in :mod:`smamuscle.catalog`; a scenario script is any
Python file that defines a module-level ``SCENARIO``, for example::

    from smamuscle import catalog
    SCENARIO = catalog.load("paper-kalman").with_parameters(n_units=200, y_ref=120)
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from . import reference as references
from .control import Policy
from .estimate import Estimator
from .joint_control import Limb
from .markov import AgentModel
from .params import Param, ParameterError, Parameters
from .plant import Plant, Sensor
from .reference import Reference


@dataclass(frozen=True)
class Setup:
    """Everything one closed-loop experiment runs, built from a scenario's parameters.

    ``n_steps`` is the default horizon of a single run, ``montecarlo_steps`` that of a
    Monte Carlo campaign (settled runs retire early), both in control steps.
    """

    plant: Plant
    estimator: Estimator
    policy: Policy
    reference: Reference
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
    """A named experiment: typed parameters and the function that builds it from them.
    ``origin`` is what :func:`smamuscle.catalog.load` made it from and the build it got
    (see :attr:`source`)."""

    name: str
    description: str
    parameters: Parameters
    build: Callable[[Parameters], Setup]
    origin: tuple[str, Callable[[Parameters], Setup]] | None = field(default=None, repr=False, compare=False)

    @property
    def source(self) -> str | None:
        """The catalog name or script path (absolute) that :func:`smamuscle.catalog.load`
        made this scenario from, from which a worker process builds it again; None for a
        scenario composed in Python, or given another build since it was loaded."""
        if self.origin is None or self.origin[1] is not self.build:
            return None
        return self.origin[0]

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


# --- recipes: a scenario is a plant × a controller × a reference ---------------------------

#: r_j of eq 17: the variance of one unit's output in each state of the agent model (None: 0)
UnitVariance = Sequence[float] | None


@dataclass(frozen=True)
class PlantBuild:
    """What a plant recipe builds: the plant, the agent model its controller is given (the
    plant's own chain, or the calibrated model of a physics rig) and r_j (eq 17)."""

    plant: Plant
    model: AgentModel
    unit_variance: UnitVariance = None
    limb: Limb | None = None        # a joint's moment arm, gravity and spring (the joint controller's feed-forward)


@dataclass(frozen=True)
class PlantRecipe:
    """A plant and its parameters. ``y_ref`` is the reference spec in the plant's output unit
    (its default the plant's usual target); ``n_steps`` and ``montecarlo_steps`` the horizons
    of one run and of a Monte Carlo under a constant reference."""

    name: str
    parameters: tuple[Param, ...]
    y_ref: Param
    build: Callable[[Parameters], PlantBuild]
    n_steps: int
    montecarlo_steps: int | None = None


@dataclass(frozen=True)
class ControllerRecipe:
    """A controller: its parameters, and build(agent model, n_units, parameters, r_j) →
    (estimator, policy); a controller of a joint (``needs_limb``) also gets ``limb=`` the
    plant's :class:`~smamuscle.joint_control.Limb`."""

    name: str
    parameters: tuple[Param, ...]
    build: Callable[..., tuple[Estimator, Policy]]
    needs_limb: bool = False


@dataclass(frozen=True)
class ReferenceRecipe:
    """A reference profile from the plant's ``y_ref`` spec: its parameters, and build →
    (the reference, its own horizon or None to keep the plant's)."""

    name: str
    parameters: Callable[[Param], tuple[Param, ...]]
    build: Callable[[Parameters], tuple[Reference, int | None]]


def _constant_parameters(y_ref: Param) -> tuple[Param, ...]:
    return (y_ref,)


def _constant(p: Parameters) -> tuple[Reference, int | None]:
    return references.Constant(p.y_ref), None


def _staircase_parameters(y_ref: Param) -> tuple[Param, ...]:
    return (y_ref.replace(help=f"last (highest) level of the staircase: {y_ref.help}"),
            Param("y_ref_start", float, 0.0, "first level of the staircase", unit=y_ref.unit),
            Param("staircase_levels", int, 5, "levels of the staircase, evenly spaced from y_ref_start to "
                  "y_ref", minimum=2, maximum=100),
            Param("level_steps", int, 24, "control steps each level is held", unit="control steps", minimum=1,
                  maximum=10_000))


def _staircase(p: Parameters) -> tuple[Reference, int | None]:
    if not p.y_ref_start < p.y_ref:
        raise ParameterError(f"parameter y_ref_start={p.y_ref_start:g} must lie below y_ref={p.y_ref:g}: "
                             "the staircase rises (SMA hysteresis makes the loaded rigs sticky downward)")
    rise = (p.y_ref - p.y_ref_start) / (p.staircase_levels - 1)
    steps = p.staircase_levels * p.level_steps
    return references.staircase(p.y_ref_start, rise, p.staircase_levels, p.level_steps), steps


def _angle_sine_parameters(y_ref: Param) -> tuple[Param, ...]:
    return (Param("amplitude_deg", float, 10.0, "amplitude of the sine of joint angles (at most the joint's "
                  "reach)", unit="deg", minimum=0.0, maximum=90.0),
            Param("frequency_Hz", float, 0.1, "frequency of the sine", unit="Hz", above=0.0, maximum=10.0),
            Param("sine_cycles", float, 3.0, "periods of the sine simulated", above=0.0, maximum=1000.0))


def _angle_sine(p: Parameters) -> tuple[Reference, int | None]:
    period_steps = 1.0 / (p.frequency_Hz * p.control_period_s)
    if period_steps < 2:
        raise ParameterError(f"parameter frequency_Hz={p.frequency_Hz:g} is above the Nyquist frequency "
                             f"{0.5 / p.control_period_s:g} Hz of the {p.control_period_s:g} s control period; "
                             "lower it or shorten control_period_s")
    return references.Sine(0.0, p.amplitude_deg, period_steps), max(1, round(p.sine_cycles * period_steps))


CONSTANT = ReferenceRecipe("constant", _constant_parameters, _constant)
#: θ_ref(t) = amplitude_deg sin(2π frequency_Hz t), for a joint (its plant has control_period_s)
ANGLE_SINE = ReferenceRecipe("angle sine", _angle_sine_parameters, _angle_sine)
STAIRCASE = ReferenceRecipe("staircase", _staircase_parameters, _staircase)


def compose(name: str, description: str, plant: PlantRecipe, controller: ControllerRecipe,
            reference: ReferenceRecipe = CONSTANT, **defaults) -> Scenario:
    """The scenario ``plant`` × ``controller`` × ``reference``, with other ``defaults``."""
    n_units, *rest = plant.parameters
    specs = (n_units, *reference.parameters(plant.y_ref), *rest, *controller.parameters)
    names = [p.name for p in specs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"scenario {name!r}: parameters {', '.join(twice)} are declared by more than one of its "
                         f"recipes ({plant.name}, {controller.name}, {reference.name}); each has one owner")

    def build(p: Parameters) -> Setup:
        built = plant.build(p)
        if controller.needs_limb != (built.limb is not None):
            raise ValueError(f"scenario {name!r}: controller {controller.name!r} " + (
                f"moves a joint, and plant {plant.name!r} has none" if controller.needs_limb
                else f"tracks one bundle, and plant {plant.name!r} is a joint of two"))
        extra = {"limb": built.limb} if controller.needs_limb else {}
        estimator, policy = controller.build(built.model, p.n_units, p, built.unit_variance, **extra)
        profile, steps = reference.build(p)
        if steps is not None:
            return Setup(built.plant, estimator, policy, profile, steps)
        return Setup(built.plant, estimator, policy, profile, plant.n_steps, plant.montecarlo_steps)
    return Scenario(name, description, Parameters(specs).with_defaults(**defaults), build)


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

def sensor(p: Parameters, latency_periods: int):
    """The Sensor of a scenario's parameters (noise and the sensor faults)."""
    return Sensor(p.sensor_noise_sd, latency_periods, p.sensor_bias, p.sensor_drift_per_step, p.dropout)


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
