"""Lumped SMA wire model, vectorised over any array shape (usually ``(n_runs, n_units)``).

Pure functions of immutable state: ``step(params, state, current_A, strain, dt_s)``
returns a new :class:`SMAState` and the wire tensions (``step_at_temperature``: a dead load
in a furnace, quasi-static). Equations (docs/physics.md §2, integration §4):

Thermal, per unit length, A = π d²/4 (eq T)::

    ρ c A dT/dt = I² ρ_e(ξ)/A − h(T) π d (T − T_amb) + (ρ ΔH + σ⁺ ε_L dη/dξ) A dξ/dt,
    ρ_e = ξ ρ_M + (1 − ξ) ρ_A

(ξ = martensite fraction; M→A, dξ < 0, absorbs the latent heat and the work of the
transformation strain). h(T) is Churchill & Chu's natural convection from a horizontal
cylinder in still air (:func:`convection_W_m2K`) when ``params.convection_W_m2K`` is None
(the default), else that constant.

Phase (eq P): K = 8 transformation classes of equal share (:meth:`WireParams.class_offsets_K`),
class k a pair of Liang & Rogers (1990) cosine branches shifted by a_k (A band) and m_k
(M band). With the zero-stress temperatures A_s⁰ … M_f⁰ and σ⁺ = max(σ, 0)::

    ξ_A,k(x) = ½[1 + cos π clip((x − A_s⁰ − a_k)/(A_f⁰ − A_s⁰), 0, 1)],  x = T − σ⁺/C_A
    ξ_M,k(y) = ½[1 − cos π clip((M_s⁰ + m_k − y)/(M_s⁰ − M_f⁰), 0, 1)],  y = T − σ⁺/C_M
    ξ_k ← clip(ξ_k, ξ_M,k(y), ξ_A,k(x)),   ξ = mean_k ξ_k

A class moves only once the state reaches one of its bounds, so return-point memory and
wiping-out hold class by class, and so for ξ; the classes give the major loop its tails
and round its inner loops. All spreads and their growths zero: one class, the plain cosine bands.
Spreads that grow with stress move a_k and m_k with σ⁺ (:meth:`WireParams.class_offsets_K`).

Detwinning (Brinson 1993's split, eq D): η ≤ ξ is the stress-oriented (detwinned)
martensite, the only part that carries the transformation strain ε_L η. Below M_s⁰
(above it stress acts through the shifted M band) a stress orients martensite up to the
share g(σ⁺) = ½[1 − cos π clip((σ⁺ − σ_s)/(σ_f − σ_s), 0, 1)]: η ← max(η, ξ g(σ⁺));
orientation is kept on unloading. Martensite formed on cooling is oriented by the stress
it forms under; on heating both kinds revert in proportion.

Constitutive (Brinson 1993 with a thermal strain, eq C)::

    σ = E(ξ) [ε − ε_L η − α(ξ) (T − T_0)],   E = E_A + ξ (E_M − E_A),  α = α_A + ξ (α_M − α_A)

(T_0 = ``params.reference_temperature_K``, the installation temperature). ``strain`` ε is
relative to the wire's stress-free austenite length; a plant passes
``strain = pre_strain + (L − L_rest)/length_m``. Tension = max(0, σ) · A. At fixed length
Θ = ∂σ/∂T = −E α < 0: a held wire pulls less as it warms.

Integration scheme, one step of dt (docs/physics.md §4):

1. Thermal: exponential step with the Joule power at the start-of-step ξ and h frozen at
   the start-of-step T (the exact exponential for a constant h).
2. Stress σ* from eq C at T*; the wires past a bound of their first class to move.
3. Phase: implicit. m = |Δξ| is the root of m = |mean_k move_k(m)|, each class moved to
   its bound after the latent heat, the work at the step's mean stress and the stress
   feedback at fixed strain have moved it back (safeguarded Newton with bisection,
   ``ROOT_STEPS``, ``ROOT_TOLERANCE``); then T = T* + φ(q) L Δξ: released evenly over the
   step, the heat relaxes with the wire's own dt/τ = q, φ(q) = (1 − e^{−q})/q as in step 1.
4. Detwinning: η to the root of η = ξ g(σ(η)) by safeguarded Newton.

``params.replace(latent_heat_J_kg=0.0)`` switches the heat of transformation (latent heat
and work) off; ``resistivity_martensite_ohm_m = resistivity_austenite_ohm_m`` makes the
resistivity phase-independent. :func:`driver_current_A` is the heater driver that holds
a wire at a temperature (docs/physics.md §2).

Speed: no loop over units in NumPy. Every wire gets the thermal step, its stress and its
band test; the phase and detwinning steps only the wires that can move, gathered by
index. With numba (the ``fast`` extra) the whole step and the driver run compiled, one
wire at a time, with the same bits (:mod:`smamuscle.physics.compiled`). The cosine is
an exact-to-1e-11 polynomial, h(T)'s sixth root a table of |ΔT|.
"""
from __future__ import annotations

import functools
import os
import sys
import threading
import weakref
from dataclasses import dataclass
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np

from .wire import WireParams

__all__ = ["SMAState", "initial_state", "step", "step_at_temperature", "stress_Pa", "tension_N", "strain_for_stress",
           "oriented_share", "installed_detwinned_fraction", "trained_detwinned_fraction",
           "cold_strain_for_stress",
           "driver_current_A", "steady_state_temperature_K", "constant_current_temperature_K",
           "joule_power_W", "convective_power_W", "stored_energy_J", "step_energy_J",
           "convection_W_m2K", "thermal_time_constant_s"]


@dataclass(frozen=True)
class SMAState:
    """State of an array of wires (all fields share one shape, read-only arrays).

    temperature_K : wire temperature.
    martensite_fraction : ξ ∈ [0, 1] (1 = cold martensite, 0 = austenite).
    detwinned_fraction : η ∈ [0, ξ], the stress-oriented martensite (eq D).
    class_fractions : ξ_k of each transformation class (shape + (K,), ξ their mean), or
        None: every class at ξ (one class, or a wire all martensite or all austenite).
    """

    temperature_K: np.ndarray
    martensite_fraction: np.ndarray
    detwinned_fraction: np.ndarray
    class_fractions: np.ndarray | None = None

    def take(self, rows) -> SMAState:
        """The wires at ``rows`` of the first axis, every field (the classes too)."""
        classes = self.class_fractions
        return SMAState(self.temperature_K[rows], self.martensite_fraction[rows], self.detwinned_fraction[rows],
                        None if classes is None else classes[rows])

    @staticmethod
    def concatenate(states: list[SMAState]) -> SMAState:
        """The states joined along the first axis; a state without class fractions gives
        every class its ξ where another has them."""
        fields = [np.concatenate([getattr(s, f) for s in states])
                  for f in ("temperature_K", "martensite_fraction", "detwinned_fraction")]
        kept = [s.class_fractions for s in states if s.class_fractions is not None]
        T, xi, eta = fields
        if not kept:
            return SMAState(T, xi, eta)
        n = kept[0].shape[-1]
        return SMAState(T, xi, eta, np.concatenate([_classes(s, n) for s in states]))


def _frozen(a) -> np.ndarray:
    """``a`` as float64, made read-only (in place when it already is a float64 array)."""
    a = np.asarray(a, dtype=np.float64)
    a.flags.writeable = False
    return a


def initial_state(params: WireParams, shape: tuple[int, ...], detwinned_fraction=0.0) -> SMAState:
    """Cold wires at ambient, all martensite, with ``detwinned_fraction`` of it oriented
    (:func:`installed_detwinned_fraction`, :func:`trained_detwinned_fraction`)."""
    shape = tuple(shape)
    return SMAState(_frozen(np.full(shape, params.ambient_temperature_K)), _frozen(np.ones(shape)),
                    _frozen(np.array(np.broadcast_to(detwinned_fraction, shape))))


def oriented_share(params: WireParams, stress_Pa):
    """g(σ⁺): the share of martensite a stress orients (eq D), 0 below σ_s, 1 above σ_f."""
    z = (np.maximum(stress_Pa, 0.0) - params.detwinning_start_Pa) / (
        params.detwinning_finish_Pa - params.detwinning_start_Pa)
    return 0.5 * (1.0 - np.cos(np.pi * np.clip(z, 0.0, 1.0)))


def installed_detwinned_fraction(params: WireParams, strain, at_least=0.0):
    """η of a cold martensite wire stretched to ``strain`` and held there: the root of
    η = max(``at_least``, g(E_M (ε − ε_L η))), unique since the right side falls as η grows."""
    low, high = np.zeros(np.shape(strain)), np.ones(np.shape(strain))
    for _ in range(60):                               # bisection to 1e-18
        mid = 0.5 * (low + high)
        above = mid > np.maximum(at_least, oriented_share(
            params, params.modulus_martensite_Pa * (strain - params.max_recoverable_strain * mid)))
        high, low = np.where(above, mid, high), np.where(above, low, mid)
    return 0.5 * (low + high)


def trained_detwinned_fraction(params: WireParams, strain, n_steps: int = 400):
    """η of a wire held at ``strain`` after one heating and cooling cycle (an actuator
    trained in place), quasi-static. Heating to austenite erases η; cooling then follows
    the M curve ξ = ξ_M(T − σ⁺/C_M), and the martensite formed is oriented by the stress
    it forms under, dη/dξ = g(σ⁺) (eq D), with σ from eq C at the curve's temperature;
    last, the cold wire reaches ambient and orients further if its stress requires. The
    curve's classes sit at their zero-stress offsets: spreads that grow with stress move η
    by 3e-5 against a simulated cycle (tests/physics/test_sma_model.py)."""
    p = params
    _, _, m_s, m_f = (np.asarray(t, dtype=float) for t in p.zero_stress_temperatures_K())

    h = 1.0 / n_steps
    levels = 0.5 * h * np.arange(2 * n_steps)                            # ξ at every half step
    depths = _cooling_depth(p, levels.reshape((-1,) + (1,) * np.ndim(m_s)))

    def slope(i, eta):
        xi, y = levels[i], m_s - depths[i]                               # the M curve, inverted
        modulus = p.modulus_austenite_Pa + xi * (p.modulus_martensite_Pa - p.modulus_austenite_Pa)
        alpha = p.thermal_expansion_austenite_per_K + xi * (
            p.thermal_expansion_martensite_per_K - p.thermal_expansion_austenite_per_K)
        # σ at T = y + σ/C_M (for σ > 0): σ (1 + E α / C_M) = E (ε − ε_L η − α (y − T_amb))
        sigma = modulus * (strain - p.max_recoverable_strain * eta - alpha * (y - p.reference_temperature_K))
        sigma = np.where(sigma > 0, sigma / (1.0 + modulus * alpha / p.clausius_martensite_Pa_K), sigma)
        return oriented_share(p, sigma)

    eta = np.zeros(np.broadcast_shapes(np.shape(strain), np.shape(m_s)))
    for k in range(n_steps):                          # midpoint rule in ξ
        eta = eta + h * slope(2 * k + 1, eta + 0.5 * h * slope(2 * k, eta))
    return installed_detwinned_fraction(p, strain, at_least=np.minimum(eta, 1.0))


def _cooling_depth(params: WireParams, xi):
    """How far below M_s⁰ (in y = T − σ⁺/C_M) the major cooling curve reaches ``xi``: its
    inverse, mean_k ½[1 − cos π (depth + cooling_k)/(M_s⁰ − M_f⁰)] = ξ (eq P); closed form
    for one class, else bisection to 1e-12 K (band widths shared by the units when they
    are equal, as :class:`Variability` keeps them)."""
    _, _, m_s, m_f = (np.asarray(t, dtype=float) for t in params.zero_stress_temperatures_K())
    band, k = m_s - m_f, _kinetics(params)
    if band.ndim and np.ptp(band) <= 1e-9 * np.max(band):
        band = band.reshape(-1)[0]
    if k.n == 1:
        return np.arccos(1.0 - 2.0 * np.asarray(xi)) / np.pi * band
    low = np.broadcast_to(-k.cooling.max(), np.broadcast_shapes(np.shape(xi), np.shape(band))).astype(float)
    high = low + (k.cooling.max() - k.cooling.min()) + band
    for _ in range(50):
        mid = 0.5 * (low + high)
        below = _progress((mid[..., None] + k.cooling) / _column(band))[0].mean(axis=-1) < xi
        low, high = np.where(below, mid, low), np.where(below, high, mid)
    return 0.5 * (low + high)


def cold_strain_for_stress(params: WireParams, stress_Pa):
    """Strain of a cold martensite wire under a bias ``stress_Pa`` that oriented it:
    σ/E_M + ε_L g(σ) (the installation strain of a wire reset by a bias load)."""
    return stress_Pa / params.modulus_martensite_Pa + params.max_recoverable_strain * oriented_share(
        params, stress_Pa)


# Coefficients that depend on params (and dt) only, computed once per params object.
_CACHE: weakref.WeakKeyDictionary[WireParams, dict] = weakref.WeakKeyDictionary()


def _coefficients(params: WireParams, dt_s: float) -> SimpleNamespace:
    per_params = _CACHE.setdefault(params, {})
    c = per_params.get(dt_s)
    if c is not None:
        return c
    p = params
    a_s, a_f, m_s, m_f = p.zero_stress_temperatures_K()
    decay = relax_Tamb = joule = inverse_phi = None       # h(T): the exponential-Euler step
    if p.convection_W_m2K is not None:                    # a constant h: the exact e^{−dt/τ}
        q = dt_s / p.thermal_time_constant_s
        decay = np.exp(-q)
        inverse_phi = q / -np.expm1(-q)                   # 1/φ(q), for the heat of transformation
        relax_Tamb = (1.0 - decay) * p.ambient_temperature_K
        joule = (1.0 - decay) / (p.area_m2 * p.convection_W_m2K * np.pi * p.diameter_m)
    heat = dt_s / (p.density_kg_m3 * p.specific_heat_J_kgK * p.area_m2)          # dt/(ρ c A), K per W/m
    c = SimpleNamespace(
        area=p.area_m2, decay=decay, inverse_phi=inverse_phi, relax_Tamb=relax_Tamb, joule=joule,
        convection=_convection(p), heat=heat, rho_A_heat=p.resistivity_austenite_ohm_m * heat / p.area_m2,
        d_rho_heat=(p.resistivity_martensite_ohm_m - p.resistivity_austenite_ohm_m) * heat / p.area_m2,
        rho_A=p.resistivity_austenite_ohm_m, d_rho=p.resistivity_martensite_ohm_m - p.resistivity_austenite_ohm_m,
        E_A=p.modulus_austenite_Pa, dE=p.modulus_martensite_Pa - p.modulus_austenite_Pa,
        alpha_A=p.thermal_expansion_austenite_per_K,
        d_alpha=p.thermal_expansion_martensite_per_K - p.thermal_expansion_austenite_per_K,
        eps_L=p.max_recoverable_strain, T_ref=p.reference_temperature_K,
        L_c=p.latent_heat_J_kg / p.specific_heat_J_kgK,                   # ΔH / c, K
        # ε_L / (ρ c): the work of the transformation strain per unit σ⁺ dη, K/Pa (with the heat)
        work=p.max_recoverable_strain / (p.density_kg_m3 * p.specific_heat_J_kgK) if p.latent_heat_J_kg else 0.0,
        inv_CA=1.0 / p.clausius_austenite_Pa_K, inv_CM=1.0 / p.clausius_martensite_Pa_K,
        a_s=a_s, m_s=m_s, gA=1.0 / (a_f - a_s), gM=1.0 / (m_s - m_f),     # band fraction per K
        sig_s=p.detwinning_start_Pa, g_sig=1.0 / (p.detwinning_finish_Pa - p.detwinning_start_Pa))
    per_params[dt_s] = c
    return c


_KINETICS: weakref.WeakKeyDictionary[WireParams, SimpleNamespace] = weakref.WeakKeyDictionary()


def _kinetics(params: WireParams) -> SimpleNamespace:
    """The transformation classes of eq P (:meth:`WireParams.class_offsets_K`), once per params."""
    k = _KINETICS.get(params)
    if k is None:
        heating, cooling = params.class_offsets_K()
        slope = params.class_offset_slopes_K_Pa()          # the offsets' growth with σ⁺, K/Pa
        a_s, _, m_s, _ = params.zero_stress_temperatures_K()
        k = _KINETICS[params] = SimpleNamespace(
            n=heating.size, heating=heating, cooling=cooling, first_heating=float(heating.min()),
            last_cooling=float(cooling.max()), a_s_first=a_s + heating.min(), m_s_first=m_s + cooling.max(),
            grows=bool(np.any(slope)), slope=slope, min_slope=float(slope.min()), max_slope=float(slope.max()))
    return k


def _offsets(k, s_plus):
    """The classes' (heating, cooling) offsets at the stress σ⁺ ``s_plus`` (the last axis
    the classes'; :meth:`WireParams.class_offsets_K`)."""
    if not k.grows:
        return k.heating, k.cooling
    shift = np.expand_dims(s_plus, -1) * k.slope
    return k.heating + shift, k.cooling + shift


def _classes(state: SMAState, n: int) -> np.ndarray:
    """``state``'s class fractions, shape + (n,) (every class at ξ when not kept)."""
    return _classes_of(state.martensite_fraction, state.class_fractions, n)


def _classes_of(xi, classes, n: int) -> np.ndarray:
    """The class fractions ``classes``, or every class at ``xi`` when they are None, shape + (n,)."""
    if classes is not None:
        return classes
    return np.broadcast_to(np.asarray(xi)[..., None], np.shape(xi) + (n,))


def _column(value):
    """A per-unit coefficient at gathered wires as a column, to broadcast over the classes."""
    return value if np.ndim(value) == 0 else np.expand_dims(value, -1)


# ½(1 − cos π z) = ½ + t P(t²), t = z − ½, for z in [0, 1]: a degree-11 least-squares fit on
# Chebyshev nodes, endpoints exact (0 and 1), monotone, |error| < 9e-12 (tested against np.cos);
# 2–3x faster than np.cos.
_P = (1.570796326575687, -2.583856366738096, 1.2750813073618132, -0.2996228520859554,
      0.041012106641756425, -0.003494992898813649)


def _progress(z):
    """(w, ½ sin π z) with w = ½(1 − cos π z), z clipped to [0, 1]; dw/dz = π · ½ sin π z."""
    t = np.minimum(np.maximum(z, 0.0), 1.0)       # the ufuncs: np.clip costs twice as much
    t -= 0.5
    t2 = t * t
    w = _P[5] * t2
    for coefficient in _P[4:0:-1]:
        w += coefficient
        w *= t2
    w += _P[0]
    w *= t
    w += 0.5
    half_sin = np.subtract(1.0, w)
    half_sin *= w
    return w, np.sqrt(half_sin)


def _stress(c, strain, theta, xi, eta):
    """Eq C at the temperature rise θ = T − T_0 over the installation temperature."""
    return (c.E_A + c.dE * xi) * (strain - c.eps_L * eta - (c.alpha_A + c.d_alpha * xi) * theta)


def stress_Pa(params: WireParams, strain, temperature_K, martensite_fraction, detwinned_fraction):
    """Constitutive law (eq C); may be < 0 (slack)."""
    return _stress(_coefficients(params, 1.0), strain, temperature_K - params.reference_temperature_K,
                   martensite_fraction, detwinned_fraction)


def tension_N(params: WireParams, strain, temperature_K, martensite_fraction, detwinned_fraction):
    """Wire tension max(0, σ) · A; a slack wire carries no compression."""
    sigma = stress_Pa(params, strain, temperature_K, martensite_fraction, detwinned_fraction)
    return np.maximum(sigma, 0.0) * params.area_m2


def strain_for_stress(params: WireParams, stress, temperature_K, martensite_fraction, detwinned_fraction):
    """The strain at which the wire carries ``stress`` (inverse of eq C), e.g. a dead load."""
    xi = martensite_fraction
    modulus = params.modulus_austenite_Pa + xi * (params.modulus_martensite_Pa - params.modulus_austenite_Pa)
    alpha = params.thermal_expansion_austenite_per_K + xi * (
        params.thermal_expansion_martensite_per_K - params.thermal_expansion_austenite_per_K)
    return (stress / modulus + params.max_recoverable_strain * detwinned_fraction
            + alpha * (temperature_K - params.reference_temperature_K))


def step(params: WireParams, state: SMAState, current_A, strain, dt_s: float):
    """Advance every wire by ``dt_s`` at constant current; return ``(new_state, tension_N)``.

    Parameters
    ----------
    params : WireParams (fields scalar or broadcastable to the state shape).
    state : SMAState at the start of the step.
    current_A : heating current per wire, broadcastable to the state shape.
    strain : wire strain (see module docstring) during the step, e.g. from the MuJoCo
        tendon length; broadcastable to the state shape.
    dt_s : step length, > 0.
    """
    if not dt_s > 0:
        raise ValueError(f"sma.step: dt_s must be > 0 seconds; got {dt_s!r}")
    if state.temperature_K.ndim == 0:              # one wire as 0-d arrays: step it as shape (1,)
        one = _reshaped(state, (1,))
        new, tension = step(params, one, np.reshape(current_A, (1,)), np.reshape(strain, (1,)), dt_s)
        return _reshaped(new, ()), tension.reshape(())
    c = _coefficients(params, dt_s)
    # C-ordered float64 copies: the phase steps index the flattened arrays in place
    T, xi, eta = (np.ascontiguousarray(a, dtype=np.float64) for a in (
        state.temperature_K, state.martensite_fraction, state.detwinned_fraction))
    if np.shape(current_A) != T.shape or np.shape(strain) != T.shape:
        _check_broadcast(T.shape, current_A, strain)
    k = _kinetics(params)
    stepped = _kernels().step(c, k, T, xi, eta, state.class_fractions, current_A, strain)
    T_new, xi_new, eta_new, classes, tension = stepped or _step_numpy(c, k, T, xi, eta, state.class_fractions,
                                                                      current_A, strain)
    return SMAState(_frozen(T_new), _frozen(xi_new), _frozen(eta_new),
                    None if classes is None else _frozen(classes)), tension


def _step_numpy(c, k, T, xi, eta, classes, current_A, strain, transform=None):
    """Steps 1-4 of the scheme (module docstring) on the wires ``T``, ``xi``, ``eta`` (C-ordered
    float64 arrays, not changed) and ``classes`` (the state's class fractions, or None);
    returns (T, ξ, η, the class fractions or None, tension) after the step. ``transform``
    is the phase step (default :func:`_transform_numpy`; the compiled one, the same bits)."""
    shape = T.shape
    # 1. thermal (eq T): exponential step, Joule power at the start-of-step ξ
    if c.decay is None:                             # h(T), frozen at the start-of-step T
        T_new, tmp, inverse_phi = _exponential_euler(c, T, xi, current_A)
    else:                                           # a constant h: the exact exponential
        T_new = np.multiply(xi, c.d_rho)
        T_new += c.rho_A
        T_new *= c.joule
        T_new *= current_A
        T_new *= current_A                          # (1 − e^{−dt/τ}) (T_ss − T_amb)
        tmp = np.multiply(T, c.decay)
        T_new += tmp
        T_new += c.relax_Tamb                       # T* = T_ss + (T − T_ss) e^{−dt/τ}
        inverse_phi = c.inverse_phi

    # 2. stress at (ε, ξ, η, T*) (eq C), and the wires that reach a bound of the loop (eq P):
    #    x − A_s⁰ > 0 (A band) or M_s⁰ − y > 0 (M band), the band fractions z without 1/width
    sigma = _stress(c, strain, np.subtract(T_new, c.T_ref, out=tmp), xi, eta)
    s_plus = np.maximum(sigma, 0.0)
    #    of its first class to transform each way (eq P; offsets that grow with σ⁺ are bounded
    #    by the least slope of any class on heating and the most on cooling: never too few)
    z_A = np.multiply(s_plus, -(c.inv_CA + k.min_slope))
    z_A += T_new
    z_A -= k.a_s_first
    z_M = np.multiply(s_plus, c.inv_CM + k.max_slope, out=s_plus)
    z_M -= T_new
    z_M += k.m_s_first
    xi_new, eta_new = xi.copy(), eta.copy()
    can = np.greater(z_A, 0.0)
    can &= xi > 0.0
    can |= (z_M > 0.0) & (xi < 1.0)
    moving = np.flatnonzero(can)
    if moving.size:
        if k.n > 1:                                 # a new copy of every class fraction
            classes = np.array(_classes_of(xi, classes, k.n), dtype=np.float64, order="C")
        # (inverse_phi may be a pooled work array of the thermal step: _at gathers a copy
        # before anything else takes the pool)
        (transform or _transform_numpy)(c, k, strain, moving, z_A, z_M, xi_new, T_new, eta_new, sigma, classes,
                                        _at(inverse_phi, shape, moving))

    # 3. detwinning (eq D): stressed wires below M_s⁰ whose martensite is not all oriented
    twinned = np.flatnonzero((sigma > c.sig_s) & (eta_new < xi_new) & (T_new < c.m_s))
    if twinned.size:
        _detwin_numpy(c, twinned, xi_new, eta_new, sigma)
    tension = np.maximum(sigma, 0.0)
    tension *= c.area
    return T_new, xi_new, eta_new, classes, tension


def _reshaped(state: SMAState, shape) -> SMAState:
    """``state`` with its wire shape changed (one wire as 0-d or (1,) arrays)."""
    classes = state.class_fractions
    T, xi, eta = (_frozen(np.reshape(a, shape)) for a in (state.temperature_K, state.martensite_fraction,
                                                         state.detwinned_fraction))
    return SMAState(T, xi, eta,
                    None if classes is None else _frozen(np.reshape(classes, tuple(shape) + classes.shape[-1:])))


def step_at_temperature(params: WireParams, state: SMAState, temperature_K, stress_Pa):
    """Wires under a dead load ``stress_Pa`` held at ``temperature_K`` by a furnace: one
    quasi-static step of eq P and eq D; returns ``(new_state, strain)``, the strain from eq C.

    The phase step of :func:`step` with both of its damping terms gone (the furnace takes
    the latent heat, so T stays ``temperature_K``; the load fixes σ), so it lands on the
    bound exactly: ξ ← clip(ξ, ξ_M(y), ξ_A(x)). Reverting martensite keeps its oriented
    share η/ξ, martensite formed is oriented by g(σ), and below M_s⁰ the stress orients
    up to ξ g(σ) (eq D). Eq P and eq D have no rate, so there is no time step."""
    c, k = _coefficients(params, 1.0), _kinetics(params)
    xi0, eta0 = state.martensite_fraction, state.detwinned_fraction
    temperature = np.array(np.broadcast_to(temperature_K, np.broadcast_shapes(
        np.shape(xi0), np.shape(temperature_K), np.shape(stress_Pa))), dtype=np.float64)
    s_plus = np.maximum(stress_Pa, 0.0)
    heating, cooling = _offsets(k, s_plus)
    x = np.expand_dims(temperature - s_plus * c.inv_CA - c.a_s, -1) - heating         # x − A_s⁰ per class
    y = np.expand_dims(c.m_s - temperature + s_plus * c.inv_CM, -1) + cooling         # M_s⁰ − y per class
    heating_bound = 1.0 - _progress(x * _column(np.asarray(c.gA)))[0]                 # ξ_A(x)
    cooling_bound = _progress(y * _column(np.asarray(c.gM)))[0]                       # ξ_M(y)
    classes = np.clip(_classes(state, k.n), cooling_bound, heating_bound)
    xi = classes.mean(axis=-1)
    g = oriented_share(params, stress_Pa)
    eta = np.where(xi < xi0, eta0 * xi / np.maximum(xi0, 1e-300), np.minimum(eta0 + g * (xi - xi0), xi))
    eta = np.where(temperature < c.m_s, np.maximum(eta, xi * g), eta)              # detwinning below M_s⁰
    return (SMAState(_frozen(temperature), _frozen(xi), _frozen(eta), _frozen(classes) if k.n > 1 else None),
            strain_for_stress(params, stress_Pa, temperature, xi, eta))


def _at(value, shape, idx):
    """A scalar, or a per-unit coefficient or strain (broadcast to ``shape``) at flat wire indices."""
    return value if np.ndim(value) == 0 else np.broadcast_to(value, shape).reshape(-1)[idx]


#: the phase step's root: at most this many safeguarded Newton steps (bisection alone
#: closes a bracket of 1 to 2⁻⁶⁰), to this |Δξ| (docs/physics.md §4)
ROOT_STEPS, ROOT_TOLERANCE = 60, 1e-13


def _transform_numpy(c, k, strain, at, z_A, z_M, xi, T, eta, sigma, classes, inverse_phi):
    """The implicit phase step (eq P with latent heat, the work of the transformation
    strain and stress feedback) of the wires ``at`` (flat indices); ``z_A`` = x − A_s⁰
    and ``z_M`` = M_s⁰ − y (K) of each wire's first class; ``xi``, ``T`` (holding T*),
    ``eta``, ``sigma`` (holding σ*) and ``classes`` (None: one class) are updated there
    in place; ``inverse_phi`` is each wire's 1/φ(q) of the thermal step, q = dt/τ.

    The heat of transformation is released over the step and relaxes with the wire
    meanwhile: φ(q) = (1 − e^{−q})/q of it is left at the end, as of the Joule heat in the
    thermal step, so L below is φ(q) times the heat per unit ξ (docs/physics.md §4, S4).

    A wire transforms one way in a step (heating if any class lies beyond its heating
    bound). As it transforms by m = |Δξ|, its band position u (x on heating, M_s⁰ − y on
    cooling) falls by loss(m) = L(m) m + |σ⁺(m) − σ⁺*| / C: L(m) ≥ φ(q) ΔH/c is what the
    wire keeps of the latent heat and the work of the transformation strain at the step's
    mean stress, σ(m) = σ* +
    (dσ/dξ) Δξ the stress at fixed strain, where it opposes the step
    (a slack wire that tightens as it contracts counts from the moment it is taut). Each
    class k moves to its bound at the end, gap_k(m) = b_k(u* − loss(m)) − ξ_k (offsets that
    grow with σ⁺ move u_k by (σ⁺(m) − σ⁺*) z_k g too, docs/physics.md §4), clipped so
    that it never turns back, and m solves m = |mean_k gap_k(m)|: the right side falls as
    m grows, so the root is bracketed by 0 and |mean gap(0)|, found by ROOT_STEPS Newton
    steps that bisect where they leave the bracket. The classes then take their gaps at
    that m: ξ's move is exactly what heats or cools the wire."""
    xi_f, T_f, eta_f, sig_f = (a.reshape(-1) for a in (xi, T, eta, sigma))
    xi0, T1, eta0, sig = xi_f[at], T_f[at], eta_f[at], sig_f[at]
    eps, theta = _at(strain, xi.shape, at), T1 - c.T_ref
    rows = None if classes is None else classes.reshape(-1, k.n)
    before = xi0[:, None] if rows is None else rows[at]
    gA, gM = (np.broadcast_to(_at(g, xi.shape, at), xi0.shape) for g in (c.gA, c.gM))   # 1/width, per wire
    x = (z_A.reshape(-1)[at] + k.first_heating)[:, None] - k.heating          # x − A_s⁰ of each class
    y = (z_M.reshape(-1)[at] - k.last_cooling)[:, None] + k.cooling           # M_s⁰ − y of each class
    if k.grows:                                   # the offsets at σ⁺*, less the bound z_A and z_M used
        s_column = np.maximum(sig, 0.0)[:, None]
        x += s_column * (k.min_slope - k.slope)
        y += s_column * (k.slope - k.max_slope)
    heating = _heating_numpy(x, gA, before)                 # a class beyond its heating bound
    per_K = np.where(heating, gA, gM)
    # heat per unit ξ over c that the wire keeps, K: φ(q) (ΔH/c + σ⁺ ε_L (dη/dξ)/(ρ c), the work)
    share_A, g = eta0 / np.maximum(xi0, 1e-300), _oriented(c, sig)[0]
    share = np.where(heating, share_A, g)
    L_c = np.broadcast_to(c.L_c / inverse_phi, xi0.shape)               # K per unit ξ; and per Pa, the work:
    work = c.work / inverse_phi * share
    L = L_c + np.maximum(sig, 0.0) * work
    # dσ/dξ along the branch at fixed strain (modulus, orientation, thermal strain, heat): the
    # stress rises as the wire reverts and falls as it forms oriented martensite
    modulus, alpha = c.E_A + c.dE * xi0, c.alpha_A + c.d_alpha * xi0
    dsig = c.dE * (eps - c.eps_L * eta0 - alpha * theta) - modulus * (
        c.eps_L * share + c.d_alpha * theta + alpha * L)
    rate = -np.minimum(dsig, 0.0) * np.where(heating, 1.0, -1.0)      # dσ/dm where it opposes
    inv_C, s0 = np.where(heating, c.inv_CA, c.inv_CM), np.maximum(sig, 0.0)
    # offsets that grow with σ⁺ move each class's u by (σ⁺(m) − σ⁺*) · this as the step's stress changes
    offset_rate = np.where(heating[:, None], -k.slope, k.slope) if k.grows else None
    root = _Root(x, y, heating, before, per_K, sig, rate, L_c, work, s0, inv_C, offset_rate)
    after, xi_new = _phase_root_numpy(root)                 # the classes and ξ at the root
    dxi = xi_new - xi0
    T_new = T1 + _heat(root, np.abs(dxi))[0] * dxi    # latent heat and work, what is left of them (S4)
    eta_new = np.minimum(eta0 + share * dxi, xi_new)
    if rows is not None:
        rows[at] = after
    xi_f[at], T_f[at], eta_f[at] = xi_new, T_new, np.maximum(eta_new, 0.0)
    sig_f[at] = _stress(c, eps, T_new - c.T_ref, xi_new, eta_f[at])


class _Root(NamedTuple):
    """The transforming wires' terms of the root of :func:`_transform_numpy`, one row per wire:
    x − A_s⁰ and M_s⁰ − y of each class (shape (wires, K)), which way the wire transforms,
    the classes' ξ_k, 1/width of the band it moves in, σ*, dσ⁺/dm where it opposes the
    step, L's latent part, the work per Pa, σ⁺*, 1/C, and the classes' offset growth
    (None when they do not grow with σ⁺)."""

    x: np.ndarray
    y: np.ndarray
    heating: np.ndarray
    before: np.ndarray
    per_K: np.ndarray
    sig: np.ndarray
    rate: np.ndarray
    L_c: np.ndarray
    work: np.ndarray
    s0: np.ndarray
    inv_C: np.ndarray
    offset_rate: np.ndarray | None


class _Bands(NamedTuple):
    """The root's class terms: u* of each class in the band it moves in, and the progress
    w⁰_k it moves beyond (1 − ξ_k heating, ξ_k cooling)."""

    band: np.ndarray
    threshold: np.ndarray


def _heating_numpy(x, gA, before) -> np.ndarray:
    """Wires with a class beyond its heating bound, 1 − ξ_A,k(x) < ξ_k (they revert)."""
    return (np.subtract(1.0, _progress(x * gA[:, None])[0]) < before).any(axis=1)


def _heat(a: _Root, m, r=slice(None)):
    """L(m): φ(q) (ΔH/c plus the work at the mean of σ⁺* and σ⁺(m), the trapezoid of a
    linear σ(m): exact for it), K per unit ξ; σ⁺(m) and dσ⁺/dm, of the wires r."""
    stressed = a.sig[r] + a.rate[r] * m
    taut = stressed > 0.0
    L_m = a.L_c[r] + 0.5 * a.work[r] * (a.s0[r] + np.maximum(stressed, 0.0))
    return L_m, np.maximum(stressed, 0.0), taut * a.rate[r]


def _progress_at(a: _Root, b: _Bands, m, r=slice(None)):
    """Each class's band progress w after loss(m) at |Δξ| = m of the wires r, ½ sin π z, and
    d loss/dm (per class, shape (wires, K), where the offsets grow with σ⁺)."""
    L_m, stressed, d_stress = _heat(a, m, r)
    loss = L_m * m + np.abs(stressed - a.s0[r]) * a.inv_C[r]
    d_loss = L_m + 0.5 * a.work[r] * d_stress * m + np.abs(d_stress) * a.inv_C[r]
    u = b.band[r] - loss[:, None]
    if a.offset_rate is not None:
        u += (stressed - a.s0[r])[:, None] * a.offset_rate[r]
        d_loss = d_loss[:, None] - d_stress[:, None] * a.offset_rate[r]
    u *= a.per_K[r][:, None]
    w, half_sin = _progress(u)
    return w, half_sin, d_loss


def _moved(a: _Root, b: _Bands, m, r=slice(None)):
    """|mean move(m)| of the wires r, and how fast it falls as m grows (−d|mean move|/dm ≥ 0)."""
    w, half_sin, d_loss = _progress_at(a, b, m, r)
    n_classes = w.shape[1]
    w -= b.threshold[r]
    np.maximum(w, 0.0, out=w)
    half_sin *= w > 0.0                       # a class at its bound (½ sin = 0 there) or left behind
    if d_loss.ndim == 2:
        half_sin *= d_loss
    slope = np.add.reduce(half_sin, axis=1)
    slope *= np.pi / n_classes
    slope *= a.per_K[r]
    if d_loss.ndim == 1:
        slope *= d_loss
    return np.add.reduce(w, axis=1) / n_classes, slope


def _phase_root_numpy(a: _Root) -> tuple[np.ndarray, np.ndarray]:
    """The classes ξ_k and ξ at the root of :func:`_transform_numpy`: safeguarded Newton on
    f(m) = m − |mean move(m)|, which rises, from the linear step, on the wires not yet
    converged; then each class moves by |move_k(m)| (heating lowers ξ_k, cooling raises it)."""
    h = a.heating[:, None]
    b = _Bands(np.where(h, a.x, a.y), np.where(h, 1.0 - a.before, a.before))
    total, d_total = _moved(a, b, np.zeros(a.sig.shape))
    low, high = np.zeros_like(total), total
    m = high / (1.0 + d_total)                    # the linear step
    live = np.flatnonzero(high > 0.0)
    for _ in range(ROOT_STEPS):
        if not live.size:
            break
        here = m[live]
        total, d_total = _moved(a, b, here, live)
        f = here - total
        below = f < 0.0
        lo, hi = np.where(below, here, low[live]), np.where(below, high[live], here)
        newton = here - f / (1.0 + d_total)
        inside = (newton > lo) & (newton < hi)
        stop = (np.abs(f) <= ROOT_TOLERANCE) | (hi - lo <= ROOT_TOLERANCE)
        done = stop | (inside & (np.abs(newton - here) <= ROOT_TOLERANCE))    # a Newton step this short lands
        newton = np.where(inside, newton, 0.5 * (lo + hi))
        m[live], low[live], high[live] = np.where(stop, here, newton), lo, hi
        live = live[~done]
    gap = np.maximum(_progress_at(a, b, m)[0] - b.threshold, 0.0)      # |move_k| at the root
    after = np.clip(a.before + np.where(h, -gap, gap), 0.0, 1.0)
    return after, (after.mean(axis=1) if after.shape[1] > 1 else after[:, 0])


@functools.cache
def _kernels() -> SimpleNamespace:
    """The wire step and the driver (``step``, ``driver``; :func:`_step_numpy`,
    :func:`_driver_numpy`): compiled (:mod:`smamuscle.physics.compiled`, the same bits) where
    numba is installed, unless ``SMAMUSCLE_NUMBA=0``; else the NumPy ones. A compiled one
    returns None for what it leaves to NumPy (module docstring of ``compiled``)."""
    if os.environ.get("SMAMUSCLE_NUMBA", "").strip() != "0":
        try:
            from . import compiled
            return SimpleNamespace(step=compiled.step, driver=compiled.driver)
        except ImportError:                                   # numba is not installed
            pass
        except Exception as problem:                          # e.g. no folder where numba can cache
            print(f"smamuscle: the compiled wire step is unavailable ({problem}); the NumPy one runs "
                  "(the same numbers, slower); set SMAMUSCLE_NUMBA=0 to skip numba", file=sys.stderr)
    return SimpleNamespace(step=_step_numpy, driver=_driver_numpy)


def compiled() -> bool:
    """Whether the wire step runs compiled (numba, :func:`_kernels`): it then releases the GIL."""
    return _kernels().step is not _step_numpy


def _oriented(c, sigma):
    """(g(σ⁺), dg/dσ) of eq D."""
    g, half_sin = _progress((np.maximum(sigma, 0.0) - c.sig_s) * c.g_sig)
    return g, np.pi * half_sin * c.g_sig


#: the detwinning step's root: to this |η − ξ g(σ(η))| (docs/physics.md §4)
DETWIN_TOLERANCE = 1e-12


def _detwin_numpy(c, at, xi, eta, sigma, iterations: int = ROOT_STEPS, tolerance: float = DETWIN_TOLERANCE):
    """The implicit orientation step (eq D) of the wires ``at``, in place: the root of
    f(η) = η − ξ g(σ(η)), σ(η) = σ* − E ε_L (η − η*), by safeguarded Newton. f rises with η,
    f(η*) < 0 where the wire must orient, and f ≥ 0 where σ has fallen to σ_s (g = 0),
    which brackets the root. Wires already oriented as far as their stress requires
    (f(η*) ≥ −``tolerance``) are left alone."""
    xi_f, eta_f, sig_f = (a.reshape(-1) for a in (xi, eta, sigma))
    g, _ = _oriented(c, sig_f[at])
    at = at[xi_f[at] * g - eta_f[at] > tolerance]
    if not at.size:
        return
    x, e0, s0 = xi_f[at], eta_f[at], sig_f[at]
    stiffness = (c.E_A + c.dE * x) * c.eps_L                 # −dσ/dη at fixed strain
    low, high = e0, np.minimum(x, e0 + (s0 - c.sig_s) / stiffness)
    e = e0
    for _ in range(iterations):
        g, dg = _oriented(c, s0 - stiffness * (e - e0))
        f = e - x * g
        done = np.abs(f) <= tolerance                      # per wire: a wire's steps are its own
        if np.all(done):
            break
        low, high = np.where(f < 0.0, e, low), np.where(f < 0.0, high, e)
        newton = e - f / (1.0 + x * dg * stiffness)
        inside = (newton > low) & (newton < high)
        e = np.where(done, e, np.where(inside, newton, 0.5 * (low + high)))   # bisect outside the bracket
    e = np.maximum(e, e0)
    eta_f[at] = e
    sig_f[at] = s0 - stiffness * (e - e0)


def _check_broadcast(shape, current_A, strain):
    try:
        ok = np.broadcast_shapes(shape, np.shape(current_A), np.shape(strain)) == shape
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"sma.step: current_A {np.shape(current_A)} and strain {np.shape(strain)} must "
                         f"broadcast to the state shape {shape}; build the state with that shape")


# --- natural convection at the wire's temperature (Churchill & Chu 1975) ----------------

#: gravity, m/s²
GRAVITY_M_S2 = 9.81
#: air at 1 atm (Incropera & DeWitt, *Fundamentals of Heat and Mass Transfer*, Table A.4) at
#: 300 / 350 / 400 K: k = 26.3 / 30.0 / 33.8 mW/(m·K), ν = 15.89 / 20.92 / 26.41 mm²/s,
#: Pr = 0.707 / 0.700 / 0.690. Least-squares lines through the three, in the film temperature
#: T_f: (value at 350 K, slope per K); k within 0.1 % of the table, ν within 0.7 %.
AIR_CONDUCTIVITY_W_MK = (30.03e-3, 7.5e-5)
AIR_VISCOSITY_M2_S = (21.07e-6, 1.052e-7)
AIR_PRANDTL = 0.70
#: ψ = [1 + (0.559/Pr)^(9/16)]^(8/27) of Nu = {0.60 + 0.387 Ra^(1/6)/ψ}²
_PSI = (1.0 + (0.559 / AIR_PRANDTL) ** (9.0 / 16.0)) ** (8.0 / 27.0)
#: the table of x^(1/6) against |ΔT| (:func:`_root_table`): bins of the float bits, 2^10 per
#: octave from 2^-44 K (one ulp of 300 K) to 2^12 K, linear inside (relative error < 3.1e-8);
#: bin 0 holds ΔT = 0 (x^(1/6) = 0)
_TABLE_BITS, _TABLE_LOW, _TABLE_HIGH = 10, -44, 12
_TABLE_SHIFT = 52 - _TABLE_BITS
_TABLE_OFFSET = ((1023 + _TABLE_LOW) << _TABLE_BITS) - 1
_TABLES: dict[float, tuple[np.ndarray, np.ndarray]] = {}
#: a wire colder than the air by less than this (rounding at ambient) reads the table of the
#: warm side: x^(1/6) within 3e-8 (T_f differs by |ΔT|); colder ones get np.power
_COLDER_K = 1e-5
#: largest q = dt/τ at which 1/φ(q) = q/(1 − e^{−q}) is its Bernoulli series 1 + q/2 + q²/12
#: (relative error < q⁴/720 ≤ 1.1e-9), or, with − q⁴/720, the long one (< q⁶/30240 ≤ 2.2e-9);
#: beyond, the exact value
_SHORT_SERIES_Q, _LONG_SERIES_Q = 0.03, 0.2

_CONVECTION: weakref.WeakKeyDictionary[WireParams, SimpleNamespace] = weakref.WeakKeyDictionary()
_WORK = threading.local()


def _convection(params: WireParams) -> SimpleNamespace:
    """The constants of H = h(T) π d (W/(m·K)), the loss per unit length and kelvin, once per params.

    With x = |T − T_amb| / ((T + T_amb) ν(T_f)²) (so Ra = 2 g Pr d³ x: β = 1/T_f, α = ν/Pr),
    H = π k(T_f) Nu, √Nu = 0.60 + root · x^(1/6), root = 0.387 (2 g Pr d³)^(1/6)/ψ, and
    π k(T_f) = k_a + k_b T."""
    cv = _CONVECTION.get(params)
    if cv is None:
        p, (k_350, k_slope) = params, AIR_CONDUCTIVITY_W_MK
        h, T_amb = p.convection_W_m2K, p.ambient_temperature_K
        cv = _CONVECTION[params] = SimpleNamespace(
            constant=None if h is None else h * np.pi * p.diameter_m, T_amb=T_amb,
            k_a=np.pi * (k_350 + k_slope * (T_amb / 2.0 - 350.0)), k_b=np.pi * k_slope / 2.0,
            root=0.387 / _PSI * (2.0 * GRAVITY_M_S2 * AIR_PRANDTL) ** (1.0 / 6.0) * np.sqrt(p.diameter_m),
            capacity=p.density_kg_m3 * p.specific_heat_J_kgK * p.area_m2,          # ρ c A, J/(m·K)
            table=None if h is not None else _root_table(T_amb))
    return cv


def _sixth_root_of_x(delta_K, T_amb: float):
    """x^(1/6), x = |ΔT| / ((2 T_amb + ΔT) ν(T_f)²), T_f = T_amb + ΔT/2, by np.power."""
    nu_350, nu_slope = AIR_VISCOSITY_M2_S
    nu = nu_350 + nu_slope * (T_amb + 0.5 * delta_K - 350.0)
    return np.power(np.abs(delta_K) / ((2.0 * T_amb + delta_K) * nu * nu), 1.0 / 6.0)


def _root_table(T_amb: float) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) per bin of |ΔT| (:data:`_TABLE_BITS`): x^(1/6) = a + b |ΔT| on the wire's side
    above the air, the chord between the bin's ends; shared by the wires of one ambient."""
    table = _TABLES.get(T_amb)
    if table is None:
        bins = np.arange(1, ((_TABLE_HIGH - _TABLE_LOW) << _TABLE_BITS) + 2, dtype=np.int64)
        ends = ((bins + _TABLE_OFFSET) << _TABLE_SHIFT).view(np.float64)       # 2^-44 ... 2^12 K
        roots = _sixth_root_of_x(ends, T_amb)
        slope, intercept = np.zeros(bins.size), np.zeros(bins.size)
        slope[1:] = np.diff(roots) / np.diff(ends)
        intercept[1:] = roots[:-1] - slope[1:] * ends[:-1]
        if len(_TABLES) >= 8:
            _TABLES.clear()
        table = _TABLES[T_amb] = (intercept, slope)
    return table


def _work(shape) -> list[np.ndarray]:
    """Five float64 work arrays of ``shape``, this thread's (reused by every call, never returned:
    a fresh array of 1e5 wires costs as much as ten arithmetic passes over it)."""
    pools = getattr(_WORK, "pools", None)
    if pools is None:
        pools = _WORK.pools = {}
    work = pools.get(shape)
    if work is None:
        if len(pools) >= 4:
            pools.clear()
        work = pools[shape] = [np.empty(shape) for _ in range(5)]
    return work


def _conductance(cv, T, work) -> np.ndarray:
    """H = h(T) π d of Churchill–Chu at the temperatures ``T`` (a C-contiguous float64 array,
    its shape containing the per-unit fields'), in ``work[0]``, with ΔT = T − T_amb left in
    ``work[1]`` (``work[2:4]`` are scratch). np.power, np.cbrt or np.exp would cost more than
    the rest of the step: x^(1/6) comes from the table of |ΔT| (:func:`_root_table`), about
    15 passes over the wires in all."""
    H, delta, size, index = work[0], work[1], work[2], work[3].view(np.int64)
    np.subtract(T, cv.T_amb, out=delta)
    np.abs(delta, out=size)
    np.right_shift(size.view(np.int64), _TABLE_SHIFT, out=index)
    index -= _TABLE_OFFSET
    np.maximum(index, 0, out=index)                    # the bin of |ΔT|, 0 below 2^-44 K (take's own
    intercept, slope = cv.table                        # clipping mispredicts: 5x slower)
    np.take(slope, index, out=H, mode="clip")
    H *= size
    H += np.take(intercept, index, out=size, mode="clip")     # x^(1/6), within 3.1e-8
    if delta.min() < -_COLDER_K:                       # wires colder than the air: their own T_f
        colder = np.flatnonzero(delta < -_COLDER_K)
        H.reshape(-1)[colder] = _sixth_root_of_x(delta.reshape(-1)[colder], cv.T_amb)
    H *= cv.root
    H += 0.60
    H *= H                                             # Nu (0.36 at ΔT = 0)
    np.multiply(T, cv.k_b, out=size)
    size += cv.k_a                                     # π k(T_f)
    H *= size
    return H


def _inverse_phi(q, out, limit: float):
    """1/φ(q) = q/(1 − e^{−q}) into ``out``: its Bernoulli series, short (``_SHORT_SERIES_Q``)
    or long (``_LONG_SERIES_Q``), and the exact value where q exceeds ``limit``."""
    if limit == _LONG_SERIES_Q:
        np.multiply(q, q, out=out)
        out *= -1.0 / 720.0
        out += 1.0 / 12.0
        out *= q
    else:
        np.multiply(q, 1.0 / 12.0, out=out)
    out += 0.5
    out *= q
    out += 1.0
    if q.max() > limit:                                # a long step or a hot wire: exactly
        flat_q, flat = q.reshape(-1), out.reshape(-1)
        big = np.flatnonzero(flat_q > limit)
        flat[big] = flat_q[big] / -np.expm1(-flat_q[big])
    return out


def _exponential_euler(c, T, xi, current_A):
    """The thermal step with h(T): T* = T + (dt/(ρ c A)) (I² ρ_e(ξ)/A − H ΔT) φ(q), q = H dt/(ρ c A),
    φ(q) = (1 − e^{−q})/q, i.e. T* = T_ss + (T − T_ss) e^{−q} with H = h(T) π d frozen at the
    start-of-step T; returns (T*, a work array for the caller's scratch, 1/φ(q): valid until
    the next :func:`_work` of this shape)."""
    work = _work(T.shape)
    H = _conductance(c.convection, T, work)
    excess, q, den = work[1], work[2], work[3]         # excess: ΔT
    np.multiply(H, c.heat, out=q)                      # dt/τ(T)
    _inverse_phi(q, den, _SHORT_SERIES_Q)
    excess *= q                                        # q ΔT
    T_new = np.multiply(xi, c.d_rho_heat)
    T_new += c.rho_A_heat                              # ρ_e(ξ) dt/(ρ c A²)
    T_new *= current_A
    T_new *= current_A
    T_new -= excess
    T_new /= den
    T_new += T
    return T_new, excess, den


def _wires(params: WireParams, temperature_K, *others) -> tuple[np.ndarray, tuple]:
    """``temperature_K`` broadcast against the per-unit fields (and ``others``), as a C-contiguous
    float64 array of at least one dimension (itself when it is one), and the broadcast shape."""
    T = np.asarray(temperature_K, dtype=np.float64)
    shape = np.broadcast_shapes(T.shape, np.shape(params.diameter_m), *(np.shape(o) for o in others))
    if T.shape != shape:
        T = np.broadcast_to(T, shape)
    return np.ascontiguousarray(T).reshape(shape or (1,)), shape


def _loss_conductance(params: WireParams, temperature_K) -> np.ndarray:
    """H = h(T) π d per wire (W/(m·K)), a new array broadcast over the per-unit fields."""
    cv = _convection(params)
    T, shape = _wires(params, temperature_K)
    if cv.constant is not None:
        return np.array(np.broadcast_to(cv.constant, shape), dtype=np.float64)
    return _conductance(cv, T, _work(T.shape)).copy().reshape(shape)


def convection_W_m2K(params: WireParams, temperature_K):
    """The convection coefficient h (W/(m²·K)) of each wire at ``temperature_K`` (eq T).

    ``params.convection_W_m2K`` when it is set; when it is None, natural convection from a
    horizontal cylinder of the wire's diameter d in still air at ``params.ambient_temperature_K``
    (Churchill & Chu 1975, for any Rayleigh number):

        Nu = {0.60 + 0.387 Ra^(1/6) / [1 + (0.559/Pr)^(9/16)]^(8/27)}²,   h = Nu k / d,
        Ra = g β |T − T_amb| d³ / (ν α),   β = 1/T_f,  α = ν/Pr,  T_f = (T + T_amb)/2

    with the air's k(T_f) and ν(T_f) linear fits to Incropera & DeWitt's Table A.4 at 300, 350
    and 400 K (:data:`AIR_CONDUCTIVITY_W_MK`, :data:`AIR_VISCOSITY_M2_S`), Pr = 0.70. A wire
    colder than the air sheds the same plume downwards (|ΔT|); at ΔT = 0 Nu = 0.36. For the
    default wire h is 92.8 W/(m²·K) at ΔT → 0, 134 at 20 K, 145 at 50 K, 158 at 100 K. The sixth
    root is computed to 1.4e-9, h to 4e-10 of the formula (tested against np.power)."""
    if params.convection_W_m2K is not None:
        return np.full(np.shape(temperature_K), float(params.convection_W_m2K))
    return _loss_conductance(params, temperature_K) / (np.pi * params.diameter_m)


def thermal_time_constant_s(params: WireParams, temperature_K):
    """τ(T) = ρ c d / (4 h(T)) = ρ c A / (h π d), each wire's thermal time constant at ``temperature_K``
    without latent heat (docs/physics.md §2): the e-folding time of eq T at h frozen there."""
    return _convection(params).capacity / _loss_conductance(params, temperature_K)


# --- the heater driver ---------------------------------------------------------------

def driver_current_A(params: WireParams, temperature_K, martensite_fraction, hold_K, max_current_A,
                     response_s: float, dt_s: float):
    """The current over the next step of ``dt_s`` that holds a wire at ``hold_K``
    (docs/physics.md §2, the driver).

    The driver is feed-forward of the steady-state balance, h π d (T_hold − T_amb), plus
    proportional feedback of the heat the wire lacks, ρ c A (T_hold − T)/``response_s``.
    In continuous time that makes T approach T_hold as e^{−t/τ_h}, 1/τ_h = 1/τ +
    1/``response_s``, with no droop: at T = T_hold the power is exactly the loss. The
    current returned reproduces that approach exactly over the step (so the result does
    not depend on the step size), through the wire's present resistance ρ_e(ξ)/A, and is
    clipped to [0, ``max_current_A``]: I² = h π d A · max(c₀ + c₁ T, 0) / ρ_e(ξ).
    """
    c = _driver_coefficients(params, float(hold_K), float(response_s), float(dt_s))
    if c.step is not None:                                 # h(T) (Churchill–Chu)
        current = _kernels().driver(params, c, temperature_K, martensite_fraction, max_current_A)
        return _driver_numpy(params, c, temperature_K, martensite_fraction, max_current_A) if current is None \
            else current
    excess = np.asarray(temperature_K) * c.c1              # T_ss − T_amb that lands T on the approach
    excess += c.c0
    excess = np.maximum(excess, 0.0)
    excess *= c.loss_area
    excess /= c.rho_A + c.d_rho * np.asarray(martensite_fraction)
    return np.minimum(np.sqrt(excess), max_current_A)


_DRIVER: weakref.WeakKeyDictionary[WireParams, dict] = weakref.WeakKeyDictionary()


def _driver_coefficients(params: WireParams, hold_K: float, response_s: float, dt_s: float) -> SimpleNamespace:
    per_params = _DRIVER.setdefault(params, {})
    key = (hold_K, response_s, dt_s)
    c = per_params.get(key)
    if c is None and params.convection_W_m2K is None:     # h(T): per wire, every step (_driver_numpy)
        c = per_params[key] = SimpleNamespace(step=_coefficients(params, dt_s), hold_K=hold_K,
                                              response=dt_s / response_s)
    if c is None:
        p, h = params, params.convection_W_m2K
        assert h is not None, "h(T) is handled above"
        tau = p.thermal_time_constant_s
        decay, target = np.exp(-dt_s / tau), np.exp(-dt_s * (1.0 / tau + 1.0 / response_s))
        # T_end = T_hold + (T − T_hold)·target must equal T_ss + (T − T_ss)·decay
        c = per_params[key] = SimpleNamespace(
            step=None, c0=hold_K * (1.0 - target) / (1.0 - decay) - p.ambient_temperature_K,
            c1=(target - decay) / (1.0 - decay),
            loss_area=h * np.pi * p.diameter_m * p.area_m2,
            rho_A=p.resistivity_austenite_ohm_m,
            d_rho=p.resistivity_martensite_ohm_m - p.resistivity_austenite_ohm_m)
    return c


def _driver_numpy(params: WireParams, c, temperature_K, martensite_fraction, max_current_A):
    """:func:`driver_current_A` with h(T): the step moves T by (dt/(ρ c A)) (P − H ΔT) φ(q)
    (:func:`_exponential_euler`, H = h(T) π d, q = H dt/(ρ c A)); the approach asks for
    (T_hold − T)(1 − e^{−g}), g = q + dt/τ_d, so P = H ΔT + (T_hold − T) (ρ c A/dt) g φ(g)/φ(q):
    H (T_hold − T_amb) + ρ c A (T_hold − T)/τ_d as dt → 0, and exactly H(T_hold) (T_hold − T_amb)
    at T = T_hold."""
    s = c.step
    T, shape = _wires(params, temperature_K, martensite_fraction, max_current_A)
    work = _work(T.shape)
    H = _conductance(s.convection, T, work)
    delta, g, rest, den_g = work[1], work[2], work[3], work[4]      # delta: ΔT
    np.multiply(H, s.heat, out=g)                      # q
    _inverse_phi(g, rest, _SHORT_SERIES_Q)             # 1/φ(q), as the step has it
    g += c.response                                    # g = q + dt/τ_d
    _inverse_phi(g, den_g, _LONG_SERIES_Q)
    g *= rest
    g /= den_g
    np.subtract(c.hold_K, T, out=rest)
    g *= rest
    g /= s.heat                                        # (T_hold − T) (ρ c A/dt) g φ(g)/φ(q)
    delta *= H
    g += delta                                         # P, W/m
    np.maximum(g, 0.0, out=g)
    g *= s.area
    np.multiply(martensite_fraction, s.d_rho, out=rest)
    rest += s.rho_A
    g /= rest                                          # I² = P A / ρ_e(ξ)
    return np.minimum(np.sqrt(g, out=g), max_current_A).reshape(shape)


# --- analytic helpers and heat bookkeeping (used by the physics tests) -----------------

def _resistivity(params, xi):
    return params.resistivity_austenite_ohm_m + xi * (params.resistivity_martensite_ohm_m
                                                      - params.resistivity_austenite_ohm_m)


def steady_state_temperature_K(params: WireParams, current_A, martensite_fraction=1.0):
    """Joule/convection balance at fixed ξ: T = T_amb + I² ρ_e(ξ) / (A h(T) π d), with a
    constant h in closed form, with h(T) by fixed-point iteration ΔT ← I² ρ_e/(A h(T) π d)
    (a contraction: h grows about as ΔT^0.1) to 1e-10 K."""
    if params.convection_W_m2K is not None:
        conductance = params.convection_W_m2K * np.pi * params.diameter_m
        return params.ambient_temperature_K + (np.square(current_A) * _resistivity(params, martensite_fraction)
                                               / (params.area_m2 * conductance))
    T_amb = params.ambient_temperature_K
    heating = np.square(current_A) * _resistivity(params, martensite_fraction) / params.area_m2    # W/m
    T = np.full(np.broadcast_shapes(np.shape(heating), np.shape(params.diameter_m)), T_amb)
    for _ in range(200):
        new = T_amb + heating / _loss_conductance(params, T)
        if np.all(np.abs(new - T) <= 1e-10):
            return new
        T = new
    raise ArithmeticError("sma.steady_state_temperature_K: the balance did not converge")


def constant_current_temperature_K(params: WireParams, current_A, time_s, initial_temperature_K=None,
                                   martensite_fraction=1.0):
    """T(t) at constant current and fixed ξ without latent heat, the exact solution of eq T.

    With a constant h, T_ss + (T_0 − T_ss) e^{−t/τ}. With h(T) (Churchill–Chu) the ODE
    ρ c A dT/dt = I² ρ_e(ξ)/A − h(T) π d (T − T_amb) integrated by scipy's DOP853 (rtol 1e-13,
    atol 1e-11 K) with its dense output, to about 1e-10 K; times ≥ 0."""
    T0 = params.ambient_temperature_K if initial_temperature_K is None else initial_temperature_K
    T_ss = steady_state_temperature_K(params, current_A, martensite_fraction)
    if params.convection_W_m2K is not None:
        return T_ss + (T0 - T_ss) * np.exp(-np.asarray(time_s) / params.thermal_time_constant_s)
    from scipy.integrate import solve_ivp

    times = np.asarray(time_s, dtype=np.float64)
    if np.any(times < 0):
        raise ValueError("sma.constant_current_temperature_K: time_s must be >= 0")
    wires = np.broadcast_shapes(np.shape(T0), np.shape(T_ss))
    start = np.broadcast_to(np.asarray(T0, dtype=np.float64), wires).reshape(-1)
    heating = np.broadcast_to(np.square(current_A) * _resistivity(params, martensite_fraction) / params.area_m2,
                              wires)                                           # I² ρ_e/A, W/m
    capacity = np.broadcast_to(_convection(params).capacity, wires)

    def rate(_, T):
        T = T.reshape(wires)
        return ((heating - _loss_conductance(params, T) * (T - params.ambient_temperature_K)) / capacity).reshape(-1)

    end = float(times.max(initial=0.0))
    solution = solve_ivp(rate, (0.0, end), start, method="DOP853", rtol=1e-13, atol=1e-11, dense_output=True) \
        if end > 0 else None
    if solution is not None and not solution.success:
        raise ArithmeticError(f"sma.constant_current_temperature_K: {solution.message}")
    unique, at = np.unique(times, return_inverse=True)
    values = np.stack([start if t == 0 or solution is None else solution.sol(t) for t in unique], axis=-1)
    out = np.broadcast_shapes(times.shape, wires)
    wire = np.broadcast_to(np.arange(int(np.prod(wires))).reshape(wires), out)
    return values[wire, np.broadcast_to(at.reshape(times.shape), out)]


def joule_power_W(params: WireParams, state: SMAState, current_A):
    """Joule power per wire, I² ρ_e(ξ) L / A (what ``step`` applies over the next step)."""
    return joule_power_at_W(params, state.martensite_fraction, current_A)


def joule_power_at_W(params: WireParams, martensite_fraction, current_A):
    """Joule power per wire at martensite fraction ξ, I² ρ_e(ξ) L / A."""
    return np.square(current_A) * _resistivity(params, martensite_fraction) * params.length_m / params.area_m2


def convective_power_W(params: WireParams, state: SMAState):
    """Heat lost to the air per wire, h(T) π d L (T − T_amb)."""
    if params.convection_W_m2K is not None:
        return (params.convection_W_m2K * np.pi * params.diameter_m * params.length_m
                * (state.temperature_K - params.ambient_temperature_K))
    return (_loss_conductance(params, state.temperature_K) * params.length_m
            * (state.temperature_K - params.ambient_temperature_K))


def stored_energy_J(params: WireParams, state: SMAState):
    """Sensible heat above ambient plus latent heat absorbed (1 − ξ), per wire."""
    mass = params.density_kg_m3 * params.area_m2 * params.length_m
    return mass * (params.specific_heat_J_kgK * (state.temperature_K - params.ambient_temperature_K)
                   + params.latent_heat_J_kg * (1.0 - state.martensite_fraction))


def step_energy_J(params: WireParams, state: SMAState, current_A, dt_s: float, next_state: SMAState | None = None):
    """(Joule in, convected out) per wire over the next ``step`` of ``dt_s`` from ``state``.

    Exact for the scheme: constant Joule power, exponential temperature segment with h (and
    so τ) frozen at the start-of-step temperature, its factor 1 − e^{−dt/τ} as the step
    computes it (q φ(q), :func:`_exponential_euler`). With ``next_state``, the state that
    step returned, the convected heat includes the share 1 − φ(q) of the step's heat of
    transformation that the air took while it was released (S4); without it, a step that
    transforms is short of that.
    """
    joule = joule_power_W(params, state, current_A) * dt_s
    T0, T_amb = state.temperature_K, params.ambient_temperature_K
    if params.convection_W_m2K is not None:
        q = dt_s / params.thermal_time_constant_s
        inverse_phi = q / -np.expm1(-q)
        H = params.convection_W_m2K * np.pi * params.diameter_m
        T_ss = steady_state_temperature_K(params, current_A, state.martensite_fraction)
    else:
        H = _loss_conductance(params, T0)
        q = H * _coefficients(params, dt_s).heat                                  # dt/τ(T0)
        inverse_phi = _inverse_phi(q, np.empty_like(q), _SHORT_SERIES_Q)
        T_ss = T_amb + np.square(current_A) * _resistivity(params, state.martensite_fraction) / (params.area_m2 * H)
    mean_excess = (T_ss - T_amb) + (T0 - T_ss) / inverse_phi
    convected = H * params.length_m * mean_excess * dt_s
    if next_state is not None:
        thermal_end = T_ss + (T0 - T_ss) * (1.0 - q / inverse_phi)                # T* of S1
        capacity = params.density_kg_m3 * params.specific_heat_J_kgK * params.area_m2 * params.length_m
        convected = convected + capacity * (next_state.temperature_K - thermal_end) * (inverse_phi - 1.0)
    return joule, convected


def wire_resistance_ohm(params: WireParams, martensite_fraction, strain):
    """Electrical resistance of each wire, R = ρ_e(ξ) ℓ (1 + ε)² / A (Ω), what a driver
    switching a fixed supply voltage sees.

    ρ_e(ξ) = ξ ρ_M + (1 − ξ) ρ_A; ℓ = ``params.length_m`` and A = ``params.area_m2`` are the
    wire's stress-free austenite length and section, and ``strain`` ε is relative to that
    length (as in :func:`step`). NiTi deforms at constant volume, so a wire stretched by
    (1 + ε) is (1 + ε) longer and its section (1 + ε) smaller: R ∝ (1 + ε)². At ε = 0 a cold
    (ξ = 1) wire is ρ_M ℓ/A, a hot one (ξ = 0) ρ_A ℓ/A (10.2 and 12.7 Ω for 100 mm of the
    default wire: R rises 25 % as it transforms). The thermal step (eq T) heats with the
    current through ρ_e(ξ)/A per length, without the (1 + ε)² geometry.
    """
    xi = np.asarray(martensite_fraction, dtype=np.float64)
    stretch = 1.0 + np.asarray(strain, dtype=np.float64)
    resistivity = params.resistivity_austenite_ohm_m + xi * (params.resistivity_martensite_ohm_m
                                                             - params.resistivity_austenite_ohm_m)
    return resistivity * params.length_m * (stretch * stretch) / params.area_m2
