"""THE closed loop, written once for every plant, estimator and policy.

Each control step t, in the paper's order (Sec. I-II):

1. measure y(t) from the plant;
2. update the estimate N̂(t|t) (predicting with the previous broadcast first);
3. choose the broadcast u(t) by the policy from N̂(t|t) and y_ref(t);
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
from .errors import PhysicsError
from .estimate import EstimatorState, dead_fraction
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
    estimator: object
    policy: object

    @property
    def model(self) -> AgentModel:
        """The controller's agent model (it names the states of N̂)."""
        return self.estimator.model

    @functools.cached_property
    def estimated_output(self) -> np.ndarray:
        """H[0]·N̂ ``(n_active,)``: the estimator's view of y."""
        return (self.estimate.counts * np.asarray(self.model.force_row, dtype=float)).sum(axis=-1)

    @functools.cached_property
    def dead_fraction_estimate(self) -> np.ndarray | None:
        """The estimator's dead fraction ``(n_active,)``, None unless its model has dead twins."""
        return dead_fraction(self.model, self.estimate.counts)

    @functools.cached_property
    def prediction(self) -> np.ndarray:
        """c·A(u)·N̂ ``(n_active,)``: the output the policy expects its broadcast to reach."""
        return self.policy.predicted_output(self.estimate.counts, self.broadcast)


def closed_loop(plant: Plant, estimator, policy, y_ref: np.ndarray, seeds,
                observers=(), retire_settled: bool = False) -> np.ndarray:
    """Run the loop for ``len(y_ref)`` steps over one run per seed.

    Returns the settling step of every run (-1 if unsettled), tracked online on the
    plant's true output (the controller sees only the measurement).
    """
    _check_compatible(plant, estimator, policy)
    n_runs = len(seeds)
    plant.reset(seeds)
    state = estimator.initial(n_runs)
    active = np.arange(n_runs)
    streak = np.zeros(n_runs, dtype=int)
    settled_at = np.full(n_runs, metrics.UNSETTLED)
    previous = None
    for t, reference in enumerate(y_ref):
        y, y_true = plant.measure(), plant.true_output()
        if not np.all(np.isfinite(y_true)):          # NaN in y is a dropped sample; in y_true, a broken plant
            bad = int(active[np.flatnonzero(~np.isfinite(y_true))[0]])
            raise PhysicsError(f"the plant's output is not finite at step {t} in run position {bad}")
        state = estimator.step(state, y, previous)
        broadcast = policy.choose(state.counts, np.full(len(active), reference))
        step = Step(t, active, y, y_true, float(reference), plant.counts(), state, broadcast, plant, estimator,
                    policy)
        for observer in observers:
            observer(step)
        inside = metrics.within_band(y_true[None], np.array([reference]))[0]
        streak = np.where(inside, streak + 1, 0)
        newly = (streak >= metrics.WINDOW) & (settled_at[active] == metrics.UNSETTLED)
        settled_at[active[newly]] = t - metrics.WINDOW + 1
        if retire_settled and newly.any():
            keep = np.flatnonzero(~newly)
            active, streak, broadcast = active[keep], streak[keep], broadcast[keep]
            state = state.take(keep)
            plant.keep(keep)
            if active.size == 0:
                break
        plant.advance(broadcast)
        previous = broadcast
    return settled_at


class TraceRecorder:
    """Observer that fills a :class:`Trace` (NaN where a run was retired)."""

    def __init__(self, n_steps: int, n_runs: int, keep_covariances: bool = True):
        self.n_steps, self.n_runs, self.keep_covariances = n_steps, n_runs, keep_covariances
        self._arrays = None

    def __call__(self, step: Step):
        if self._arrays is None:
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
    found = {}
    for package in ("smamuscle", "numpy", "filterpy", "mujoco", "rerun-sdk"):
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
