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


def physics_rows(runs: int, physics_runs: int = 1000, n_batch: int = 256, repeats: int = 3):
    """Closed-loop physics throughput vs bare MuJoCo stepping; a sma-kalman campaign; RTF."""
    import mujoco
    import mujoco.batch
    import numpy as np
    from .plant import run_seeds
    from .simulate import simulate

    sc = scenarios.load("sma-kalman")
    plant = sc.make_plant()
    plant.reset(run_seeds(0, range(n_batch)))
    bare = mujoco.batch.Batch(plant.model, n_batch, plant.n_threads, persistent=True)
    bare.bind("ctrl")[:] = 1.0
    command = np.tile([0.3, 0.1], (n_batch, 1))
    loop, bare_time = [], []
    for _ in range(repeats):  # interleaved, best of each: the same compiled model, the same run
        loop.append(_timed(lambda: plant.advance(command)))
        bare_time.append(_timed(lambda: [bare.step(stage=mujoco.mjtStage.mjSTAGE_VEL)
                                         for _ in range(plant.n_sub)]))
    steps = n_batch * plant.n_sub
    yield (f"physics closed loop, {n_batch} runs x 50 wires", f"{steps / min(loop):,.0f} sim-steps/s",
           f"{steps / min(bare_time):,.0f} sim-steps/s (bare mujoco.batch)",
           f"{min(bare_time) / min(loop):.0%} of bare")
    wall = _timed(lambda: montecarlo(sc, physics_runs, batch_size=250))
    yield (f"sma-kalman Monte Carlo, {physics_runs} runs", f"{wall:.1f} s", "", "")
    one = _timed(lambda: simulate(sc, seed=0))
    simulated = sc.n_steps * sc.details["control_period_s"]
    yield ("sma-kalman, one N = 50 run", f"{one:.2f} s for {simulated:.0f} s simulated", "",
           f"real-time factor {simulated / one:.1f}x")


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
