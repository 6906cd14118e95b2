"""The result of a closed-loop simulation: arrays plus metadata.

Shape convention (time-major, then runs):

======================  ==================================  =========================
field                   shape                               meaning
======================  ==================================  =========================
``y``                   (n_steps, n_runs)                   measured output y(t)
``y_ref``               (n_steps,)                          reference y_ref(t)
``counts``              (n_steps, n_runs, m_plant)          true counts N(t)
``estimates``           (n_steps, n_runs, m_model)          N̂(t|t)
``covariances``         (n_steps, n_runs, m_model, m_model) P(t|t), or None
``broadcast``           (n_steps, n_runs, n_params)         u(t) chosen at step t
======================  ==================================  =========================

Step t holds the measurement taken at t, the estimate after updating with it and
the broadcast chosen from that estimate (which moves the plant to t + 1).
``metadata`` holds at least ``scenario``, ``seed``, ``runs`` (run indices) and
``versions``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import metrics

ARRAYS = ("y", "y_ref", "counts", "estimates", "covariances", "broadcast")


@dataclass(frozen=True)
class Trace:
    y: np.ndarray
    y_ref: np.ndarray
    counts: np.ndarray
    estimates: np.ndarray
    covariances: np.ndarray | None
    broadcast: np.ndarray
    metadata: dict = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        return self.y.shape[0]

    @property
    def n_runs(self) -> int:
        return self.y.shape[1]

    def settling_step(self) -> np.ndarray:
        return metrics.settling_step(self.y, self.y_ref)

    def overshoot(self) -> np.ndarray:
        return metrics.overshoot(self.y, self.y_ref)

    def run(self, index: int) -> "Trace":
        """The trace of one run (position ``index`` in this trace), keeping a run axis of 1."""
        pick = slice(index, index + 1)
        meta = dict(self.metadata, runs=[self.metadata.get("runs", list(range(self.n_runs)))[index]])
        return Trace(self.y[:, pick], self.y_ref, self.counts[:, pick], self.estimates[:, pick],
                     None if self.covariances is None else self.covariances[:, pick],
                     self.broadcast[:, pick], meta)

    def save(self, path: str | Path) -> None:
        arrays = {k: getattr(self, k) for k in ARRAYS if getattr(self, k) is not None}
        np.savez_compressed(path, metadata=json.dumps(self.metadata), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> "Trace":
        with np.load(path) as data:
            arrays = {k: data[k] if k in data else None for k in ARRAYS}
            return cls(metadata=json.loads(str(data["metadata"])), **arrays)
