"""THE closed loop, written once for every plant, estimator and policy.

Each control step t, in the paper's order (Sec. I-II):

1. measure y(t) from the plant;
2. update the estimate N̂(t|t) (predicting with the previous broadcast first);
3. choose the broadcast u(t) by the policy from N̂(t|t) and y_ref(t) (a
   :class:`~smamuscle.control.StatePolicy`: from the whole estimate, the whole
   reference profile and t);
4. broadcast it and advance the plant one control period.

All arrays lead with the run axis. Observers see each step and never change it.
A Monte Carlo may *retire* a run as soon as it has settled (three in-band
measurements, :mod:`smamuscle.metrics`): the plant, estimator state and observers
then continue with the remaining runs only. Runs never share random streams, so
retiring one leaves the others bit-identical.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import metadata as importlib_metadata

import numpy as np

from . import metrics
from .control import Policy, decide
from .errors import PhysicsError
from .estimate import Estimator, EstimatorState, OutputEstimator, dead_fraction
from .markov import AgentModel
from .plant import WEAR, MeteredPlant, Plant, run_seeds
from .trace import Trace


@dataclass(frozen=True)
class Step:
    """What observers see at step t; arrays cover the ``active`` runs only.

    ``estimated_output`` and ``prediction`` are computed when first read, by the loop's
    own estimator model and policy.
    """

    t: int
    active: np.ndarray            # (n_active,) positions into the run list
    y: np.ndarray                 # (n_active,) measured output (what the controller sees)
    y_true: np.ndarray            # (n_active,) the plant's true output (what the metrics use)
    y_ref: float
    counts: np.ndarray            # (n_active, m_plant) true counts
    estimate: EstimatorState      # N̂(t|t) and P of the active runs
    broadcast: np.ndarray         # (n_active, n_params) u(t)
    plant: Plant
    estimator: Estimator
    policy: Policy | None         # None: a policy outside the loop (a Gymnasium agent)

    @property
    def model(self) -> AgentModel:
        """The controller's agent model (it names the states of N̂)."""
        return self.estimator.model

    @functools.cached_property
    def estimated_output(self) -> np.ndarray:
        """H[0]·N̂ ``(n_active,)``: the estimator's view of y (its own, if it has one)."""
        if isinstance(self.estimator, OutputEstimator):
            return self.estimator.estimated_output(self.estimate)
        return (self.estimate.counts * np.asarray(self.model.force_row, dtype=float)).sum(axis=-1)

    @functools.cached_property
    def dead_fraction_estimate(self) -> np.ndarray | None:
        """The estimator's dead fraction ``(n_active,)``, None unless its model has dead twins."""
        return dead_fraction(self.model, self.estimate.counts)

    @functools.cached_property
    def prediction(self) -> np.ndarray:
        """c·A(u)·N̂ ``(n_active,)``: the output the policy expects its broadcast to reach (NaN
        without a policy)."""
        if self.policy is None:
            return np.full(len(self.active), np.nan)
        return self.policy.predicted_output(self.estimate.counts, self.broadcast)


@dataclass(frozen=True)
class Sample:
    """What the loop knows at step t before it broadcasts; arrays cover the ``active`` runs."""

    t: int
    active: np.ndarray            # (n_active,) positions into the run list
    y: np.ndarray                 # (n_active,) measured output
    y_true: np.ndarray            # (n_active,) the plant's true output
    y_ref: float
    estimate: EstimatorState      # N̂(t|t)
    settled_at: np.ndarray        # (n_runs,) the settling step of every run so far (UNSETTLED: not yet)
    newly_settled: np.ndarray     # (n_active,) bool: settled at this sample


class Stepper:
    """THE loop, for a policy outside it: ``reset(seeds)`` starts the runs and takes the first
    sample; ``step(broadcast)`` shows the step to the observers, retires the runs that have
    just settled (``retire_settled``), broadcasts, advances one control period and takes the
    next sample, or returns None after the last one (the plant still advances, so its wear
    covers every broadcast). :func:`closed_loop` and the Gymnasium environment drive it."""

    def __init__(self, plant: Plant, estimator: Estimator, y_ref: np.ndarray, observers=(),
                 policy: Policy | None = None, retire_settled: bool = False):
        self.plant, self.estimator, self.policy = plant, estimator, policy
        self.y_ref = np.asarray(y_ref, dtype=float)
        self.observers, self.retire_settled = tuple(observers), retire_settled
        self.sample: Sample | None = None
        self._streak = np.zeros(0, dtype=int)
        self._previous: np.ndarray | None = None

    def reset(self, seeds) -> Sample:
        n_runs = len(seeds)
        self.plant.reset(seeds)
        self._streak, self._previous = np.zeros(n_runs, dtype=int), None  # u(t − 1): none before t = 0
        return self._measure(0, np.arange(n_runs), self.estimator.initial(n_runs), np.full(n_runs, metrics.UNSETTLED))

    def step(self, broadcast: np.ndarray) -> Sample | None:
        sample = self.sample
        if sample is None:
            raise RuntimeError("Stepper.step before reset, or after the last sample")
        step = Step(sample.t, sample.active, sample.y, sample.y_true, sample.y_ref, self.plant.counts(),
                    sample.estimate, broadcast, self.plant, self.estimator, self.policy)
        for observer in self.observers:
            observer(step)
        active, state = sample.active, sample.estimate
        if self.retire_settled and sample.newly_settled.any():
            keep = np.flatnonzero(~sample.newly_settled)
            active, broadcast, state = active[keep], broadcast[keep], state.take(keep)
            self._streak = self._streak[keep]
            self.plant.keep(keep)
            if active.size == 0:
                self.sample = None
                return None
        self.plant.advance(broadcast)
        self._previous = broadcast
        if sample.t + 1 >= len(self.y_ref):
            self.sample = None
            return None
        return self._measure(sample.t + 1, active, state, sample.settled_at)

    def _measure(self, t: int, active: np.ndarray, state: EstimatorState, settled_at: np.ndarray) -> Sample:
        y, y_true = self.plant.measure(), self.plant.true_output()
        if not np.all(np.isfinite(y_true)):          # NaN in y is a dropped sample; in y_true, a broken plant
            bad = int(active[np.flatnonzero(~np.isfinite(y_true))[0]])
            raise PhysicsError(f"the plant's output is not finite at step {t} in run position {bad}")
        state = self.estimator.step(state, y, self._previous)
        reference = float(self.y_ref[t])
        relative, absolute = metrics.band(self.plant.output_unit)
        inside = metrics.within_band(y_true[None], np.array([reference]), relative, absolute)[0]
        self._streak = np.where(inside, self._streak + 1, 0)
        newly = (self._streak >= metrics.WINDOW) & (settled_at[active] == metrics.UNSETTLED)
        settled_at = settled_at.copy()
        settled_at[active[newly]] = t - metrics.WINDOW + 1
        self.sample = Sample(t, active, y, y_true, reference, state, settled_at, newly)
        return self.sample


def closed_loop(plant: Plant, estimator: Estimator, policy: Policy, y_ref: np.ndarray, seeds,
                observers=(), retire_settled: bool = False) -> np.ndarray:
    """Run the loop for ``len(y_ref)`` steps over one run per seed.

    Returns the settling step of every run (-1 if unsettled), tracked online on the
    plant's true output (the controller sees only the measurement).
    """
    _check_compatible(plant, estimator, policy)
    if not len(y_ref):                            # no step to take: every run unsettled
        plant.reset(seeds)
        return np.full(len(seeds), metrics.UNSETTLED)
    stepper = Stepper(plant, estimator, y_ref, observers, policy, retire_settled)
    sample: Sample | None = stepper.reset(seeds)
    while sample is not None:
        settled_at = sample.settled_at
        sample = stepper.step(decide(policy, sample.estimate, stepper.y_ref, sample.t))
    return settled_at


class TraceRecorder:
    """Observer that fills a :class:`Trace` (NaN where a run was retired)."""

    def __init__(self, n_steps: int, n_runs: int, keep_covariances: bool = True):
        self.n_steps, self.n_runs, self.keep_covariances = n_steps, n_runs, keep_covariances
        self._arrays: dict[str, np.ndarray] = {}

    def __call__(self, step: Step):
        if not self._arrays:
            self._allocate(step)
        a, t, i = self._arrays, step.t, step.active
        for name, values in (("y", step.y), ("y_true", step.y_true), ("counts", step.counts),
                             ("estimates", step.estimate.counts),
                             ("estimated_output", step.estimated_output), ("broadcast", step.broadcast),
                             ("prediction", step.prediction)):
            a[name][t, i] = values
        if "covariances" in a:
            a["covariances"][t, i] = step.estimate.covariance
        if "nis" in a:
            a["nis"][t, i] = step.estimate.nis
        if "dead_fraction" in a:
            a["dead_fraction"][t, i] = step.dead_fraction_estimate

    def _allocate(self, step: Step):
        def empty(*shape):
            return np.full((self.n_steps, self.n_runs) + shape, np.nan)
        self._arrays = {"y": empty(), "y_true": empty(), "counts": empty(step.counts.shape[-1]),
                        "estimates": empty(step.estimate.counts.shape[-1]), "estimated_output": empty(),
                        "broadcast": empty(step.broadcast.shape[-1]), "prediction": empty()}
        if self.keep_covariances and step.estimate.covariance is not None:
            self._arrays["covariances"] = empty(*step.estimate.covariance.shape[-2:])
        if step.estimate.nis is not None:
            self._arrays["nis"] = empty()
        if step.dead_fraction_estimate is not None:
            self._arrays["dead_fraction"] = empty()

    def trace(self, y_ref: np.ndarray, metadata: dict) -> Trace:
        a = self._arrays
        return Trace(a["y"], np.asarray(y_ref, dtype=float), a["counts"], a["estimates"],
                     a.get("covariances"), a["broadcast"], metadata,
                     estimated_output=a["estimated_output"], prediction=a["prediction"], y_true=a["y_true"],
                     nis=a.get("nis"), dead_fraction=a.get("dead_fraction"))


def simulate(scenario, seed: int = 0, runs=(0,), observers=(), n_steps: int | None = None,
             setup=None) -> Trace:
    """Simulate the given run indices of ``scenario`` and return the full :class:`Trace`.

    ``setup`` is ``scenario.setup()``, built here unless given."""
    runs = [int(k) for k in runs]
    setup = scenario.setup() if setup is None else setup
    y_ref = setup.reference_values(n_steps)
    recorder = TraceRecorder(len(y_ref), len(runs))
    closed_loop(setup.plant, setup.estimator, setup.policy, y_ref, run_seeds(seed, runs),
                observers=(recorder, *observers))
    return recorder.trace(y_ref, run_metadata(scenario, setup, seed, runs))


def run_metadata(scenario, setup, seed: int, runs) -> dict:
    """What a trace, a JSON file or a recording says about where its numbers came from."""
    plant, model = setup.plant, setup.estimator.model
    return {"scenario": scenario.name, "description": scenario.description, "seed": int(seed),
            "runs": [int(k) for k in runs], "parameters": scenario.parameters.as_dict(),
            "output_unit": plant.output_unit, "control_period_s": plant.control_period_s,
            "plant_states": list(plant.agent_model.state_names), "model_states": list(model.state_names),
            "broadcast_parameters": list(plant.agent_model.parameter_names), "versions": versions()}


def wear(plant: Plant, n_runs: int) -> dict:
    """Each run's :data:`~smamuscle.plant.WEAR` since the plant's reset, ``(n_runs,)`` arrays
    (:meth:`~smamuscle.plant.MeteredPlant.wear`); NaN for a plant without physics."""
    if isinstance(plant, MeteredPlant):
        return plant.wear()
    return {k: np.full(n_runs, np.nan) for k in WEAR}


def wire_rating(plant: Plant) -> tuple[str, float] | None:
    """``(name, rated stress in MPa)`` of a physics plant's wire (``WireParams.rated_stress_Pa``,
    e.g. Dynalloy's recommended maximum pull); None for a plant without wires."""
    wire = getattr(getattr(plant, "rig", None), "wire", None)
    if wire is None or not hasattr(wire, "rated_stress_Pa"):
        return None
    return str(wire.name), float(wire.rated_stress_Pa) * 1e-6


def wear_entries(values: dict | None, statistic) -> dict:
    """The JSON entries of :func:`wear` ``values``, each ``statistic(per-run array)``; null
    without physics (NaN, or no ``values``). ``actuation_cycles_per_unit`` holds the units'
    ``mean`` and ``max``."""
    def entry(key):
        return None if values is None or not np.isfinite(values[key]).all() else statistic(values[key])
    cycles = {"mean": entry("actuation_cycles_mean"), "max": entry("actuation_cycles_max")}
    return {"joule_energy_J": entry("joule_energy_J"), "heater_on_fraction": entry("heater_on_fraction"),
            "actuation_cycles_per_unit": cycles if cycles["mean"] is not None else None,
            "peak_stress_MPa": entry("peak_stress_MPa")}


def versions() -> dict:
    """The versions of the packages a result depends on (None: not installed); numba's is
    that of the compiled wire step (the fast extra; the same numbers either way)."""
    found: dict[str, str | None] = {}
    for package in ("smamuscle", "numpy", "filterpy", "mujoco", "rerun-sdk", "numba"):
        try:
            found[package] = importlib_metadata.version(package)
        except importlib_metadata.PackageNotFoundError:
            found[package] = None
    return found


def _check_compatible(plant, estimator, policy):
    names = plant.agent_model.parameter_names
    for model in (estimator.model, policy.model):
        if model.parameter_names != names:
            raise ValueError(f"controller model {model.name!r} broadcasts {model.parameter_names} "
                             f"but the plant's units listen to {names}")
