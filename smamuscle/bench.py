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


def physics_rows(runs: int, physics_runs: int = 1000, n_batch: int = 512, periods: int = 6, repeats: int = 3):
    """Closed-loop physics throughput vs bare MuJoCo stepping; a sma-kalman campaign; RTF."""
    from .simulate import simulate

    sc = scenarios.load("sma-kalman")
    loop, bare, n_sub = _closed_loop_against_bare(sc, n_batch, periods, repeats)
    steps = n_batch * n_sub * periods
    yield (f"physics closed loop (sma-kalman), {n_batch} runs x 50 wires, {periods} periods",
           f"{steps / loop:,.0f} sim-steps/s", f"{steps / bare:,.0f} sim-steps/s (bare mujoco.batch)",
           f"{bare / loop:.0%} of bare")
    wall = _timed(lambda: montecarlo(sc, physics_runs))
    yield (f"sma-kalman Monte Carlo, {physics_runs} runs", f"{wall:.1f} s", "", "")
    one = _timed(lambda: simulate(sc, seed=0))
    simulated = sc.n_steps * sc.details["control_period_s"]
    yield ("sma-kalman, one N = 50 run", f"{one:.2f} s for {simulated:.0f} s simulated", "",
           f"real-time factor {simulated / one:.1f}x")


def _closed_loop_against_bare(sc, n_batch: int, periods: int, repeats: int):
    """Seconds of ``periods`` control periods of the ``sc`` closed loop on ``n_batch`` runs
    (estimator, policy and plant), and of bare ``mujoco.batch`` stepping of the same compiled
    model on as many threads, interleaved period by period; each period's best of ``repeats``
    (the same seed, so the same work)."""
    import mujoco
    import mujoco.batch
    import numpy as np
    from .plant import run_seeds
    from .simulate import closed_loop

    plant = sc.make_plant()
    bare = mujoco.batch.Batch(plant.model, n_batch, plant.n_threads, persistent=True)
    bare.bind("ctrl")[:] = 1.0
    loop_s, bare_s = np.full((repeats, periods), np.inf), np.full((repeats, periods), np.inf)

    def bare_period():
        for _ in range(plant.n_sub):
            bare.step(stage=mujoco.mjtStage.mjSTAGE_VEL)

    for r in range(repeats):
        mark = [0.0]

        def interleave(step, r=r):          # an observer: it runs before each period's advance
            if step.t > 0:
                loop_s[r, step.t - 1] = time.perf_counter() - mark[0]
            if step.t < periods:
                bare_s[r, step.t] = _timed(bare_period)
            mark[0] = time.perf_counter()

        closed_loop(plant, sc.make_estimator(), sc.make_policy(), sc.reference_values(periods + 1),
                    run_seeds(0, range(n_batch)), observers=(interleave,))
    return loop_s.min(axis=0).sum(), bare_s.min(axis=0).sum(), plant.n_sub


def recording_rows(runs: int):
    """What recording a sma-kalman run to a .rrd file adds to its wall time."""
    from .recording import bench_row
    yield bench_row("sma-kalman", n_steps=scenarios.load("sma-kalman").n_steps)


ROWS = [paper_rows, physics_rows, recording_rows]


def run_benchmarks(runs: int = 10_000) -> None:
    header = ("benchmark", "smamuscle", "reference", "ratio")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for rows in ROWS:
        for row in rows(runs):
            print("| " + " | ".join(row) + " |", flush=True)
