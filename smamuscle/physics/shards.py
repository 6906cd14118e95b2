"""Many runs of one compiled model on ``mujoco.batch``, split into per-thread shards.

The runs are split into up to ``n_threads`` contiguous shards (at least
:data:`MIN_RUNS_PER_THREAD` runs each), each on its own single-threaded
:class:`mujoco.batch.Batch` and stepped in its own thread. MuJoCo releases the GIL, and
the shards take turns in a NumPy part that holds the GIL (:attr:`Shards.numpy_turn`),
which staggers them: on two cores one shard's NumPy overlaps the other's MuJoCo step (a
compiled wire step releases the GIL, and needs no turns). A single shard
uses MuJoCo's own ``n_threads`` threads. Nothing a run computes depends on the split, so
a run's trace is the same on any number of threads and after other runs retire.

Each shard also carries an opaque per-run ``state`` of the caller's (the wires of its
runs), which must offer ``take(rows)``.
"""
from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Generic, Protocol, TypeVar

import mujoco
import mujoco.batch
import numpy as np

#: a batch is split into shards of at least this many runs (fewer share one Batch on
#: MuJoCo's own threads, which is faster for them)
MIN_RUNS_PER_THREAD = 64
#: a Monte Carlo block's wires per thread: the wire step's arrays then stay in the core's
#: cache (250 joint runs a block, 25,000 wires, took 1.27x as long a run as blocks of 50)
BLOCK_WIRES_PER_THREAD = 10_000
#: shards that retirement left with fewer runs than this are stepped one after another:
#: a thread hand-off every physics step costs more than it saves (measured: at 8 runs a
#: shard 0.87 s threaded vs 0.60 s in turn; at 16, 0.78 vs 0.92; at 32, 1.0 vs 1.6)
MIN_RUNS_THREADED = 16
#: MjData fields bound to every shard's Batch, used in every physics step
STEP_FIELDS = ("ctrl", "ten_length")
#: MjData fields read once per control period (the output, and what observers draw); a
#: bound output is copied out after every step, which would cost ~8 % of the stepping
PERIOD_FIELDS = ("qpos", "sensordata", "site_xpos", "xpos", "xquat")


class RunState(Protocol):
    """The caller's state of a block of runs."""

    @property
    def n_runs(self) -> int: ...

    def take(self, rows: np.ndarray): ...


S = TypeVar("S", bound=RunState)


@dataclass
class Shard(Generic[S]):
    """A contiguous block of runs: its Batch, bound fields and the caller's per-run state.

    ``active`` lists the batch's simulations still running (retired runs stay in the
    Batch and are no longer stepped); ``state`` and ``period_data`` hold active rows
    only, the bound ``fields`` every simulation.
    """

    batch: mujoco.batch.Batch
    fields: dict
    state: S
    active: np.ndarray
    period_data: dict = field(default_factory=dict)
    _data: mujoco.MjData | None = None

    @property
    def everyone(self) -> bool:
        """True while no run of the shard has retired (then whole arrays are stepped)."""
        return self.active.size == self.batch.nsim

    def read_period_data(self) -> None:
        """Copy :data:`PERIOD_FIELDS` of the active simulations out of the Batch."""
        if self._data is None:
            self._data = mujoco.MjData(self.batch.model)
        data = self._data
        self.period_data = {name: np.empty((self.active.size,) + getattr(data, name).shape)
                            for name in PERIOD_FIELDS}
        for row, sim in enumerate(self.active):
            self.batch.get_data(int(sim), data)
            for name, values in self.period_data.items():
                values[row] = getattr(data, name)

    def keep(self, rows: np.ndarray) -> None:
        self.active = self.active[rows]
        self.period_data = {name: values[rows] for name, values in self.period_data.items()}
        self.state = self.state.take(rows)


class Shards(Generic[S]):
    """The shards of one batch of runs, and the threads that step them."""

    def __init__(self, model: mujoco.MjModel, states: list[S], n_threads: int):
        """One shard per entry of ``states`` (each the caller's state of a block of runs)."""
        self.n_threads = n_threads
        self.numpy_turn = threading.Lock()
        self._pool: ThreadPoolExecutor | None = None
        batch_threads = n_threads if len(states) == 1 else 1      # one shard: MuJoCo's own threads
        self.shards = [self._new_shard(model, state, batch_threads) for state in states]

    @staticmethod
    def split(n_runs: int, n_threads: int) -> list[np.ndarray]:
        """The run blocks: as many shards as threads, with at least MIN_RUNS_PER_THREAD each."""
        n_shards = max(1, min(n_threads, n_runs // MIN_RUNS_PER_THREAD))
        return np.array_split(np.arange(n_runs), n_shards)

    @staticmethod
    def _new_shard(model, state: S, threads: int) -> Shard[S]:
        batch = mujoco.batch.Batch(model, state.n_runs, threads, persistent=True)
        fields = {name: batch.bind(name) for name in STEP_FIELDS}   # before the first call, or outputs read 0
        batch.reset()
        return Shard(batch, fields, state, np.arange(state.n_runs))

    @property
    def n_active(self) -> int:
        return sum(s.active.size for s in self.shards)

    def first_rows(self) -> list[int]:
        """Row of every shard's first active run in the (n_runs, ...) arrays of the whole batch."""
        return [0] + list(np.cumsum([s.active.size for s in self.shards])[:-1])

    def run(self, work) -> None:
        """``work(shard, first_row)`` for every shard with active runs: in parallel threads,
        or one after another when a shard has too few runs left to be worth a thread
        hand-off every step. All finish before the first failure is raised."""
        busy = [(s, r) for s, r in zip(self.shards, self.first_rows()) if s.active.size]
        if len(busy) > 1 and min(s.active.size for s, _ in busy) >= MIN_RUNS_THREADED:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self.n_threads, thread_name_prefix="smamuscle-shard")
            futures = [self._pool.submit(work, s, r) for s, r in busy]
            wait(futures)
            for future in futures:
                future.result()
        else:
            for s, r in busy:
                work(s, r)

    def keep(self, runs: np.ndarray) -> None:
        """Keep ``runs``, increasing positions among the active runs."""
        for shard, first in zip(self.shards, self.first_rows()):
            shard.keep(runs[(runs >= first) & (runs < first + shard.active.size)] - first)

    def gather(self, get) -> np.ndarray:
        """``get(shard)`` of every shard, concatenated along the run axis."""
        return np.concatenate([get(s) for s in self.shards])

    def first_warning(self):
        """``(run position, warning kind, lastinfo)`` of the first MuJoCo warning, or None."""
        for shard, first in zip(self.shards, self.first_rows()):
            counts = shard.batch.warning[shard.active, :, 1]          # [lastinfo, number] per warning
            warned = np.flatnonzero((counts > 0).any(axis=-1))
            if warned.size:
                run, kind = int(warned[0]), int(np.flatnonzero(counts[warned[0]])[0])
                return first + run, mujoco.mjtWarning(kind), int(shard.batch.warning[shard.active[run], kind, 0])
        return None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
