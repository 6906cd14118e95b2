"""Performance metrics of a closed-loop output ``y (n_steps, n_runs)`` against ``y_ref (n_steps,)``.

Settling step (the paper's Sec. V definition): the first control step t at which
y(t), y(t+1) and y(t+2) all lie within 2 % of y_ref (|y − y_ref| ≤ 0.02 |y_ref|);
for an angle (``"deg"``) the band is absolute instead, ±0.5° (:data:`BANDS`), the
tolerance of a joint's step response. A run that never does so within the horizon is
*unsettled* and gets -1. :func:`step_settling_steps` applies the same test after every
change of a stepped reference.

Overshoot: max_t (y(t) − y_ref(t))⁺ / max_t |y_ref(t)|, the peak excess over the
reference as a fraction of the reference (in output units if y_ref is zero throughout).
A single run measures it over its whole horizon; a Monte Carlo, which retires each run
once it has settled, up to that point (the settling step + 2).

RMS error, for tracking references: sqrt(mean_t (y(t) − y_ref(t))²), over the horizon.
"""
from __future__ import annotations

import numpy as np

TOLERANCE = 0.02
WINDOW = 3
UNSETTLED = -1
ROUND_OFF = 1e-9  # absolute slack so that y exactly on the band edge counts as inside
#: output unit -> (relative tolerance, absolute tolerance in that unit) of the settling band
BANDS = {"deg": (0.0, 0.5)}


def band(unit: str | None) -> tuple[float, float]:
    """The settling band of an output in ``unit``: 2 % of y_ref, or ±0.5° for an angle."""
    return BANDS.get(unit or "", (TOLERANCE, 0.0))


def _along_time(y_ref, ndim: int) -> np.ndarray:
    """y_ref ``(n_steps,)`` shaped to broadcast over the run axes of an ``ndim`` array."""
    return np.asarray(y_ref, dtype=float).reshape((-1,) + (1,) * (ndim - 1))


def error(y, y_ref) -> np.ndarray:
    """y − y_ref, shape of ``y``."""
    y = np.asarray(y, dtype=float)
    return y - _along_time(y_ref, y.ndim)


def within_band(y, y_ref, tolerance: float = TOLERANCE, absolute: float = 0.0) -> np.ndarray:
    """|y − y_ref| ≤ tolerance |y_ref| + absolute."""
    y = np.asarray(y, dtype=float)
    ref = _along_time(y_ref, y.ndim)
    return np.abs(y - ref) <= tolerance * np.abs(ref) + absolute + ROUND_OFF


def settling_step(y, y_ref, tolerance: float = TOLERANCE, window: int = WINDOW, absolute: float = 0.0
                  ) -> np.ndarray:
    """First t with ``window`` consecutive in-band samples from t on; -1 if none. Shape (n_runs,)."""
    inside = within_band(y, y_ref, tolerance, absolute)
    n = inside.shape[0] - window + 1
    if n <= 0:
        return np.full(inside.shape[1:], UNSETTLED)
    run = np.ones((n,) + inside.shape[1:], dtype=bool)
    for lag in range(window):
        run &= inside[lag:lag + n]
    return np.where(run.any(axis=0), run.argmax(axis=0), UNSETTLED)


def step_settling_steps(y, y_ref, tolerance: float = TOLERANCE, absolute: float = 0.0) -> np.ndarray:
    """After each change of a stepped y_ref (and from step 0), the control steps until the
    output settles at the new level, before the next change: ``(levels, n_runs)``, -1 where
    it does not."""
    y_ref = np.asarray(y_ref, dtype=float)
    starts = [0, *(np.flatnonzero(np.diff(y_ref)) + 1)]
    ends = [*starts[1:], len(y_ref)]
    return np.stack([settling_step(np.asarray(y)[a:b], y_ref[a:b], tolerance, absolute=absolute)
                     for a, b in zip(starts, ends)])


def _fourier_basis(n_steps: int, period_steps: float, orders, first_step: int = 0) -> np.ndarray:
    """``(n_steps, 1 + 2 · len(orders))``: a constant, then a sine and a cosine at each harmonic
    order of ``period_steps``, from step ``first_step``."""
    phase = 2 * np.pi * (np.arange(n_steps) + first_step) / period_steps
    return np.stack([np.ones_like(phase)] + [f(h * phase) for h in orders for f in (np.sin, np.cos)], axis=1)


def sine_response(y, y_ref, period_steps: float, skip_steps: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Gain |Y|/|Y_ref| and phase ∠Y − ∠Y_ref (deg) of ``y (n_steps, n_runs)`` at the frequency
    of a sine ``y_ref`` of ``period_steps``, from steps ``skip_steps`` on: the least-squares fit
    of a mean, a sine and a cosine at that frequency to each (the first Fourier coefficient).
    Shapes ``(n_runs,)``; a phase of −90° is a lag of a quarter period."""
    y = np.asarray(y, dtype=float)[skip_steps:]
    y_ref = np.asarray(y_ref, dtype=float)[skip_steps:]
    basis = _fourier_basis(len(y_ref), period_steps, (1,), skip_steps)
    (_, s_ref, c_ref), *_ = np.linalg.lstsq(basis, y_ref, rcond=None)
    (_, s, c), *_ = np.linalg.lstsq(basis, y.reshape(len(y), -1), rcond=None)
    reference, response = complex(s_ref, c_ref), s + 1j * c
    return np.abs(response) / abs(reference), np.degrees(np.angle(response / reference))


def is_tracking(y_ref) -> bool:
    """True when the reference changes over time (a staircase, a ramp, a sine)."""
    y_ref = np.asarray(y_ref, dtype=float)
    return bool(y_ref.size) and not np.all(y_ref == y_ref[0])


def relative_overshoot(peak_excess, y_ref) -> np.ndarray:
    """(peak of y − y_ref)⁺ / max_t |y_ref|; in output units when y_ref is zero throughout."""
    scale = np.max(np.abs(y_ref))
    return np.maximum(peak_excess, 0.0) / (scale if scale > 0 else 1.0)


def overshoot(y, y_ref) -> np.ndarray:
    """max_t (y − y_ref)⁺ / max_t |y_ref|, as a fraction of the reference."""
    return relative_overshoot(np.max(error(y, y_ref), axis=0), y_ref)


def integrated_absolute_error(y, y_ref) -> np.ndarray:
    """Σ_t |y − y_ref| (output units × control steps)."""
    return np.abs(error(y, y_ref)).sum(axis=0)


def rms_error(y, y_ref) -> np.ndarray:
    """sqrt(mean_t (y − y_ref)²), for tracking references."""
    return np.sqrt(np.mean(error(y, y_ref) ** 2, axis=0))


def error_split(y, y_ref) -> tuple[float, float]:
    """The tracking error of ``y (n_steps, n_runs)``, n_runs ≥ 2, split in two, (shared,
    spread): the RMS of the error every run shares (their mean at each step: the controller's
    systematic error, which a deterministic change such as a feed-forward addresses) and of
    each run's departure from it (from the random draws). Their squares are unbiased in the
    number of runs N: the mean of N runs still carries 1/N of their variance, so shared² is
    the mean's mean square less spread²/N, and spread² the runs' variance with N − 1.
    shared² + spread² is the runs' mean squared error, unless shared² comes out below 0
    (runs that share nothing, by chance): shared is then 0 and spread² exceeds it."""
    e = error(y, y_ref)
    n_runs = e.shape[1] if e.ndim == 2 else 1
    if n_runs < 2:
        raise ValueError(f"error_split needs (n_steps, n_runs) with at least 2 runs to tell the shared error "
                         f"from the spread, got shape {e.shape}")
    mean = e.mean(axis=1, keepdims=True)
    spread_squared = np.mean((e - mean) ** 2) * n_runs / (n_runs - 1)
    shared_squared = np.mean(mean ** 2) - spread_squared / n_runs
    return float(np.sqrt(max(shared_squared, 0.0))), float(np.sqrt(spread_squared))


def harmonics(x, period_steps: float, orders=(1, 2, 3, 4, 5)) -> tuple[float, np.ndarray, float]:
    """``x (n_steps,)`` taken apart at the ``orders`` harmonics of ``period_steps``, by a least-
    squares fit of a mean and a sine and a cosine at each: (the mean, the peak amplitude at
    each order (an RMS of amplitude/√2), the RMS of what the fit leaves). An order at or past
    the Nyquist frequency (h ≥ period_steps / 2) is refused: it aliases."""
    if any(h >= period_steps / 2 for h in orders):
        raise ValueError(f"harmonics: orders {list(orders)} of a {period_steps:g}-step period reach the Nyquist "
                         f"frequency (an order must be below {period_steps / 2:g})")
    x = np.asarray(x, dtype=float)
    basis = _fourier_basis(len(x), period_steps, orders)
    coefficients, *_ = np.linalg.lstsq(basis, x, rcond=None)
    rest = x - basis @ coefficients
    return float(coefficients[0]), np.hypot(coefficients[1::2], coefficients[2::2]), float(np.sqrt(np.mean(rest ** 2)))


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
