"""The wire step and the heater driver compiled with numba: the optional accelerator of
``pip install '.[fast]'`` (docs/physics.md §4).

:func:`step` is :func:`smamuscle.physics.sma._step_numpy` and :func:`driver`
:func:`~smamuscle.physics.sma._driver_numpy`, one wire at a time: the thermal step with
Churchill–Chu's h(T) from its table, the stress and band test (:func:`_prologue`), the
implicit phase step of the wires that can move (:func:`transform`: the heating test, L,
dσ/dξ, the bands, the root, the clipped move of the classes and their mean, the heat and
orientation of the move), the detwinning step and the tension (:func:`_epilogue`). The
same operations in the same order (numpy's pairwise order for the sums over the classes,
numpy's rules for ties and NaN in maximum, minimum and clip, no fused multiply-add), so
they return the same bits, which tests/physics/test_compiled.py checks. Each wire
iterates until it converges, where NumPy iterates on the wires not yet converged; a
wire's iterates are its own in both.

Two things stay NumPy's, whose SIMD np.power and np.expm1 round differently from libm: a
call with a wire colder than the air (h(T)'s np.power) or a step long enough to leave
the series of 1/φ(q) (np.expm1) returns None, and the caller runs the NumPy kernel on
the whole call. With a constant convection coefficient only the phase step is compiled
(the exact exponential and the rest are a few NumPy passes).

The compiled code is cached beside the calibrations, in ``$SMAMUSCLE_CACHE/numba`` (unless
``NUMBA_CACHE_DIR`` is set): it is compiled once per installation (about 5 s), and again
when this file or numba changes.
"""
from __future__ import annotations

import os
from typing import Any

import numba
import numpy as np

from ..files import cache_dir
from . import sma
from .sma import _COLDER_K, _LONG_SERIES_Q, _P, _SHORT_SERIES_Q, _TABLE_OFFSET, _TABLE_SHIFT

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
def _moved(m, band, threshold, per_K, sig, rate, L_c, work, s0, inv_C, offset_rate, grows, w, half_sin):
    """sma._moved of one wire at m: (|mean move|, its fall rate); ``w`` and ``half_sin`` (K,)
    are left holding the classes' max(w_k − w⁰_k, 0) and ½ sin π z (times d loss/dm where
    it is per class)."""
    stressed = sig + rate * m                                                 # sma._heat
    d_stress = (1.0 if stressed > 0.0 else 0.0) * rate
    stressed = _maximum(stressed, 0.0)
    L_m = L_c + 0.5 * work * (s0 + stressed)
    loss = L_m * m + np.abs(stressed - s0) * inv_C                            # sma._progress_at
    d_loss = L_m + 0.5 * work * d_stress * m + np.abs(d_stress) * inv_C
    n_classes = band.size
    for j in range(n_classes):
        u = band[j] - loss
        if grows:
            u += (stressed - s0) * offset_rate[j]
        u *= per_K
        w_j, half_sin_j = _progress(u)
        w_j -= threshold[j]                                                # sma._moved
        w_j = _maximum(w_j, 0.0)
        half_sin_j *= 1.0 if w_j > 0.0 else 0.0
        if grows:
            half_sin_j *= d_loss - d_stress * offset_rate[j]
        w[j], half_sin[j] = w_j, half_sin_j
    slope = _sum(half_sin)
    slope *= np.pi / n_classes
    slope *= per_K
    if not grows:
        slope *= d_loss
    return _sum(w) / n_classes, slope


@_inline
def _root(band, threshold, per_K, sig, rate, L_c, work, s0, inv_C, offset_rate, grows, steps, tolerance, w, half_sin):
    """sma._phase_root_numpy of one wire: the bracket at m = 0 and the linear step, up to
    ``steps`` safeguarded Newton steps; returns m and leaves ``w`` holding each class's
    |move| at it (an evaluation that NumPy repeats at an m evaluated already is not repeated)."""
    m, low, high, k = 0.0, 0.0, 0.0, 0
    while True:                                   # one call site of _moved: it is inlined once
        total, d_total = _moved(m, band, threshold, per_K, sig, rate, L_c, work, s0, inv_C, offset_rate, grows,
                                w, half_sin)
        if k == 0:
            high = total
            m = high / (1.0 + d_total)            # the linear step
            if not high > 0.0:                    # nothing moves (m = 0, evaluated), or NaN: the move at m
                if m == 0.0:
                    break
                k = steps
        elif k > steps:                           # the move at the root
            break
        else:                                     # Newton on f(m) = m − |mean move(m)|, rising
            f = m - total
            lo, hi = (m, high) if f < 0.0 else (low, m)
            newton = m - f / (1.0 + d_total)
            inside = newton > lo and newton < hi
            if np.abs(f) <= tolerance or hi - lo <= tolerance:
                break                             # m stays where it was evaluated
            done = inside and np.abs(newton - m) <= tolerance
            m, low, high = (newton if inside else 0.5 * (lo + hi)), lo, hi
            if done:
                k = steps
        k += 1
    return m


@_inline
def _each(values, i):
    """A wire's value of a gathered coefficient: ``values[i]``, or the one value of a scalar."""
    return values[i] if values.size > 1 else values[0]


@_jit
def _transform(at, xi, T, eta, sigma, z_A, z_M, rows, kept, strain, gA, gM, inverse_phi,
               k_heating, k_cooling, k_slope, first_heating, last_cooling, min_slope, max_slope, grows,
               T_ref, L_c0, work0, E_A, dE, eps_L, alpha_A, d_alpha, inv_CA, inv_CM, sig_s, g_sig, steps, tolerance):
    """sma._transform_numpy, one wire at a time (the flat arrays updated in place, ``rows``
    the classes where ``kept``)."""
    n_classes = k_heating.size
    x, y, before = np.empty(n_classes), np.empty(n_classes), np.empty(n_classes)
    band, threshold, offset_rate = np.empty(n_classes), np.empty(n_classes), np.empty(n_classes)
    w, half_sin = np.empty(n_classes), np.empty(n_classes)
    for n in range(at.size):
        i = at[n]
        xi0, T1, eta0, sig, eps = xi[i], T[i], eta[i], sigma[i], _each(strain, n)
        theta = T1 - T_ref
        g_A, g_M = _each(gA, n), _each(gM, n)
        heating = False
        for j in range(n_classes):
            before[j] = rows[i, j] if kept else xi0
            x[j] = (z_A[i] + first_heating) - k_heating[j]          # x − A_s⁰ of each class
            y[j] = (z_M[i] - last_cooling) + k_cooling[j]           # M_s⁰ − y of each class
            if grows:
                s_plus = _maximum(sig, 0.0)
                x[j] += s_plus * (min_slope - k_slope[j])
                y[j] += s_plus * (k_slope[j] - max_slope)
            if 1.0 - _progress(x[j] * g_A)[0] < before[j]:            # sma._heating_numpy
                heating = True
        per_K = g_A if heating else g_M
        share = eta0 / _maximum(xi0, 1e-300) if heating else _progress((_maximum(sig, 0.0) - sig_s) * g_sig)[0]
        phi = _each(inverse_phi, n)
        L_c = L_c0 / phi
        work = work0 / phi * share
        L = L_c + _maximum(sig, 0.0) * work
        modulus, alpha = E_A + dE * xi0, alpha_A + d_alpha * xi0
        dsig = dE * (eps - eps_L * eta0 - alpha * theta) - modulus * (eps_L * share + d_alpha * theta + alpha * L)
        rate = -_minimum(dsig, 0.0) * (1.0 if heating else -1.0)
        inv_C, s0 = (inv_CA if heating else inv_CM), _maximum(sig, 0.0)
        for j in range(n_classes):
            band[j] = x[j] if heating else y[j]
            threshold[j] = 1.0 - before[j] if heating else before[j]
            offset_rate[j] = -k_slope[j] if heating else k_slope[j]
        _root(band, threshold, per_K, sig, rate, L_c, work, s0, inv_C, offset_rate, grows, steps, tolerance,
              w, half_sin)
        for j in range(n_classes):
            before[j] = _clip(before[j] + (-w[j] if heating else w[j]), 0.0, 1.0)      # the classes after
        xi_new = _sum(before) / n_classes if n_classes > 1 else before[0]
        dxi = xi_new - xi0
        stressed = sig + rate * np.abs(dxi)                                       # sma._heat at |Δξ|
        T_new = T1 + (L_c + 0.5 * work * (s0 + _maximum(stressed, 0.0))) * dxi
        eta_new = _maximum(_minimum(eta0 + share * dxi, xi_new), 0.0)
        if kept:
            for j in range(n_classes):
                rows[i, j] = before[j]
        xi[i], T[i], eta[i] = xi_new, T_new, eta_new
        sigma[i] = (E_A + dE * xi_new) * (eps - eps_L * eta_new - (alpha_A + d_alpha * xi_new) * (T_new - T_ref))


@_inline
def _oriented(sigma, sig_s, g_sig):
    """sma._oriented: (g(σ⁺), dg/dσ) of eq D."""
    g, half_sin = _progress((_maximum(sigma, 0.0) - sig_s) * g_sig)
    return g, np.pi * half_sin * g_sig


@_inline
def _detwin(x, e0, s0, E_A, dE, eps_L, sig_s, g_sig, iterations, tolerance):
    """sma._detwin_numpy of one wire: (η, σ) after it (as they were if it is oriented as far
    as its stress requires)."""
    if not x * _oriented(s0, sig_s, g_sig)[0] - e0 > tolerance:
        return e0, s0
    stiffness = (E_A + dE * x) * eps_L
    low, high = e0, _minimum(x, e0 + (s0 - sig_s) / stiffness)
    e = e0
    for _ in range(iterations):
        g, dg = _oriented(s0 - stiffness * (e - e0), sig_s, g_sig)
        f = e - x * g
        if np.abs(f) <= tolerance:
            break
        low, high = (e, high) if f < 0.0 else (low, e)
        newton = e - f / (1.0 + x * dg * stiffness)
        e = newton if newton > low and newton < high else 0.5 * (low + high)     # bisect outside the bracket
    e = _maximum(e, e0)
    return e, s0 - stiffness * (e - e0)


@_inline
def _bits():
    """A float64 buffer of one value and its int64 view, for :func:`_conductance`."""
    buffer = np.empty(1)
    return buffer, buffer.view(np.int64)


@_inline
def _conductance(T, T_amb, intercept, slope, bits, root, k_a, k_b, heat):
    """sma._conductance of one wire warmer than the air (or by less than _COLDER_K colder),
    and the step's q = H dt/(ρ c A) (``heat`` = dt/(ρ c A)): (H, ΔT, q); ``bits`` :func:`_bits`."""
    delta = T - T_amb
    size = np.abs(delta)
    bits[0][0] = size
    index = (bits[1][0] >> _TABLE_SHIFT) - _TABLE_OFFSET
    index = min(max(index, 0), slope.size - 1)                  # np.take's clip
    H = slope[index] * size + intercept[index]                  # x^(1/6)
    H = H * root + 0.60
    H = H * H                                                   # Nu
    H *= T * k_b + k_a
    return H, delta, H * heat


@_inline
def _inverse_phi(q, long):
    """sma._inverse_phi's series of one value, short or ``long``."""
    if long:
        out = q * q * (-1.0 / 720.0) + 1.0 / 12.0
        out *= q
    else:
        out = q * (1.0 / 12.0)
    out += 0.5
    out *= q
    return out + 1.0


@_jit
def _prologue(T, xi, eta, current, strain, units, intercept, slope, T_amb, k_a, k_b, T_ref, E_A, dE, eps_L,
              alpha_A, d_alpha, z_A_rate, z_M_rate, T_new, inverse_phi, sigma, z_A, z_M, can):
    """Steps 1-2 of sma._step_numpy with h(T), into the arrays after ``units`` (the thermal
    step, 1/φ(q), the stress, the band positions of the first class and which wires can
    move); ``units`` rows (dt/(ρ c A), ρ_A dt/(ρ c A²), Δρ dt/(ρ c A²), Churchill–Chu's root,
    A_s⁰ and M_s⁰ of the first classes) repeat along the wires. False, with the arrays
    unfinished, where a wire needs np.power (colder than the air) or np.expm1 (q beyond the
    short series): those NumPy computes in its own way."""
    period, bits = units.shape[1], _bits()
    for r in range(T.size // period):
        for u in range(period):
            i = r * period + u
            H, delta, q = _conductance(T[i], T_amb, intercept, slope, bits, units[3, u], k_a, k_b, units[0, u])
            if delta < -_COLDER_K or q > _SHORT_SERIES_Q:
                return False
            den = _inverse_phi(q, False)
            T_i = xi[i] * units[2, u] + units[1, u]
            T_i *= current[i]
            T_i *= current[i]
            T_i -= delta * q
            T_i /= den
            T_i += T[i]
            s = (E_A + dE * xi[i]) * (strain[i] - eps_L * eta[i] - (alpha_A + d_alpha * xi[i]) * (T_i - T_ref))
            s_plus = _maximum(s, 0.0)
            zA = s_plus * z_A_rate + T_i - units[4, u]
            zM = s_plus * z_M_rate - T_i + units[5, u]
            T_new[i], inverse_phi[i], sigma[i], z_A[i], z_M[i] = T_i, den, s, zA, zM
            can[i] = (zA > 0.0 and xi[i] > 0.0) or (zM > 0.0 and xi[i] < 1.0)
    return True


@_jit
def _epilogue(xi, eta, sigma, T, units, E_A, dE, eps_L, sig_s, g_sig, iterations, tolerance, tension):
    """Step 4 of sma._step_numpy and the tension, in place: the stressed wires below M_s⁰
    whose martensite is not all oriented detwin; ``units`` rows (M_s⁰, A) repeat along the wires."""
    period = units.shape[1]
    for r in range(T.size // period):
        for u in range(period):
            i = r * period + u
            if sigma[i] > sig_s and eta[i] < xi[i] and T[i] < units[0, u]:
                eta[i], sigma[i] = _detwin(xi[i], eta[i], sigma[i], E_A, dE, eps_L, sig_s, g_sig, iterations,
                                           tolerance)
            tension[i] = _maximum(sigma[i], 0.0) * units[1, u]


@_jit
def _driver(T, xi, limit, units, intercept, slope, T_amb, k_a, k_b, response, hold_K, rho_A, d_rho, current):
    """sma._driver_numpy into ``current``; ``units`` rows (dt/(ρ c A), Churchill–Chu's root, A)
    repeat along the wires. False, with ``current`` unfinished, where NumPy's np.power or
    np.expm1 is needed (as in :func:`_prologue`)."""
    period, bits = units.shape[1], _bits()
    for r in range(T.size // period):
        for u in range(period):
            i = r * period + u
            H, delta, q = _conductance(T[i], T_amb, intercept, slope, bits, units[1, u], k_a, k_b, units[0, u])
            g = q + response
            if delta < -_COLDER_K or q > _SHORT_SERIES_Q or g > _LONG_SERIES_Q:
                return False
            g *= _inverse_phi(q, False)
            g /= _inverse_phi(q + response, True)
            g *= hold_K - T[i]
            g /= units[0, u]
            g += delta * H                                      # P, W/m
            g = _maximum(g, 0.0) * units[2, u]
            g /= xi[i] * d_rho + rho_A                          # I² = P A / ρ_e(ξ)
            current[i] = _minimum(np.sqrt(g), limit[i])
    return True


def _gathered(value) -> np.ndarray:
    """A gathered per-wire coefficient, or a scalar as one value: C-ordered float64."""
    return np.require(np.atleast_1d(value), np.float64, ("C", "W"))


def _constants(owner, key: str, shape, units=(), scalars=()) -> tuple:
    """A kernel's constants, kept on ``owner`` (a namespace of coefficients, once per params)
    by ``key`` and the wires' ``shape``: the per-unit coefficients ``units`` as rows of one
    period of the flat wires (wire i takes column i mod P, P the size of the trailing axes
    of ``shape`` they span; C-ordered float64), then ``scalars`` as floats (bools and ints kept)."""
    kept = vars(owner).setdefault("compiled_constants", {})
    constants = kept.get((key, shape))
    if constants is None:
        rows: tuple = ()
        if units:
            ndim = max(np.ndim(v) for v in units)
            tail = shape[len(shape) - ndim:] if ndim else ()
            rows = (np.ascontiguousarray(np.stack([np.broadcast_to(v, tail) for v in units]).reshape(len(units), -1),
                                         dtype=np.float64),)
        if len(kept) >= 16:
            kept.clear()
        constants = kept[key, shape] = rows + tuple(v if isinstance(v, (bool, int, np.ndarray)) else float(v)
                                                    for v in scalars)
    return constants


def _flat(value, shape) -> np.ndarray:
    """``value`` broadcast to the wires, flat, C-ordered float64 (itself when it already is)."""
    return np.ascontiguousarray(np.broadcast_to(value, shape), dtype=np.float64).reshape(-1)


def transform(c, k, strain, at, z_A, z_M, xi, T, eta, sigma, classes, inverse_phi) -> None:
    """sma._transform_numpy, compiled: the same arguments, the same bits."""
    shape, kept = xi.shape, classes is not None
    rows = classes.reshape(-1, k.n) if kept else np.zeros((1, k.n))
    strain, gA, gM = (_gathered(sma._at(v, shape, at)) for v in (strain, c.gA, c.gM))
    constants = _constants(c, "transform", (), scalars=(
        *(_gathered(v) for v in (k.heating, k.cooling, k.slope)), k.first_heating, k.last_cooling, k.min_slope,
        k.max_slope, bool(k.grows), c.T_ref, c.L_c, c.work, c.E_A, c.dE, c.eps_L, c.alpha_A, c.d_alpha, c.inv_CA,
        c.inv_CM, c.sig_s, c.g_sig))
    _transform(at, xi.reshape(-1), T.reshape(-1), eta.reshape(-1), sigma.reshape(-1), z_A.reshape(-1),
               z_M.reshape(-1), rows, kept, strain, gA, gM, _gathered(inverse_phi), *constants, sma.ROOT_STEPS,
               sma.ROOT_TOLERANCE)


def step(c, k, T, xi, eta, classes, current_A, strain):
    """sma._step_numpy, compiled: the same arguments, the same bits; None where
    :func:`_prologue` leaves the step to NumPy. With a constant convection coefficient only
    the phase step is compiled (the rest is a few NumPy passes)."""
    if c.decay is not None:
        return sma._step_numpy(c, k, T, xi, eta, classes, current_A, strain, transform=transform)
    shape, cv = T.shape, c.convection
    T_new, inverse_phi, sigma, z_A, z_M = (np.empty(shape) for _ in range(5))
    can = np.empty(shape, dtype=np.bool_)
    if not _prologue(T.reshape(-1), xi.reshape(-1), eta.reshape(-1), _flat(current_A, shape), _flat(strain, shape),
                     *_constants(c, "prologue", shape, (c.heat, c.rho_A_heat, c.d_rho_heat, cv.root, k.a_s_first,
                                                         k.m_s_first),
                                 (*cv.table, cv.T_amb, cv.k_a, cv.k_b, c.T_ref, c.E_A, c.dE, c.eps_L, c.alpha_A,
                                  c.d_alpha, -(c.inv_CA + k.min_slope), c.inv_CM + k.max_slope)),
                     T_new.reshape(-1), inverse_phi.reshape(-1), sigma.reshape(-1), z_A.reshape(-1),
                     z_M.reshape(-1), can.reshape(-1)):
        return None
    xi_new, eta_new = xi.copy(), eta.copy()
    moving = np.flatnonzero(can)
    if moving.size:
        if k.n > 1:                                 # a new copy of every class fraction
            classes = np.array(sma._classes_of(xi, classes, k.n), dtype=np.float64, order="C")
        transform(c, k, strain, moving, z_A, z_M, xi_new, T_new, eta_new, sigma, classes,
                  inverse_phi.reshape(-1)[moving])
    tension = np.empty(shape)
    _epilogue(xi_new.reshape(-1), eta_new.reshape(-1), sigma.reshape(-1), T_new.reshape(-1),
              *_constants(c, "epilogue", shape, (c.m_s, c.area), (c.E_A, c.dE, c.eps_L, c.sig_s, c.g_sig)),
              sma.ROOT_STEPS, sma.DETWIN_TOLERANCE, tension.reshape(-1))
    return T_new, xi_new, eta_new, classes, tension


def driver(params, c, temperature_K, martensite_fraction, max_current_A):
    """sma._driver_numpy, compiled: the same arguments, the same bits; None where
    :func:`_driver` leaves it to NumPy."""
    s = c.step
    cv = s.convection
    shape = np.broadcast_shapes(np.shape(temperature_K), np.shape(params.diameter_m), np.shape(martensite_fraction),
                                np.shape(max_current_A))
    wires = shape or (1,)
    current = np.empty(wires)
    if not _driver(*(_flat(v, wires) for v in (temperature_K, martensite_fraction, max_current_A)),
                   *_constants(c, "driver", wires, (s.heat, cv.root, s.area),
                               (*cv.table, cv.T_amb, cv.k_a, cv.k_b, c.response, c.hold_K, s.rho_A, s.d_rho)),
                   current.reshape(-1)):
        return None
    return current.reshape(shape)
