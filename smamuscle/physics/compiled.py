"""The phase step's class-level kernels compiled with numba: the optional accelerator of
``pip install '.[fast]'`` (docs/physics.md §4).

:func:`heating` and :func:`phase_root` are :func:`smamuscle.physics.sma._heating_numpy`
and :func:`~smamuscle.physics.sma._phase_root_numpy` (the heating test; the bands, the
root, the clipped move of the classes and their mean) one wire at a time: the same
operations in the same order (numpy's pairwise order for the sums over the classes,
numpy's rules for ties and NaN in maximum, minimum and clip, no fused multiply-add), so
they return the same bits, which tests/physics/test_compiled.py checks. Each wire
iterates until it converges, where NumPy iterates on the wires not yet converged; a
wire's iterates are its own in both. The per-wire physics around them stays in
:func:`~smamuscle.physics.sma._transform`, once.

The compiled code is cached beside the calibrations, in ``$SMAMUSCLE_CACHE/numba`` (unless
``NUMBA_CACHE_DIR`` is set): it is compiled once per installation (about 6 s), and again
when this file or numba changes.
"""
from __future__ import annotations

import os
from typing import Any

import numba
import numpy as np

from ..files import cache_dir
from . import sma
from .sma import _P, _Root

if not os.environ.get("NUMBA_CACHE_DIR"):                    # the user's own setting wins
    os.environ["NUMBA_CACHE_DIR"] = str((cache_dir() / "numba").resolve())      # for worker processes
    vars(numba.config)["CACHE_DIR"] = os.environ["NUMBA_CACHE_DIR"]   # here, also if numba was imported already

_jit: Any = numba.njit(cache=True, nogil=True, error_model="numpy")
#: numba inlines these into their caller (10x faster than calls between compiled functions)
_inline: Any = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
_P0, _P1, _P2, _P3, _P4, _P5 = _P


@_inline
def _maximum(a, b):
    """np.maximum: b when they are equal (the sign of a zero), NaN when a is NaN."""
    return a if a > b or a != a else b


@_inline
def _minimum(a, b):
    """np.minimum: b when they are equal, NaN when a is NaN."""
    return a if a < b or a != a else b


@_inline
def _clip(a, low, high):
    """np.clip: a when it equals a bound, NaN when a is NaN."""
    a = a if a >= low or a != a else low
    return a if a <= high or a != a else high


@_inline
def _progress(z):
    """sma._progress of one value: (w, ½ sin π z)."""
    t = _minimum(_maximum(z, 0.0), 1.0)
    t -= 0.5
    t2 = t * t
    w = _P5 * t2
    w += _P4
    w *= t2
    w += _P3
    w *= t2
    w += _P2
    w *= t2
    w += _P1
    w *= t2
    w += _P0
    w *= t
    w += 0.5
    return w, np.sqrt((1.0 - w) * w)


@_inline
def _sum(values):
    """np.add.reduce of one row: numpy's pairwise sum (sequential below 8 values, eight
    partial sums up to 128)."""
    n = values.size
    if n < 8:
        total = 0.0
        for i in range(n):
            total += values[i]
        return total
    r0, r1, r2, r3, r4, r5, r6, r7 = values[0], values[1], values[2], values[3], values[4], values[5], values[6], \
        values[7]
    last = n - n % 8
    for i in range(8, last, 8):
        r0, r1, r2, r3 = r0 + values[i], r1 + values[i + 1], r2 + values[i + 2], r3 + values[i + 3]
        r4, r5, r6, r7 = r4 + values[i + 4], r5 + values[i + 5], r6 + values[i + 6], r7 + values[i + 7]
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(last, n):
        total += values[i]
    return 0.0 + total                            # numpy adds to its identity (eight −0.0 sum to +0.0)


@_inline
def _moved(i, m, band, threshold, per_K, sig, rate, L_c, work, s0, inv_C, offset_rate, grows, w, half_sin):
    """sma._moved of wire i at m: (|mean move|, its fall rate); ``w`` and ``half_sin`` (K,)
    are left holding the classes' max(w_k − w⁰_k, 0) and ½ sin π z (times d loss/dm where
    it is per class)."""
    stressed = sig[i] + rate[i] * m                                           # sma._heat
    d_stress = (1.0 if stressed > 0.0 else 0.0) * rate[i]
    stressed = _maximum(stressed, 0.0)
    L_m = L_c[i] + 0.5 * work[i] * (s0[i] + stressed)
    loss = L_m * m + np.abs(stressed - s0[i]) * inv_C[i]                      # sma._progress_at
    d_loss = L_m + 0.5 * work[i] * d_stress * m + np.abs(d_stress) * inv_C[i]
    n_classes = band.size
    for j in range(n_classes):
        u = band[j] - loss
        if grows:
            u += (stressed - s0[i]) * offset_rate[i, j]
        u *= per_K[i]
        w_j, half_sin_j = _progress(u)
        w_j -= threshold[j]                                                # sma._moved
        w_j = _maximum(w_j, 0.0)
        half_sin_j *= 1.0 if w_j > 0.0 else 0.0
        if grows:
            half_sin_j *= d_loss - d_stress * offset_rate[i, j]
        w[j], half_sin[j] = w_j, half_sin_j
    slope = _sum(half_sin)
    slope *= np.pi / n_classes
    slope *= per_K[i]
    if not grows:
        slope *= d_loss
    return _sum(w) / n_classes, slope


@_jit
def _heating(x, gA, before):
    """sma._heating_numpy."""
    n, n_classes = x.shape
    heating = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        for j in range(n_classes):
            if 1.0 - _progress(x[i, j] * gA[i])[0] < before[i, j]:
                heating[i] = True
                break
    return heating


@_jit
def _phase_root(x, y, heating, before, per_K, sig, rate, L_c, work, s0, inv_C, offset_rate, grows, steps, tolerance):
    """sma._phase_root_numpy: the bracket at m = 0 and the linear step, up to ``steps``
    safeguarded Newton steps, then the classes' move at the root (an evaluation that NumPy
    repeats at an m evaluated already is not repeated)."""
    n, n_classes = x.shape
    after, xi = np.empty((n, n_classes)), np.empty(n)
    band, threshold = np.empty(n_classes), np.empty(n_classes)          # wire i's classes
    w, half_sin = np.empty(n_classes), np.empty(n_classes)
    for i in range(n):
        for j in range(n_classes):
            band[j] = x[i, j] if heating[i] else y[i, j]
            threshold[j] = 1.0 - before[i, j] if heating[i] else before[i, j]
        m, low, high, k = 0.0, 0.0, 0.0, 0
        while True:                               # one call site of _moved: it is inlined once
            total, d_total = _moved(i, m, band, threshold, per_K, sig, rate, L_c, work, s0, inv_C, offset_rate,
                                    grows, w, half_sin)
            if k == 0:
                high = total
                m = high / (1.0 + d_total)        # the linear step
                if not high > 0.0:                # nothing moves (m = 0, evaluated), or NaN: the move at m
                    if m == 0.0:
                        break
                    k = steps
            elif k > steps:                       # the move at the root
                break
            else:                                 # Newton on f(m) = m − |mean move(m)|, rising
                f = m - total
                lo, hi = (m, high) if f < 0.0 else (low, m)
                newton = m - f / (1.0 + d_total)
                inside = newton > lo and newton < hi
                if np.abs(f) <= tolerance or hi - lo <= tolerance:
                    break                         # m stays where it was evaluated
                done = inside and np.abs(newton - m) <= tolerance
                m, low, high = (newton if inside else 0.5 * (lo + hi)), lo, hi
                if done:
                    k = steps
            k += 1
        for j in range(n_classes):
            after[i, j] = _clip(before[i, j] + (-w[j] if heating[i] else w[j]), 0.0, 1.0)
        xi[i] = _sum(after[i]) / n_classes if n_classes > 1 else after[i, 0]
    return after, xi


def _floats(*arrays):
    """C-ordered writeable float64 arrays: one signature, one compilation."""
    return tuple(np.require(a, np.float64, ("C", "W")) for a in arrays)


def heating(x, gA, before) -> np.ndarray:
    """sma._heating_numpy, compiled."""
    return _heating(*_floats(x, gA, before))


def phase_root(a: _Root) -> tuple[np.ndarray, np.ndarray]:
    """sma._phase_root_numpy, compiled: the classes ξ_k and ξ at the root."""
    grows = a.offset_rate is not None
    offset_rate = a.offset_rate if grows else np.zeros((1, 1))
    x, y, before, *terms = _floats(a.x, a.y, a.before, a.per_K, a.sig, a.rate, a.L_c, a.work, a.s0, a.inv_C,
                                   offset_rate)
    return _phase_root(x, y, np.require(a.heating, np.bool_, ("C", "W")), before, *terms, grows, sma.ROOT_STEPS,
                       sma.ROOT_TOLERANCE)
