"""Monte Carlo campaigns: many seeded runs of one scenario, summarised.

Run k of a campaign with seed S is the same run as ``simulate(scenario, S, [k])``,
whatever the batch size: runs are simulated in batches of ``batch_size`` and each
run retires as soon as it has settled, so only what the statistics need is kept
(settling step and peak excess over y_ref per run, not every covariance of every
run). The overshoot reported is therefore the overshoot *before settling*.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from . import metrics
from .plant import run_seeds
from .simulate import closed_loop, run_metadata


class _PeakExcess:
    """Observer: the running maximum of y − y_ref of each run, until it retires."""

    def __init__(self, peak: np.ndarray, offset: int):
        self.peak, self.offset = peak, offset

    def __call__(self, step):
        rows = self.offset + step.active
        self.peak[rows] = np.maximum(self.peak[rows], step.y - step.y_ref)


class _Progress:
    """Observer: at most every ``every_s`` seconds, how far the campaign is, to stderr."""

    every_s = 5.0

    def __init__(self, runs: np.ndarray, started: float):
        self.runs, self.started = runs, started
        self.last = time.perf_counter()

    def __call__(self, step):
        now = time.perf_counter()
        if now - self.last >= self.every_s:
            self.last = now
            print(f"  runs {self.runs[0]}-{self.runs[-1]}: step {step.t}, {step.active.size} not settled "
                  f"yet, {now - self.started:.0f} s", file=sys.stderr, flush=True)


def montecarlo(scenario, n_runs: int, seed: int = 0, batch_size: int = 10_000,
               n_steps: int | None = None, progress: bool = False) -> dict:
    """Settling statistics of ``n_runs`` runs (indices 0..n_runs-1) of ``scenario``.

    ``progress`` reports to stderr after each batch (if there are several) and every few
    seconds within one."""
    if n_runs < 1:
        raise ValueError(f"runs must be >= 1, got {n_runs}")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    n_steps = n_steps or scenario.montecarlo_steps or scenario.n_steps
    y_ref = scenario.reference_values(n_steps)
    settled = np.empty(n_runs, dtype=int)
    peak = np.full(n_runs, -np.inf)
    started = time.perf_counter()
    for first in range(0, n_runs, batch_size):
        runs = np.arange(first, min(first + batch_size, n_runs))
        observers = (_PeakExcess(peak, first),) + ((_Progress(runs, started),) if progress else ())
        settled[runs] = closed_loop(
            scenario.make_plant(), scenario.make_estimator(), scenario.make_policy(), y_ref,
            run_seeds(seed, runs), observers=observers, retire_settled=True)
        if progress and n_runs > batch_size:
            print(f"  {runs[-1] + 1}/{n_runs} runs, {time.perf_counter() - started:.1f} s",
                  file=sys.stderr)
    stats = metrics.settling_statistics(settled)
    histogram = stats.pop("histogram")
    overshoot = metrics.relative_overshoot(peak, y_ref)
    return {
        **run_metadata(scenario, seed, []),
        "runs": int(n_runs),
        "n_steps": int(n_steps),
        "settling_step": stats,
        "histogram": histogram,
        "overshoot_before_settling": {"mean": float(np.mean(overshoot)),
                                      "p90": float(np.percentile(overshoot, 90))},
        "settling_steps": settled.tolist(),
        "wall_time_s": time.perf_counter() - started,
    }
