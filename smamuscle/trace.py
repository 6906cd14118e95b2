"""The result of a closed-loop simulation: arrays plus metadata.

Shape convention (time-major, then runs):

======================  ==================================  =========================
field                   shape                               meaning
======================  ==================================  =========================
``y``                   (n_steps, n_runs)                   measured output y(t) (NaN: dropped)
``y_true``              (n_steps, n_runs)                   the plant's true output (metrics)
``nis``                 (n_steps, n_runs)                   Kalman NIS of each update, or None
``dead_fraction``       (n_steps, n_runs)                   estimated dead fraction, or None
``y_ref``               (n_steps,)                          reference y_ref(t)
``counts``              (n_steps, n_runs, m_plant)          true counts N(t)
``estimates``           (n_steps, n_runs, m_model)          N̂(t|t)
``covariances``         (n_steps, n_runs, m_model, m_model) P(t|t), or None
``broadcast``           (n_steps, n_runs, n_params)         u(t) chosen at step t
``estimated_output``    (n_steps, n_runs)                   H[0]·N̂(t|t), or None
``prediction``          (n_steps, n_runs)                   c·A(u(t))·N̂(t|t), or None
======================  ==================================  =========================

Step t holds the measurement taken at t, the estimate after updating with it and
the broadcast chosen from that estimate (which moves the plant to t + 1), and the
output the policy expects that broadcast to reach (``c`` is H[0] for the one-step
look-ahead, H*[0] for the K-step one, eq 26-28). ``metadata`` holds at least
``scenario``, ``seed``, ``runs`` (run indices), ``parameters``, ``output_unit``,
``control_period_s`` (None for the abstract plant) and ``versions``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import metrics

ARRAYS = ("y", "y_ref", "counts", "estimates", "covariances", "broadcast", "estimated_output", "prediction",
          "y_true", "nis", "dead_fraction")


@dataclass(frozen=True)
class Trace:
    y: np.ndarray
    y_ref: np.ndarray
    counts: np.ndarray
    estimates: np.ndarray
    covariances: np.ndarray | None
    broadcast: np.ndarray
    metadata: dict = field(default_factory=dict)
    estimated_output: np.ndarray | None = None
    prediction: np.ndarray | None = None
    y_true: np.ndarray | None = None
    nis: np.ndarray | None = None
    dead_fraction: np.ndarray | None = None

    @property
    def true_output(self) -> np.ndarray:
        """The plant's true output (``y`` where the trace has none): what the metrics use."""
        return self.y if self.y_true is None else self.y_true

    @property
    def n_steps(self) -> int:
        return self.y.shape[0]

    @property
    def n_runs(self) -> int:
        return self.y.shape[1]

    @property
    def band(self) -> tuple[float, float]:
        """The settling band (relative, absolute) of the output's unit (:func:`metrics.band`)."""
        return metrics.band(self.metadata.get("output_unit"))

    def settling_step(self) -> np.ndarray:
        relative, absolute = self.band
        return metrics.settling_step(self.true_output, self.y_ref, relative, absolute=absolute)

    def step_settling_steps(self) -> np.ndarray:
        """``(levels, n_runs)``: the settling step after each change of y_ref (-1: none)."""
        relative, absolute = self.band
        return metrics.step_settling_steps(self.true_output, self.y_ref, relative, absolute)

    def overshoot(self) -> np.ndarray:
        return metrics.overshoot(self.true_output, self.y_ref)

    def rms_error(self) -> np.ndarray:
        return metrics.rms_error(self.true_output, self.y_ref)

    @property
    def is_tracking(self) -> bool:
        """True when y_ref changes over time (then RMS error, not settling, is the metric)."""
        return metrics.is_tracking(self.y_ref)

    def summary(self, index: int = 0) -> str:
        """The metric that fits the reference, for run ``index``: settling and overshoot for
        a constant y_ref, the RMS error for a tracking one; and the final output."""
        unit = self.metadata.get("output_unit", "")
        final = f"final y {self.true_output[-1, index]:.4g} {unit} (y_ref {self.y_ref[-1]:.4g} {unit})"
        if self.is_tracking:
            return f"tracking: RMS error {self.rms_error()[index]:.4g} {unit}, {final}"
        settled = int(self.settling_step()[index])
        return (f"settling step {settled if settled >= 0 else 'unsettled'}, "
                f"overshoot {100 * self.overshoot()[index]:.1f} %, {final}")

    def run(self, index: int) -> Trace:
        """The trace of one run (position ``index`` in this trace), keeping a run axis of 1."""
        pick = slice(index, index + 1)
        meta = dict(self.metadata, runs=[self.metadata.get("runs", list(range(self.n_runs)))[index]])
        arrays = {k: getattr(self, k) for k in ARRAYS}
        return Trace(metadata=meta, **{k: v if v is None or k == "y_ref" else v[:, pick] for k, v in arrays.items()})

    def save(self, path: str | Path) -> None:
        arrays = {k: getattr(self, k) for k in ARRAYS if getattr(self, k) is not None}
        np.savez_compressed(path, metadata=json.dumps(self.metadata), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        with np.load(path) as data:
            arrays = {k: data.get(k) for k in ARRAYS}
            return cls(metadata=json.loads(str(data["metadata"])), **arrays)
