"""Performance metrics of a closed-loop output ``y (n_steps, n_runs)`` against ``y_ref (n_steps,)``.

Settling step (the paper's Sec. V definition): the first control step t at which
y(t), y(t+1) and y(t+2) all lie within 2 % of y_ref (|y − y_ref| ≤ 0.02 |y_ref|).
A run that never does so within the horizon is *unsettled* and gets -1.
"""
from __future__ import annotations

import numpy as np

TOLERANCE = 0.02
WINDOW = 3
UNSETTLED = -1
ROUND_OFF = 1e-9  # absolute slack so that y exactly on the band edge counts as inside


def within_band(y: np.ndarray, y_ref: np.ndarray, tolerance: float = TOLERANCE) -> np.ndarray:
    y_ref = np.asarray(y_ref, dtype=float).reshape((-1,) + (1,) * (np.ndim(y) - 1))
    return np.abs(y - y_ref) <= tolerance * np.abs(y_ref) + ROUND_OFF


def settling_step(y, y_ref, tolerance: float = TOLERANCE, window: int = WINDOW) -> np.ndarray:
    """First t with ``window`` consecutive in-band samples from t on; -1 if none. Shape (n_runs,)."""
    inside = within_band(np.asarray(y, dtype=float), y_ref, tolerance)
    n = inside.shape[0] - window + 1
    if n <= 0:
        return np.full(inside.shape[1:], UNSETTLED)
    run = np.ones((n,) + inside.shape[1:], dtype=bool)
    for lag in range(window):
        run &= inside[lag:lag + n]
    return np.where(run.any(axis=0), run.argmax(axis=0), UNSETTLED)


def overshoot(y, y_ref) -> np.ndarray:
    """max_t (y − y_ref)⁺ / max_t |y_ref|, as a fraction of the reference."""
    y, y_ref = np.asarray(y, dtype=float), np.asarray(y_ref, dtype=float)
    excess = np.max(y - y_ref.reshape((-1,) + (1,) * (y.ndim - 1)), axis=0)
    return np.maximum(excess, 0.0) / np.max(np.abs(y_ref))


def integrated_absolute_error(y, y_ref) -> np.ndarray:
    """Σ_t |y − y_ref| (output units × control steps)."""
    y, y_ref = np.asarray(y, dtype=float), np.asarray(y_ref, dtype=float)
    return np.abs(y - y_ref.reshape((-1,) + (1,) * (y.ndim - 1))).sum(axis=0)


def rms_error(y, y_ref) -> np.ndarray:
    """sqrt(mean_t (y − y_ref)²), for tracking references."""
    y, y_ref = np.asarray(y, dtype=float), np.asarray(y_ref, dtype=float)
    return np.sqrt(np.mean((y - y_ref.reshape((-1,) + (1,) * (y.ndim - 1))) ** 2, axis=0))


def settling_statistics(steps: np.ndarray) -> dict:
    """Median, mean, p90, p99, max over settled runs; count of unsettled; histogram from 0."""
    steps = np.asarray(steps)
    settled = steps[steps != UNSETTLED]
    if settled.size == 0:
        return {"median": None, "mean": None, "p90": None, "p99": None, "max": None,
                "unsettled": int(steps.size), "histogram": []}
    return {
        "median": float(np.median(settled)),
        "mean": float(np.mean(settled)),
        "p90": float(np.percentile(settled, 90)),
        "p99": float(np.percentile(settled, 99)),
        "max": int(settled.max()),
        "unsettled": int(steps.size - settled.size),
        "histogram": np.bincount(settled).tolist(),
    }
