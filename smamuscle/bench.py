"""``smamuscle bench``: timings as rows with stable ids, printed as a table or written as JSON.

Ratios within one run are what count: absolute times vary between runs and machines.
Each row is measured by one function of :data:`ROWS`; rows that share a measurement
(the two paper policies and their sum) compute it once per invocation.
"""
from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from . import catalog
from .estimate import with_engine
from .montecarlo import montecarlo
from .plant import run_seeds
from .progress import ProgressBar
from .simulate import closed_loop, simulate, versions


@dataclass(frozen=True)
class Row:
    """One benchmark: ``value`` in ``unit`` against an optional reference, and their ratio."""

    id: str
    what: str
    value: float
    unit: str
    reference: str = ""
    reference_value: float | None = None
    ratio: float | None = None
    ratio_text: str = ""

    def cells(self) -> tuple[str, str, str, str]:
        """benchmark | smamuscle | reference | ratio, as the README table shows them."""
        value = f"{self.value:,.0f} {self.unit}" if self.value >= 1000 else f"{self.value:.2f} {self.unit}"
        ref = ""
        if self.reference_value is not None:
            ref = (f"{self.reference_value:,.0f} {self.unit}" if self.reference_value >= 1000
                   else f"{self.reference_value:.2f} {self.unit}") + f" ({self.reference})"
        return self.what, value, ref, self.ratio_text

    def to_json(self) -> dict:
        row = asdict(self)
        row.pop("ratio_text")
        return row


def _period_s(plant) -> float:
    """The control period of a physics plant (an abstract plant has none)."""
    if plant.control_period_s is None:
        raise ValueError("this row needs a physics plant, which has a control period")
    return plant.control_period_s


def _timed(fn) -> float:
    started = time.perf_counter()
    fn()
    return time.perf_counter() - started


def _timed_warm(sc, setup) -> float:
    """Seconds of run 0 of seed 0 of ``sc``, after one step that loads the compiled wire
    kernels (the first call in a process does), so that the row times the run, not the
    load, whichever rows ran before it."""
    simulate(sc, seed=0, setup=setup, n_steps=1)
    return _timed(lambda: simulate(sc, seed=0, setup=setup))


def _filterpy_loop(scenario):
    """The same scenario with a per-run filterpy estimator (the plain reference loop)."""
    from dataclasses import replace

    def build(p):
        setup = scenario.build(p)
        return replace(setup, estimator=with_engine(setup.estimator, "filterpy"))
    return replace(scenario, build=build)


class Bench:
    """The measurements of one ``smamuscle bench`` invocation (shared ones are cached)."""

    def __init__(self, runs: int = 10_000, physics_runs: int = 1000, physics_batch: int = 512,
                 physics_periods: int = 6, repeats: int = 3):
        self.runs, self.physics_runs = runs, physics_runs
        self.physics_batch, self.physics_periods, self.repeats = physics_batch, physics_periods, repeats
        self._paper: dict = {}
        self._costs: dict = {}

    def paper(self, name: str) -> tuple[float, float]:
        """Seconds of ``runs`` runs: batched engine, and a per-run loop around filterpy (measured once)."""
        if name not in self._paper:
            fast = _timed(lambda: montecarlo(catalog.load(name), self.runs))
            slow = _timed(lambda: montecarlo(_filterpy_loop(catalog.load(name)), self.runs, batch_size=1))
            self._paper[name] = fast, slow
        return self._paper[name]

    def paper_row(self, row_id: str, names: tuple[str, ...], what: str) -> Row:
        fast, slow = (sum(t) for t in zip(*(self.paper(n) for n in names)))
        return Row(row_id, what, fast, "s", "per-run loop, filterpy", slow, slow / fast, f"{slow / fast:.0f}x")

    def physics_closed_loop(self, row_id: str = "physics_closed_loop", name: str = "sma-kalman",
                            note: str = "") -> Row:
        """Closed-loop throughput against bare mujoco.batch stepping of the same model at the
        same step (the isometric scene has no degree of freedom: its loop steps no MuJoCo)."""
        n, periods = self.physics_batch, self.physics_periods
        loop, bare, n_sub = _closed_loop_against_bare(catalog.load(name), n, periods, self.repeats)
        steps = n * n_sub * periods
        return Row(row_id, f"physics closed loop ({name}{note}), {n} runs x 50 wires, {periods} periods",
                   steps / loop, "sim-steps/s", "bare mujoco.batch", steps / bare, bare / loop,
                   f"{bare / loop:.0%} of bare")

    def sma_kalman_montecarlo(self) -> Row:
        return self._physics_montecarlo("sma_kalman_mc_1000", "sma-kalman")

    def _physics_montecarlo(self, row_id: str, name: str) -> Row:
        """``smamuscle montecarlo NAME --runs R``: on its default worker processes."""
        from .campaign import montecarlo_on_workers, montecarlo_workers
        from .campaign_executors import cores
        sc = catalog.load(name)
        workers = montecarlo_workers(sc, self.physics_runs, cores())
        wall = _timed(lambda: montecarlo_on_workers(sc, self.physics_runs))
        on = f"{workers} worker processes" if workers > 1 else "one process"
        return Row(row_id, f"{name} Monte Carlo, {self.physics_runs} runs ({on})", wall, "s")

    def sma_kalman_single_run(self) -> Row:
        sc = catalog.load("sma-kalman")
        setup = sc.setup()
        one = _timed_warm(sc, setup)
        simulated = setup.n_steps * _period_s(setup.plant)
        return Row("sma_kalman_single_run", f"sma-kalman, one N = 50 run ({simulated:.0f} s simulated)", one, "s",
                   ratio=simulated / one, ratio_text=f"real-time factor {simulated / one:.1f}x")

    def physics_joint_single_run(self) -> Row:
        sc = catalog.load("sma-joint-step")
        setup = sc.setup()
        one = _timed_warm(sc, setup)
        simulated = setup.n_steps * _period_s(setup.plant)
        return Row("physics_joint_single_run", f"sma-joint-step, one run of 2 x {setup.plant.n_units} wires "
                   f"({simulated:.0f} s simulated)", one, "s", ratio=simulated / one,
                   ratio_text=f"real-time factor {simulated / one:.1f}x")

    def physics_joint_montecarlo(self) -> Row:
        return self._physics_montecarlo("physics_joint_mc_1000", "sma-joint-step")

    def recording_overhead(self) -> Row:
        """Wall time of one recorded sma-kalman run (to a temporary .rrd) vs the same run unrecorded."""
        from .viz.streams import record_run
        sc = catalog.load("sma-kalman")
        n_steps = sc.setup().n_steps
        plain, recorded = [], []
        with tempfile.TemporaryDirectory() as tmp:
            for _ in range(self.repeats):  # interleaved, best of each
                plain.append(_timed(lambda: simulate(sc, 0, n_steps=n_steps)))
                recorded.append(_timed(lambda: record_run(sc, 0, 0, Path(tmp) / "b.rrd", n_steps=n_steps)))
        t_rec, t_plain = min(recorded), min(plain)
        return Row("recording_overhead", f"recording overhead, sma-kalman, {n_steps} steps", t_rec, "s",
                   "no recording", t_plain, t_rec / t_plain, f"{100 * (t_rec / t_plain - 1):+.1f} %")


    # --- scale in N (issue: campaigns at scale) -------------------------------------------

    def step_cost_us(self, name: str, n: int, mode: str | None = None, **values) -> float:
        """Microseconds per run per control step of ``name``'s closed loop at N = ``n`` (best of
        the repeats; the batch is sized to about 2·10^6 agent-steps per step, 2·10^5 wires)."""
        key = (name, n, mode, tuple(sorted(values.items())))
        if key not in self._costs:
            changes = {"n_units": n, "y_ref": 0.6 * n * (1.592 if name.startswith("sma") else 1.0), **values}
            if mode:
                changes["plant_mode"] = mode
            setup = catalog.load(name).with_parameters(**changes).setup()
            budget = 200_000 if name.startswith("sma") else 2_000_000
            runs = 1000 if mode == "aggregate" else max(1, min(1000, budget // n))
            steps = 10 if name.startswith("sma") else 20
            y_ref = setup.reference_values(steps)
            best = min(_timed(lambda: closed_loop(setup.plant, setup.estimator, setup.policy, y_ref,
                                                  run_seeds(0, range(runs)))) for _ in range(self.repeats))
            self._costs[key] = best / runs / steps * 1e6
        return self._costs[key]

    def step_cost_row(self, plant: str, n: int) -> Row:
        name, mode = {"per_agent": ("paper-kalman", "per-agent"), "aggregate": ("paper-kalman", "aggregate"),
                      "physics": ("sma-kalman", None)}[plant]
        label = {"per_agent": "Markov plant, per-agent", "aggregate": "Markov plant, aggregate",
                 "physics": "physics plant (isometric)"}[plant]
        return Row(f"step_cost_{plant}_{_short(n)}", f"cost per control step: {label}, N = {n:,}",
                   self.step_cost_us(name, n, mode), "µs/run-step")

    def markov_per_agent(self) -> Row:
        n = 10**6
        both = self.step_cost_us("paper-kalman", n, "per-agent", n_threads=2)
        one = self.step_cost_us("paper-kalman", n, "per-agent", n_threads=1)
        rate, single = n / both, n / one
        return Row("markov_per_agent_1e6", "Markov plant, per-agent, closed loop at N = 10^6, 2 threads",
                   rate, "M agent-steps/s", "1 thread", single, rate / single, f"{rate / single:.2f}x")

    def markov_aggregate_flat(self) -> Row:
        big, small = (self.step_cost_us("paper-kalman", n, "aggregate") for n in (10**9, 50))
        per_agent = self.step_cost_us("paper-kalman", 50, "per-agent")
        return Row("markov_aggregate_flat", "aggregate mode: cost per step at N = 10^9 over N = 50 "
                   f"(at N = 50 it runs {per_agent / small:.1f}x as fast as per-agent)", big, "µs/run-step",
                   "N = 50", small, big / small, f"{big / small:.2f}")

    def physics_fascicles(self) -> Row:
        n = 10**4
        sc = catalog.load("sma-spring-staircase").with_parameters(n_units=n, y_ref=44.0 * n / 50,
                                                                   y_ref_start=28.0 * n / 50)
        setup = sc.setup()
        periods = 20
        wall = min(_timed(lambda: simulate(sc, 0, n_steps=periods, setup=setup)) for _ in range(self.repeats))
        simulated = periods * _period_s(setup.plant)
        from .physics.plant import PhysicsPlant
        assert isinstance(setup.plant, PhysicsPlant)
        tendons = setup.plant.bundle.n_tendons
        return Row("physics_fascicles_1e4", f"physics plant, one N = 10^4 spring-rig run on "
                   f"{tendons} fascicle tendons ({simulated:.0f} s simulated)", wall, "s",
                   ratio=simulated / wall, ratio_text=f"real-time factor {simulated / wall:.1f}x")

    def sma_kalman_montecarlo_10000(self) -> Row:
        wall = _timed(lambda: montecarlo(catalog.load("sma-kalman"), 10_000))
        return Row("sma_kalman_mc_10000", "sma-kalman Monte Carlo, 10,000 runs (one process)", wall, "s")

    def dask_overhead(self) -> Row:
        """The same campaign on a 2-worker Dask LocalCluster and on the local executor (2 processes),
        interleaved twice, the best of each (this machine's timings vary by ±20 % between runs)."""
        from . import campaign
        from . import campaign_executors as executors
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "bench.toml"
            path.write_text(DASK_CAMPAIGN)
            spec = campaign.read_checked(path)
            times = {"local": np.inf, "dask": np.inf}
            for repeat in range(2):
                for name, make in (("local", lambda: executors.Processes(2)),
                                   ("dask", lambda: executors.Dask(workers=2))):
                    executor = make()
                    try:
                        out = Path(tmp) / f"{name}-{repeat}"
                        times[name] = min(times[name], _timed(lambda executor=executor, out=out: campaign.run(
                            spec, out, executor, progress=False)))
                    finally:
                        executor.close()
        ratio = times["dask"] / times["local"]
        return Row("dask_overhead", f"campaign of {len(spec.cells)} x {spec.runs} sma-kalman runs, Dask "
                   "LocalCluster (2 workers)", times["dask"], "s", "local executor, 2 processes",
                   times["local"], ratio, f"{ratio:.2f}")


#: the campaign the dask_overhead row runs twice (about 30 s on 2 cores)
DASK_CAMPAIGN = """\
scenario = "sma-kalman"
runs = 2500
seed = 0
chunk_runs = 250

[grid]
sensor_noise_sd = [0.0, 0.2, 0.4, 0.6]
dead_fraction = [0.0, 0.1]
"""


def _short(n: int) -> str:
    for power, suffix in ((9, "1e9"), (6, "1e6"), (4, "1e4")):
        if n == 10**power:
            return suffix
    return f"{n // 1000}k" if n >= 1000 else str(n)


#: cost per control step against N, for each plant and mode (where it applies)
STEP_COSTS = [("per_agent", n) for n in (50, 500, 5000, 50_000, 10**6)] + \
    [("aggregate", n) for n in (50, 500, 5000, 50_000, 10**6, 10**9)] + [("physics", n) for n in (50, 500, 5000)]


#: row id -> how to measure it (the scale rows first: they measure both cores, which the
#: physics rows' MuJoCo threads and the filterpy loops can leave less idle)
ROWS = {
    "markov_per_agent_1e6": Bench.markov_per_agent,
    "markov_aggregate_flat": Bench.markov_aggregate_flat,
    "paper_mc_two_state_10k": lambda b: b.paper_row("paper_mc_two_state_10k", ("paper-two-state",),
                                                    f"paper-two-state Monte Carlo, {b.runs} runs"),
    "paper_mc_kalman_10k": lambda b: b.paper_row("paper_mc_kalman_10k", ("paper-kalman",),
                                                 f"paper-kalman Monte Carlo, {b.runs} runs"),
    "paper_mc_both_10k": lambda b: b.paper_row("paper_mc_both_10k", ("paper-two-state", "paper-kalman"),
                                               f"both paper policies, {b.runs} runs each"),
    "physics_closed_loop": lambda b: b.physics_closed_loop(note=", no MuJoCo step: nothing to integrate"),
    "physics_closed_loop_isotonic": lambda b: b.physics_closed_loop("physics_closed_loop_isotonic",
                                                                    "sma-isotonic-staircase"),
    "sma_kalman_mc_1000": Bench.sma_kalman_montecarlo,
    "sma_kalman_single_run": Bench.sma_kalman_single_run,
    "physics_joint_single_run": Bench.physics_joint_single_run,
    "physics_joint_mc_1000": Bench.physics_joint_montecarlo,
    "recording_overhead": Bench.recording_overhead,
    "physics_fascicles_1e4": Bench.physics_fascicles,
    "sma_kalman_mc_10000": Bench.sma_kalman_montecarlo_10000,
    "dask_overhead": Bench.dask_overhead,
    **{f"step_cost_{plant}_{_short(n)}": (lambda b, plant=plant, n=n: b.step_cost_row(plant, n))
       for plant, n in STEP_COSTS},
}


def _closed_loop_against_bare(sc, n_batch: int, periods: int, repeats: int):
    """Seconds of ``periods`` control periods of the ``sc`` closed loop on ``n_batch`` runs
    (estimator, policy and plant), and of bare ``mujoco.batch`` stepping of the same compiled
    model on as many threads, interleaved period by period; each period's best of ``repeats``
    (the same seed, so the same work)."""
    import mujoco
    import mujoco.batch

    setup = sc.setup()
    plant = setup.plant
    bare = mujoco.batch.Batch(plant.bundle.model, n_batch, plant.n_threads, persistent=True)
    bare.bind("ctrl")[:] = 1.0
    loop_s, bare_s = np.full((repeats, periods), np.inf), np.full((repeats, periods), np.inf)

    def bare_period():
        for _ in range(plant.n_sub):
            bare.step(stage=mujoco.mjtStage.mjSTAGE_VEL)

    for r in range(repeats):
        mark = [0.0]

        def interleave(step, r=r, mark=mark):   # an observer: it runs before each period's advance
            if step.t > 0:
                loop_s[r, step.t - 1] = time.perf_counter() - mark[0]
            if step.t < periods:
                bare_s[r, step.t] = _timed(bare_period)
            mark[0] = time.perf_counter()

        closed_loop(plant, setup.estimator, setup.policy, setup.reference_values(periods + 1),
                    run_seeds(0, range(n_batch)), observers=(interleave,))
    return loop_s.min(axis=0).sum(), bare_s.min(axis=0).sum(), plant.n_sub


def machine() -> dict:
    """Where the numbers were measured."""
    return {"platform": platform.platform(), "machine": platform.machine(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "versions": versions()}


def check_row_ids(row_ids) -> None:
    """Refuse an unknown row id, naming the valid ones."""
    unknown = [r for r in (row_ids or ()) if r not in ROWS]
    if unknown:
        raise ValueError(f"unknown benchmark row {unknown[0]!r}; rows: {', '.join(ROWS)}")


#: wall seconds of each row on this 2-core machine (``wall_seconds`` of a ``smamuscle bench
#: --json``), scaled to a probe of :data:`PROBE_SECONDS` (a row measured at a probe of p s
#: counts its seconds × PROBE_SECONDS / p); the rows that reuse another's measurement
#: (:class:`Bench`) as if alone
ROW_SECONDS = {
    "markov_per_agent_1e6": 9.9, "markov_aggregate_flat": 2.6, "paper_mc_two_state_10k": 75.0,
    "paper_mc_kalman_10k": 70.0, "paper_mc_both_10k": 145.0, "physics_closed_loop": 12.0,
    "physics_closed_loop_isotonic": 125.0, "sma_kalman_mc_1000": 4.5,
    # these three at stop 36, at a 0.052 s probe: 0.49 s, 3.3 s and 294 s
    "sma_kalman_single_run": 1.1, "physics_joint_single_run": 7.6, "physics_joint_mc_1000": 670.0,
    "recording_overhead": 5.0, "physics_fascicles_1e4": 7.4, "sma_kalman_mc_10000": 38.0, "dask_overhead": 487.0,
    "step_cost_per_agent_50": 1.0, "step_cost_per_agent_500": 2.2, "step_cost_per_agent_5k": 5.5,
    "step_cost_per_agent_50k": 4.8, "step_cost_per_agent_1e6": 5.7, "step_cost_aggregate_50": 1.0,
    "step_cost_aggregate_500": 0.9, "step_cost_aggregate_5k": 0.9, "step_cost_aggregate_50k": 0.8,
    "step_cost_aggregate_1e6": 0.6, "step_cost_aggregate_1e9": 1.0, "step_cost_physics_50": 11.0,
    "step_cost_physics_500": 29.0, "step_cost_physics_5k": 27.0,
}
#: rows that cost nothing when the rows they reuse run too
REUSES = {"paper_mc_both_10k": ("paper_mc_two_state_10k", "paper_mc_kalman_10k")}
#: the rows that take seconds (under a minute together here): ``smamuscle bench --quick``
QUICK_ROWS = ("markov_per_agent_1e6", "markov_aggregate_flat", "physics_closed_loop", "sma_kalman_mc_1000",
              "sma_kalman_single_run", "recording_overhead")
#: seconds of :func:`probe` when :data:`ROW_SECONDS` were measured
PROBE_SECONDS = 0.12


def probe() -> float:
    """Seconds of a small fixed workload (the best of 3): the machine's speed now."""
    scenario = catalog.load("paper-kalman")
    return min(_timed(lambda: montecarlo(scenario, 1000)) for _ in range(3))


def estimate_seconds(row_ids=None, runs: int = 10_000, scale: float = 1.0) -> float:
    """The rows' expected wall time: :data:`ROW_SECONDS` (the paper rows' per ``runs``) × ``scale``."""
    ids = list(row_ids or ROWS)
    paid = [r for r in ids if not (r in REUSES and set(ids).issuperset(REUSES[r]))]
    return scale * sum(ROW_SECONDS[r] * (runs / 10_000 if r.startswith("paper_") else 1.0) for r in paid)


def estimate_line(row_ids=None, runs: int = 10_000) -> str:
    """One line: how many rows, and how long they should take here (scaled by :func:`probe`)."""
    measured = probe()
    scale = measured / PROBE_SECONDS
    seconds = estimate_seconds(row_ids, runs, scale)
    n = len(row_ids or ROWS)
    return (f"smamuscle bench: {n} row{'s' if n != 1 else ''}, about {_duration(seconds)} (the table's estimate "
            f"scaled by {scale:.2f}: a {measured:.2f} s probe here, {PROBE_SECONDS:.2f} s where it was measured)")


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.0f} min"


def run_benchmarks(row_ids=None, runs: int = 10_000, echo=None, progress: bool = False):
    """Measure the rows named (default: all, in table order), echoing the table as it fills;
    with ``progress``, a bar on a terminal, one tick per row. Returns the rows and the wall
    seconds each took (by id)."""
    check_row_ids(row_ids)
    echo = echo or (lambda line: tqdm.write(line, file=sys.stdout))   # clears the bar first
    ids = list(row_ids or ROWS)
    bench, rows, seconds = Bench(runs), [], {}
    echo("| benchmark | smamuscle | reference | ratio |")
    echo("|---|---|---|---|")
    with ProgressBar(len(ids), "rows", enabled=progress, description="bench") as bar:
        for row_id in ids:
            bar.note(row_id)
            started = time.perf_counter()
            rows.append(ROWS[row_id](bench))
            seconds[row_id] = time.perf_counter() - started
            bar.set_done(len(rows))
            echo("| " + " | ".join(rows[-1].cells()) + " |")
    return rows, seconds
