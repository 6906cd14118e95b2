"""``smamuscle bench``: timings printed as a table. Ratios within one run are what count."""
from __future__ import annotations

import time

from . import scenario as scenarios
from .estimate import with_engine
from .montecarlo import montecarlo


def _timed(fn):
    started = time.perf_counter()
    fn()
    return time.perf_counter() - started


def _filterpy_loop(scenario):
    """The same scenario with a per-run filterpy estimator (the plain reference loop)."""
    from dataclasses import replace
    make = scenario.make_estimator
    return replace(scenario, make_estimator=lambda: with_engine(make(), "filterpy"))


def paper_rows(runs: int):
    """10,000 runs of each paper policy: batched engine vs a per-run loop around filterpy."""
    names = ("paper-two-state", "paper-kalman")
    fast = {n: _timed(lambda n=n: montecarlo(scenarios.load(n), runs)) for n in names}
    slow = {n: _timed(lambda n=n: montecarlo(_filterpy_loop(scenarios.load(n)), runs, batch_size=1))
            for n in names}
    for n in names:
        yield (f"{n} Monte Carlo, {runs} runs", f"{fast[n]:.2f} s",
               f"{slow[n]:.2f} s (per-run loop, filterpy)", f"{slow[n] / fast[n]:.0f}x")
    total_fast, total_slow = sum(fast.values()), sum(slow.values())
    yield (f"both paper policies, {runs} runs each", f"{total_fast:.2f} s",
           f"{total_slow:.2f} s (per-run loop, filterpy)", f"{total_slow / total_fast:.0f}x")


ROWS = [paper_rows]


def run_benchmarks(runs: int = 10_000) -> None:
    header = ("benchmark", "smamuscle", "reference", "ratio")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for rows in ROWS:
        for row in rows(runs):
            print("| " + " | ".join(row) + " |", flush=True)
