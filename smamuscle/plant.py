"""The plant protocol, and the paper's abstract plant: the Markov chain itself.

A plant holds the true ensemble of ``n_runs`` independent runs. The closed loop
(:mod:`smamuscle.simulate`) only ever calls the methods of :class:`Plant`, so the
paper's lookup-table plant and the SMA physics plant are interchangeable.

Per-run seeds: run k uses ``SeedSequence(seed, spawn_key=(k,))``; its children, in
this fixed order, are ``0`` agent streams, ``1`` manufacturing variability,
``2`` sensor noise (new subsystems are appended, so old streams never move).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from . import ensemble
from .markov import AgentModel

AGENT_STREAMS, VARIABILITY, SENSOR_NOISE = 0, 1, 2


def run_seeds(seed: int, runs: Sequence[int]) -> list[np.random.SeedSequence]:
    """The seed of each run index k: ``SeedSequence(seed, spawn_key=(k,))``."""
    return [np.random.SeedSequence(seed, spawn_key=(int(k),)) for k in runs]


def subsystem_seeds(seeds: Sequence[np.random.SeedSequence], subsystem: int):
    """Child ``subsystem`` of every run seed (same as ``seq.spawn(subsystem + 1)[-1]``)."""
    return [np.random.SeedSequence(s.entropy, spawn_key=s.spawn_key + (subsystem,)) for s in seeds]


class Plant(Protocol):
    """What the closed loop needs from a plant. Shapes lead with ``n_runs``."""

    agent_model: AgentModel
    n_units: int

    def reset(self, seeds: Sequence[np.random.SeedSequence]) -> None:
        """Start every run relaxed, one seed per run."""

    def advance(self, broadcast_params: np.ndarray) -> None:
        """Broadcast ``(n_runs, n_params)``; every unit moves; one control period passes."""

    def measure(self) -> np.ndarray:
        """The measured output ``(n_runs,)``."""

    def counts(self) -> np.ndarray:
        """True counts per agent state ``(n_runs, m)``."""

    def keep(self, runs: np.ndarray) -> None:
        """Continue with the given subset of runs only (retired runs are dropped)."""

    def unit_states(self) -> np.ndarray | None:
        """FSM state index of every unit ``(n_runs, n_units)``, or None (aggregate mode)."""


@dataclass
class MarkovPlant:
    """The abstract plant of the paper (Sec. V): units run ``agent_model`` and output
    its force row exactly, with no physics.

    ``mode="per-agent"`` moves every unit with its own stream;
    ``mode="aggregate"`` moves only the counts (eq 10-11), one Generator per run.
    """

    agent_model: AgentModel
    n_units: int
    mode: str = "per-agent"

    def __post_init__(self):
        if self.mode not in ("per-agent", "aggregate"):
            raise ValueError(f"mode must be 'per-agent' or 'aggregate', got {self.mode!r}")
        if self.n_units < 1:
            raise ValueError(f"n_units must be >= 1, got {self.n_units}")
        self._force = np.asarray(self.agent_model.force_row, dtype=float)
        self._support = self.agent_model.support

    def reset(self, seeds):
        streams = subsystem_seeds(seeds, AGENT_STREAMS)
        self._step = 0
        if self.mode == "per-agent":
            self._keys = ensemble.stream_keys(streams, self.n_units)
            self._states = np.zeros((len(seeds), self.n_units), dtype=np.int8)
            self._counts = ensemble.counts_of(self._states, self.agent_model.n_states)
        else:
            self._rngs = [np.random.default_rng(s) for s in streams]
            self._counts = np.zeros((len(seeds), self.agent_model.n_states), dtype=np.int64)
            self._counts[:, 0] = self.n_units

    def advance(self, broadcast_params):
        A = self.agent_model.transition_matrix(broadcast_params)
        if self.mode == "per-agent":
            u = ensemble.uniforms(self._keys, self._step)
            self._states = ensemble.next_states(self._states, A, u, self._support)
            self._counts = ensemble.counts_of(self._states, self.agent_model.n_states)
        else:
            self._counts = np.stack([ensemble.step_counts(c, a, rng)
                                     for c, a, rng in zip(self._counts, A, self._rngs)])
        self._step += 1

    def measure(self):
        return (self._counts * self._force).sum(axis=-1)

    def counts(self):
        return self._counts.copy()

    def unit_states(self):
        return self._states.copy() if self.mode == "per-agent" else None

    def keep(self, runs):
        self._counts = self._counts[runs]
        if self.mode == "per-agent":
            self._keys, self._states = self._keys[runs], self._states[runs]
        else:
            self._rngs = [self._rngs[i] for i in runs]
