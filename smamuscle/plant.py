"""The plant protocols, the sensor, and the paper's abstract plant: the Markov chain itself.

A plant holds the true ensemble of ``n_runs`` independent runs. The closed loop
(:mod:`smamuscle.simulate`) only ever calls the methods of :class:`Plant`, so the
paper's lookup-table plant and the SMA physics plant are interchangeable. A plant with
physical state (wires, a bundle in space) also satisfies :class:`PhysicalPlant`, which
is what recorders draw, and one that meters its energy and wear :class:`MeteredPlant`.

Plants are frozen configuration plus the state of the runs they simulate: nothing
derived from the configuration can go stale, and ``reset`` starts the state afresh.

Per-run seeds: run k uses ``SeedSequence(seed, spawn_key=(k,))``; its children, in
this fixed order, are ``0`` agent streams, ``1`` manufacturing variability,
``2`` sensor noise, ``3`` sensor dropout, ``4`` the bundles of a plant with more than one
(bundle b's units and wires draw from child ``b`` of it as a single bundle does from the
run seed; new subsystems are appended, so old streams never move).
"""
from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Protocol, runtime_checkable

import numpy as np

from . import ensemble
from .markov import AgentModel, with_broadcast_loss

AGENT_STREAMS, VARIABILITY, SENSOR_NOISE, SENSOR_DROPOUT, BUNDLE_STREAMS = 0, 1, 2, 3, 4
#: what :meth:`MeteredPlant.wear` gives per run (the campaign's columns of the same names)
WEAR = ("joule_energy_J", "heater_on_fraction", "actuation_cycles_mean", "actuation_cycles_max", "peak_stress_MPa")
#: the output unit of the abstract plant: multiples of one contracted unit's force
UNIT_FORCES = "unit forces"
PLANT_MODES = ("per-agent", "aggregate")


def run_seeds(seed: int, runs: Iterable[int] | np.ndarray) -> ensemble.RunSeeds:
    """The seed of each run index k: ``SeedSequence(seed, spawn_key=(k,))``."""
    return ensemble.RunSeeds(seed, runs)


def subsystem_seeds(seeds: Sequence[np.random.SeedSequence], subsystem: int):
    """Child ``subsystem`` of every run seed (same as ``seq.spawn(subsystem + 1)[-1]``)."""
    return [np.random.SeedSequence(s.entropy, spawn_key=s.spawn_key + (subsystem,)) for s in seeds]


class Plant(Protocol):
    """What the closed loop needs from a plant. Shapes lead with ``n_runs``.

    A plant with several bundles of ``n_units`` units each (the physics plant's joint)
    lays them side by side: its broadcast is ``(n_runs, bundles · n_params)``, its counts
    ``(n_runs, bundles · m)`` and its per-unit arrays ``(n_runs, bundles · n_units)``,
    bundle after bundle."""

    @property
    def agent_model(self) -> AgentModel:
        """The units' state machine."""
        ...

    @property
    def n_units(self) -> int: ...

    @property
    def output_unit(self) -> str:
        """The unit of measure(), e.g. "N", "mm", "unit forces"."""
        ...

    @property
    def control_period_s(self) -> float | None:
        """The control period; None for an abstract plant with no time scale."""
        ...

    def reset(self, seeds: Sequence[np.random.SeedSequence]) -> None:
        """Start every run relaxed, one seed per run."""

    def advance(self, broadcast_params: np.ndarray) -> None:
        """Broadcast ``(n_runs, n_params)``; every unit moves; one control period passes."""

    def measure(self) -> np.ndarray:
        """The measured output ``(n_runs,)``: what the controller sees (NaN: a dropped sample)."""

    def true_output(self) -> np.ndarray:
        """The plant's true output now ``(n_runs,)``, before the sensor (metrics use it)."""

    def counts(self) -> np.ndarray:
        """True counts per agent state ``(n_runs, m)``."""

    def keep(self, runs: np.ndarray) -> None:
        """Continue with the given subset of runs only (retired runs are dropped)."""

    def unit_states(self) -> np.ndarray | None:
        """FSM state index of every unit ``(n_runs, n_units)``, or None (aggregate mode)."""


@runtime_checkable
class PhysicalPlant(Plant, Protocol):
    """A plant with physical per-unit state and a bundle in space (what recorders draw)."""

    def unit_signals(self) -> dict:
        """Per-unit ``(n_runs, n_units)`` arrays: ``temperature_C``, ``martensite_fraction``,
        ``tension_N``, and optionally ``power_W`` (the mean Joule power over the last control
        period)."""

    def bundle_geometry(self) -> dict:
        """``wire_start``, ``wire_end`` ``(n_runs, n_units, 3)`` (m); ``hook_position``
        ``(n_runs, 3)``, ``hook_quat`` ``(n_runs, 4)`` (w, x, y, z)."""

    def bundle_static(self) -> dict:
        """Geometry that never moves: ``wire_radius_m``, ``temperature_range_C`` and, where
        there is an anchor and a hook to draw, ``anchor_position``, ``anchor_box_half_size``,
        ``hook_box_half_size`` (optionally ``hook_box_center``, ``pulley_radius_m``,
        ``pulley_half_length_m``)."""


@runtime_checkable
class SensedPlant(Protocol):
    """A plant with named sensors and named bundles (the physics plant): what recorders show
    beside the controlled output, e.g. a joint's angle and both bundles' pulls."""

    @property
    def bundle_names(self) -> tuple[str, ...]:
        """The bundles, in the order of the broadcast's and the counts' blocks."""
        ...

    def outputs(self) -> dict[str, np.ndarray]:
        """Every named sensor now, ``(n_runs,)`` each."""
        ...


@runtime_checkable
class WiredPlant(Protocol):
    """A plant that steps wires on threads (the physics plant): it sizes a Monte Carlo's blocks."""

    @property
    def wires_per_run(self) -> int:
        """The wires one run steps, every bundle's."""
        ...

    def block_runs(self, n_threads: int | None = None) -> int:
        """The runs it steps best together on ``n_threads`` (default its own)."""
        ...


@runtime_checkable
class MeteredPlant(Protocol):
    """A plant that meters the energy and wear of its runs (the physics plant)."""

    def wear(self) -> dict:
        """Per run since ``reset``, retired runs included (in the order of the seeds), a
        ``(runs,)`` array for each of :data:`WEAR`: the Joule energy of all units (J), the
        fraction of unit-time their heaters carried current, each unit's actuation cycles
        (off → on switches of its current; mean and max over the units) and the largest
        wire stress (MPa, every physics step), over the control periods the run was simulated."""


@dataclass(frozen=True)
class Sensor:
    """The measurement chain and its faults: a latency of ``latency_periods`` whole control
    periods, a constant ``bias`` and a ``drift_per_step`` that grows by one step each
    control period (both in the output's unit), additive Gaussian noise of ``noise_sd``,
    and ``dropout``: the probability that a sample is missing, which arrives as NaN."""

    noise_sd: float = 0.0
    latency_periods: int = 0
    bias: float = 0.0
    drift_per_step: float = 0.0
    dropout: float = 0.0

    def __post_init__(self):
        if not (np.isfinite(self.noise_sd) and self.noise_sd >= 0):
            raise ValueError(f"sensor noise_sd must be a finite number >= 0, got {self.noise_sd}")
        for name in ("bias", "drift_per_step"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"sensor {name} must be a finite number, got {getattr(self, name)}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"sensor dropout must be a probability in [0, 1), got {self.dropout}")
        if isinstance(self.latency_periods, bool) or int(self.latency_periods) != self.latency_periods \
                or self.latency_periods < 0:
            raise ValueError(f"sensor latency_periods must be an integer >= 0, got {self.latency_periods}")


class SensorReadings:
    """The sensor's state over a batch of runs: the delay line and the noise streams.

    Noise at period p is Box-Muller of the p-th draws of two SplitMix64 streams per run
    (child ``SENSOR_NOISE`` of the run's seed), a dropout the p-th draw of one stream
    (child ``SENSOR_DROPOUT``), so neither depends on the batch.
    """

    def __init__(self, sensor: Sensor, seeds, output: np.ndarray):
        self.sensor = sensor
        noisy, drops = sensor.noise_sd > 0, sensor.dropout > 0   # keys for 10,000 runs cost ~0.1 s
        self.keys = ensemble.stream_keys(seeds, 2, SENSOR_NOISE) if noisy else None
        self.drop_keys = ensemble.stream_keys(seeds, 1, SENSOR_DROPOUT) if drops else None
        self.history = [output] * (sensor.latency_periods + 1)
        self.period = 0

    def push(self, output: np.ndarray) -> None:
        """The true output at the end of a control period."""
        self.history = self.history[1:] + [output]
        self.period += 1

    def read(self) -> np.ndarray:
        sensor, y = self.sensor, self.history[0]
        if sensor.bias or sensor.drift_per_step:
            y = y + (sensor.bias + sensor.drift_per_step * self.period)
        if self.keys is not None:                   # noise_sd > 0
            u = ensemble.uniforms(self.keys, self.period)
            y = y + sensor.noise_sd * np.sqrt(-2 * np.log1p(-u[:, 0])) * np.cos(2 * np.pi * u[:, 1])
        if self.drop_keys is not None:              # dropout > 0
            y = np.where(ensemble.uniforms(self.drop_keys, self.period)[:, 0] < sensor.dropout, np.nan, y)
        return y

    def keep(self, runs) -> None:
        self.keys = None if self.keys is None else self.keys[runs]
        self.drop_keys = None if self.drop_keys is None else self.drop_keys[runs]
        self.history = [h[runs] for h in self.history]


def check_unit_faults(dead_fraction: float, broadcast_loss: float) -> None:
    if not 0.0 <= dead_fraction <= 1.0:
        raise ValueError(f"dead_fraction must be a fraction in [0, 1], got {dead_fraction}")
    if not 0.0 <= broadcast_loss < 1.0:
        raise ValueError(f"broadcast_loss must be a probability in [0, 1), got {broadcast_loss}")


def dead_units(dead_fraction: float, n_units: int) -> int:
    return int(round(dead_fraction * n_units))


@dataclass(frozen=True)
class MarkovPlant:
    """The abstract plant of the paper (Sec. V): units run ``agent_model`` and output
    its force row exactly, with no physics (in :data:`UNIT_FORCES`).

    ``mode="per-agent"`` moves every unit with its own stream (on ``n_threads`` threads
    for large batches; results do not depend on it);
    ``mode="aggregate"`` moves only the counts (eq 10-11), vectorised over the runs, from
    streams of each run's own (:func:`~smamuscle.ensemble.step_counts`).

    Unit faults: ``dead_fraction`` of the units (the first round(f·N); units are
    exchangeable) are broken: their FSM runs but they give no output. Each unit misses a
    broadcast with probability ``broadcast_loss`` q and then keeps its state, so a unit
    moves by A_eff = (1 − q) A(u) + q I (one draw per unit: the same law).
    """

    agent_model: AgentModel
    n_units: int
    mode: str = "per-agent"
    sensor: Sensor = Sensor()
    output_unit: str = UNIT_FORCES
    control_period_s: float | None = None
    dead_fraction: float = 0.0
    broadcast_loss: float = 0.0
    n_threads: int = 1
    _run: SimpleNamespace = field(default_factory=SimpleNamespace, init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.mode not in PLANT_MODES:
            raise ValueError(f"mode must be one of {', '.join(PLANT_MODES)}, got {self.mode!r}")
        if isinstance(self.n_units, bool) or int(self.n_units) != self.n_units or self.n_units < 1:
            raise ValueError(f"n_units must be an integer >= 1, got {self.n_units!r}")
        check_unit_faults(self.dead_fraction, self.broadcast_loss)
        if isinstance(self.n_threads, bool) or int(self.n_threads) != self.n_threads or self.n_threads < 1:
            raise ValueError(f"n_threads must be an integer >= 1, got {self.n_threads!r}")

    @property
    def n_dead(self) -> int:
        """The broken units (the first ``n_dead``)."""
        return dead_units(self.dead_fraction, self.n_units)

    @functools.cached_property
    def _force(self) -> np.ndarray:
        return np.asarray(self.agent_model.force_row, dtype=float)

    @functools.cached_property
    def _support(self) -> np.ndarray:
        return self.agent_model.support

    def reset(self, seeds):
        run, m = self._run, self.agent_model.n_states
        run.step = 0
        if self.mode == "per-agent":
            run.keys = ensemble.stream_keys(seeds, self.n_units, AGENT_STREAMS)
            run.states = np.zeros((len(seeds), self.n_units), dtype=np.int8)
            run.counts = ensemble.counts_of(run.states, m)
        else:
            splits = self._support.shape[1] - 1              # one stream per run, block, column and split
            run.keys = ensemble.stream_keys(seeds, 2 * m * splits, AGENT_STREAMS).reshape(len(seeds), 2, m, splits)
            run.counts = np.zeros((len(seeds), m), dtype=np.int64)
            run.counts[:, 0] = self.n_units - self.n_dead
            run.dead = np.zeros((len(seeds), m), dtype=np.int64)        # the broken units' counts
            run.dead[:, 0] = self.n_dead
        run.sensor = SensorReadings(self.sensor, seeds, self.true_output())

    def advance(self, broadcast_params):
        run = self._run
        A = with_broadcast_loss(self.agent_model.transition_matrix(broadcast_params), self.broadcast_loss)
        if self.mode == "per-agent":
            run.states, run.counts = ensemble.advance_agents(run.states, run.keys, run.step, A,
                                                             self.agent_model.n_states, self._support, self.n_threads)
        else:
            run.counts = ensemble.step_counts(run.counts, A, run.keys[:, 0], run.step, self._support)
            if self.n_dead:
                run.dead = ensemble.step_counts(run.dead, A, run.keys[:, 1], run.step, self._support)
        run.step += 1
        run.sensor.push(self.true_output())

    def true_output(self) -> np.ndarray:
        """The working units' output (broken units give none)."""
        run = self._run
        if self.mode == "per-agent" and self.n_dead:
            working = ensemble.counts_of(run.states[:, self.n_dead:], self.agent_model.n_states)
            return (working * self._force).sum(axis=-1)
        return (run.counts * self._force).sum(axis=-1)

    def measure(self):
        return self._run.sensor.read()

    def counts(self):
        """True counts of every unit, broken ones included."""
        run = self._run
        return run.counts + run.dead if self.mode == "aggregate" else run.counts.copy()

    def unit_states(self):
        return self._run.states.copy() if self.mode == "per-agent" else None

    def keep(self, runs):
        run = self._run
        run.counts = run.counts[runs]
        if self.mode == "aggregate":
            run.dead = run.dead[runs]
        run.sensor.keep(runs)
        run.keys = run.keys[runs]
        if self.mode == "per-agent":
            run.states = run.states[runs]
