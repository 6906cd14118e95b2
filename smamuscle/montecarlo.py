"""Monte Carlo campaigns: many seeded runs of one scenario, summarised.

Run k of a campaign with seed S is the same run as ``simulate(scenario, S, [k])``,
whatever the batch size and wherever the batches run (in this process, or on worker
processes: ``run_blocks``): runs are simulated in batches of ``batch_size`` and, under a
constant reference, each run retires as soon as it has settled (under a tracking one,
a staircase or a sine, every run goes on to the horizon), so only what the statistics need is kept
(settling step and peak excess over y_ref per run, not every covariance of every
run). The overshoot reported is therefore the overshoot *before settling*, and so are a
physics plant's energy and wear (:func:`smamuscle.simulate.wear`).
"""
from __future__ import annotations

import functools
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from . import metrics
from .plant import WEAR, WiredPlant, run_seeds
from .progress import ProgressBar
from .reference import Steps
from .simulate import closed_loop, run_metadata, wear, wear_entries, wire_rating


class _PeakExcess:
    """Observer: the running maximum of the true y − y_ref of each run, until it retires."""

    def __init__(self, peak: np.ndarray, offset: int):
        self.peak, self.offset = peak, offset

    def __call__(self, step):
        rows = self.offset + step.active
        self.peak[rows] = np.maximum(self.peak[rows], step.y_true - step.y_ref)


class _InnovationSum:
    """Observer: per run, the sum and count of the Kalman filter's NIS (steps 1.., finite)."""

    def __init__(self, total: np.ndarray, count: np.ndarray, offset: int):
        self.total, self.count, self.offset = total, count, offset

    def __call__(self, step):
        nis = step.estimate.nis
        if nis is None or step.t == 0:
            return
        rows, finite = self.offset + step.active, np.isfinite(nis)
        self.total[rows] += np.where(finite, nis, 0.0)
        self.count[rows] += finite


class _LastDeadFraction:
    """Observer: per run, the estimator's dead fraction at the run's last step."""

    def __init__(self, last: np.ndarray, offset: int):
        self.last, self.offset = last, offset

    def __call__(self, step):
        if step.dead_fraction_estimate is not None:
            self.last[self.offset + step.active] = step.dead_fraction_estimate


#: what the numbers of a campaign mean (written into its JSON)
DEFINITIONS = {
    "horizon_steps": "control steps simulated per run; a run that has not settled by then is unsettled "
                     "(settling step -1)",
    "settling_step": "first control step t with y(t), y(t+1), y(t+2) all within 2 % of y_ref (Odhner & "
                     "Asada 2009, Sec. V; within ±0.5° for an angle); statistics over the settled runs",
    "overshoot": "max_t (y - y_ref)+ / max_t |y_ref| up to the run's settling (a settled run retires "
                 "at its settling step + 2; a tracking run goes to the horizon), as a fraction of y_ref",
    "nis": "the Kalman filter's normalised innovation squared, each run's mean over its steps 1.. up to "
           "settling, then summarised over the runs; about 1 when the filter's model is right",
    "dead_fraction_estimate": "the Kalman filter's online estimate of the dead fraction at each run's last "
                              "step (settling + 2, or the horizon), summarised over the runs; null unless "
                              "estimate_dead_fraction is set",
    "joule_energy_J": "physics plant: the Joule energy I^2 R dt of all units, summed over every physics step "
                      "of the run up to its retirement at settling + 2 control steps (or the horizon); "
                      "mean, p90, max over the runs; null without physics",
    "heater_on_fraction": "physics plant: the fraction of unit-time (units x physics steps, up to retirement) "
                          "in which a unit's heater carried current (I > 0)",
    "actuation_cycles_per_unit": "physics plant: a unit's actuation cycles are its off -> on switches of the "
                                 "heater current (a new heating after the current was off; every unit starts "
                                 "off), up to retirement; 'mean' and 'max' over the units of each run, each "
                                 "summarised over the runs",
    "peak_stress_MPa": "physics plant: the largest tensile stress of any wire of the run, sampled at every "
                       "physics step up to retirement (MPa)",
    "rated_stress_MPa": "physics plant: the wire's rated stress (its recommended maximum for long life, "
                        "WireParams.rated_stress_Pa; MPa); null without physics",
    "runs_over_rated_stress": "physics plant: the runs whose peak_stress_MPa exceeds rated_stress_MPa; "
                              "null without physics",
    "rms_error": "sqrt(mean_t (y - y_ref)^2) of each run over the steps it ran (to its retirement, or the "
                 "horizon), in the output's unit; mean, p90, max over the runs",
    "tracking": "whether y_ref changes over time (a staircase, a sine): then no run retires and every "
                "statistic covers the whole horizon",
    "level_settling_step": "a staircase only: after each change of y_ref (and from step 0), the control steps "
                           "until y settles in its band within that level (the settling_step test on the "
                           "level alone); over every level of every run: how many settle, and the median, "
                           "p90 and max of those that do; null for another reference",
}


@dataclass(frozen=True, eq=False)
class MonteCarloResult:
    """The outcome of a campaign: per-run settling steps and overshoots, and where they came from.

    ``settling_steps`` and ``overshoots`` are ``(runs,)`` arrays in run order (run k is
    ``simulate(scenario, seed, [k])``); ``metadata`` is :func:`smamuscle.simulate.run_metadata`.
    """

    scenario: str
    seed: int
    horizon_steps: int
    settling_steps: np.ndarray
    overshoots: np.ndarray
    wall_time_s: float
    metadata: dict = field(default_factory=dict)
    nis_means: np.ndarray | None = None     # (runs,) each run's mean NIS (Kalman filters), NaN if none
    dead_fractions: np.ndarray | None = None  # (runs,) the estimated dead fraction at each run's last step
    wear: dict | None = None    # (runs,) arrays of smamuscle.plant.WEAR up to retirement; None without physics
    rated_stress_MPa: float | None = None     # the wire's rated stress (MPa); None without physics
    wire_name: str | None = None
    rms_errors: np.ndarray | None = None      # (runs,) each run's RMS error over the steps it ran
    tracking: bool = False                    # a tracking reference: no run retired before the horizon
    level_settling_steps: np.ndarray | None = None   # (runs, levels) of a staircase (-1: unsettled), else None

    @property
    def rms_error_statistics(self) -> dict | None:
        """Mean, p90 and max of the runs' RMS errors (output units), or None."""
        return None if self.rms_errors is None else _mean_p90_max(self.rms_errors)

    @property
    def level_settling_statistics(self) -> dict | None:
        """Over every level of every run of a staircase: ``levels`` per run, ``steps`` (levels ×
        runs), how many ``settled``, and the ``median``, ``p90`` and ``max`` control steps of
        those (None if none); None for another reference."""
        steps = self.level_settling_steps
        if steps is None:
            return None
        every = metrics.settling_statistics(steps.ravel())
        return {"levels": int(steps.shape[1]), "steps": int(steps.size),
                "settled": int(steps.size - every["unsettled"]), **{k: every[k] for k in ("median", "p90", "max")}}

    @property
    def dead_fraction_statistics(self) -> dict | None:
        """Mean, standard deviation, p10 and p90 of the estimated dead fraction, or None."""
        d = self.dead_fractions
        if d is None:
            return None
        return {"mean": float(np.mean(d)), "sd": float(np.std(d)), "p10": float(np.percentile(d, 10)),
                "p90": float(np.percentile(d, 90))}

    @property
    def nis_statistics(self) -> dict | None:
        """Mean, median and p90 of the runs' mean NIS, or None without a Kalman filter."""
        if self.nis_means is None or not np.isfinite(self.nis_means).any():
            return None
        m = self.nis_means[np.isfinite(self.nis_means)]
        return {"mean": float(np.mean(m)), "median": float(np.median(m)), "p90": float(np.percentile(m, 90))}

    @property
    def runs(self) -> int:
        return int(self.settling_steps.size)

    @functools.cached_property
    def _statistics(self) -> dict:
        return metrics.settling_statistics(self.settling_steps)

    @property
    def settling_statistics(self) -> dict:
        """Median, mean, p90, p99, max over the settled runs (None if none), and unsettled."""
        return {k: v for k, v in self._statistics.items() if k != "histogram"}

    @property
    def histogram(self) -> list[int]:
        """Runs per settling step, from step 0 (unsettled runs are not in it)."""
        return self._statistics["histogram"]

    @property
    def overshoot_statistics(self) -> dict:
        return _mean_p90_max(self.overshoots)

    @property
    def wear_statistics(self) -> dict:
        """The JSON entries of the energy and wear up to retirement, each ``{mean, p90, max}``
        over the runs (null without physics)."""
        return wear_entries(self.wear, _mean_p90_max)

    @property
    def runs_over_rated_stress(self) -> int | None:
        """The runs whose peak wire stress exceeds the wire's rated stress (None without physics)."""
        if self.wear is None or self.rated_stress_MPa is None:
            return None
        return int(np.count_nonzero(self.wear["peak_stress_MPa"] > self.rated_stress_MPa))

    def to_json(self) -> dict:
        """The campaign as strict JSON-ready values (None where a statistic is undefined);
        the metadata's other entries (output unit, states, versions, ...) follow."""
        head = {"scenario": self.scenario, "seed": int(self.seed), "runs": self.runs,
                "horizon_steps": int(self.horizon_steps), "definitions": DEFINITIONS,
                "description": self.metadata.get("description"), "parameters": self.metadata.get("parameters"),
                "settling_step": self.settling_statistics, "histogram": self.histogram,
                "overshoot_before_settling": self.overshoot_statistics, "nis": self.nis_statistics,
                "dead_fraction_estimate": self.dead_fraction_statistics,
                "rms_error": self.rms_error_statistics, "tracking": self.tracking,
                "level_settling_step": self.level_settling_statistics, **self.wear_statistics,
                "rated_stress_MPa": self.rated_stress_MPa, "runs_over_rated_stress": self.runs_over_rated_stress,
                "settling_steps": self.settling_steps.tolist(), "overshoots": self.overshoots.tolist(),
                "rms_errors": None if self.rms_errors is None else self.rms_errors.tolist(),
                "level_settling_steps": None if self.level_settling_steps is None
                else self.level_settling_steps.tolist(),
                "wall_time_s": float(self.wall_time_s)}
        return head | {k: v for k, v in self.metadata.items() if k not in head and k != "runs"}


class _LevelSettling:
    """Observer: per run, after each change of a stepped reference (and from step 0), the
    control steps until the true output settles in its band within that level
    (:func:`~smamuscle.metrics.step_settling_steps`, online); -1 where it does not."""

    def __init__(self, y_ref: np.ndarray, unit: str | None, n_runs: int):
        self.starts = np.array([0, *(np.flatnonzero(np.diff(y_ref)) + 1)])
        self.settled = np.full((n_runs, len(self.starts)), metrics.UNSETTLED)
        self.streak = np.zeros(n_runs, dtype=int)
        self.relative, self.absolute = metrics.band(unit)

    def __call__(self, step):
        level = int(np.searchsorted(self.starts, step.t, side="right")) - 1
        rows, start = step.active, int(self.starts[level])
        if step.t == start:
            self.streak[rows] = 0
        inside = metrics.within_band(step.y_true[None], np.array([step.y_ref]), self.relative, self.absolute)[0]
        self.streak[rows] = np.where(inside, self.streak[rows] + 1, 0)
        newly = rows[(self.streak[rows] >= metrics.WINDOW) & (self.settled[rows, level] == metrics.UNSETTLED)]
        self.settled[newly, level] = step.t - metrics.WINDOW + 1 - start


class _SquaredError:
    """Observer: per run, the sum of (true y − y_ref)² and the steps simulated."""

    def __init__(self, total: np.ndarray, count: np.ndarray):
        self.total, self.count = total, count

    def __call__(self, step):
        self.total[step.active] += (step.y_true - step.y_ref) ** 2
        self.count[step.active] += 1


def run_batch(setup, y_ref: np.ndarray, seed: int, runs: np.ndarray, retire: bool = True,
              observers=()) -> dict:
    """Runs ``runs`` of seed ``seed`` through ``setup``'s loop; per run (arrays in run order):
    ``settling_step``, ``overshoot`` (up to settling if ``retire``), ``rms_error`` and
    ``steps`` (over the steps simulated), ``level_settling`` ``(runs, levels)`` (each level of
    a stepped reference, :class:`~smamuscle.reference.Steps`; no column for another),
    ``nis_mean`` and ``dead_fraction`` (NaN without), and :data:`~smamuscle.plant.WEAR` (up
    to retirement; NaN without physics)."""
    n = len(runs)
    peak, squared, steps = np.full(n, -np.inf), np.zeros(n), np.zeros(n, dtype=int)
    nis_total, nis_count, dead = np.zeros(n), np.zeros(n), np.full(n, np.nan)
    levels = _LevelSettling(y_ref, setup.plant.output_unit, n) if isinstance(setup.reference, Steps) else None
    watch = (_PeakExcess(peak, 0), _SquaredError(squared, steps), _InnovationSum(nis_total, nis_count, 0),
             _LastDeadFraction(dead, 0), *(() if levels is None else (levels,)), *observers)
    settled = closed_loop(setup.plant, setup.estimator, setup.policy, y_ref, run_seeds(seed, runs),
                          observers=watch, retire_settled=retire)
    return {"settling_step": settled, "overshoot": metrics.relative_overshoot(peak, y_ref),
            "rms_error": np.sqrt(squared / steps), "steps": steps,
            "level_settling": np.zeros((n, 0), dtype=int) if levels is None else levels.settled,
            "nis_mean": np.divide(nis_total, nis_count, out=np.full(n, np.nan), where=nis_count > 0),
            "dead_fraction": dead, **wear(setup.plant, n)}


class RunBlocks(Protocol):
    """Runs blocks of a Monte Carlo's runs somewhere else (worker processes:
    :func:`smamuscle.campaign.montecarlo_blocks`) and yields, as each block finishes, in
    any order, its :func:`run_batch` result with its run indices under ``"run"``."""

    def __call__(self, scenario, seed: int, n_steps: int, blocks: list[np.ndarray]) -> Iterator[dict]: ...


#: the runs of a block of a plant without wires
BLOCK_RUNS = 10_000


def block_runs(plant, n_threads: int | None = None) -> int:
    """The runs a Monte Carlo steps together by default: what a physics plant steps best on
    ``n_threads`` (:meth:`~smamuscle.plant.WiredPlant.block_runs`: 10,000 wires a thread),
    else :data:`BLOCK_RUNS`; the results do not depend on it."""
    return plant.block_runs(n_threads) if isinstance(plant, WiredPlant) else BLOCK_RUNS


def montecarlo(scenario, n_runs: int, seed: int = 0, batch_size: int | None = None,
               n_steps: int | None = None, progress: bool = False, setup=None,
               run_blocks: RunBlocks | None = None) -> MonteCarloResult:
    """Settling statistics of ``n_runs`` runs (indices 0..n_runs-1) of ``scenario``.

    The horizon is ``n_steps``, else the scenario's Monte Carlo horizon. ``progress``
    shows a progress bar on stderr (when it is a terminal). ``setup`` is
    ``scenario.setup()``, built here unless given. The runs go in blocks of ``batch_size``
    (default :func:`block_runs`), one after another in this process, or on ``run_blocks``:
    the same numbers either way."""
    if n_runs < 1:
        raise ValueError(f"runs must be >= 1, got {n_runs}")
    if batch_size is not None and batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    setup = scenario.setup() if setup is None else setup
    batch_size = block_runs(setup.plant) if batch_size is None else batch_size
    n_steps = n_steps or setup.horizon
    y_ref = setup.reference_values(n_steps)
    tracking = metrics.is_tracking(y_ref)         # a run settled on one level of a staircase goes on
    started = time.perf_counter()
    blocks = [np.arange(first, min(first + batch_size, n_runs)) for first in range(0, n_runs, batch_size)]
    parts: list[dict] = []
    with ProgressBar(n_runs, "runs", enabled=progress) as bar:
        def here(scenario, seed, n_steps, blocks):
            for runs in blocks:
                yield {"run": runs, **run_batch(setup, y_ref, seed, runs, retire=not tracking,
                                                observers=(bar.retirements(),))}
        for part in (run_blocks or here)(scenario, seed, n_steps, blocks):
            parts.append(part)
            bar.set_done(sum(len(p["run"]) for p in parts))
    parts.sort(key=lambda p: int(p["run"][0]))
    if not np.array_equal(np.concatenate([p["run"] for p in parts]), np.arange(n_runs)):
        raise RuntimeError(f"{scenario.name}: the blocks of runs came back incomplete; every run 0..{n_runs - 1} "
                           "must come back once")
    result = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    nis, dead, levels = result["nis_mean"], result["dead_fraction"], result["level_settling"]
    physical = np.isfinite(result[WEAR[0]]).all()
    wire, rated = (wire_rating(setup.plant) if physical else None) or (None, None)
    return MonteCarloResult(scenario.name, int(seed), int(n_steps), _read_only(result["settling_step"]),
                            _read_only(result["overshoot"]), time.perf_counter() - started,
                            run_metadata(scenario, setup, seed, []),
                            _read_only(nis) if np.isfinite(nis).any() else None,
                            _read_only(dead) if np.isfinite(dead).all() else None,
                            {k: _read_only(result[k]) for k in WEAR} if physical else None, rated, wire,
                            _read_only(result["rms_error"]), tracking,
                            _read_only(levels) if levels.shape[1] else None)


def _mean_p90_max(values: np.ndarray) -> dict:
    return {"mean": float(np.mean(values)), "p90": float(np.percentile(values, 90)), "max": float(np.max(values))}


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a
