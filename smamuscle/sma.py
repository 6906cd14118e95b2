"""Lumped SMA wire model, vectorised over any array shape (usually ``(n_runs, n_units)``).

Pure functions of immutable state: ``step(params, state, current_A, strain, dt_s)``
returns a new :class:`SMAState` and the wire tensions. Equations (PHYSICS.md §2):

Thermal, per unit length, A = π d²/4 (eq T)::

    ρ c A dT/dt = I² ρ_e(ξ)/A − h π d (T − T_amb) + ρ ΔH A dξ/dt,   ρ_e = ξ ρ_M + (1 − ξ) ρ_A

(ξ = martensite fraction; M→A, dξ < 0, absorbs latent heat).

Phase (Liang & Rogers 1990 cosine kinetics; Clausius–Clapeyron shift, eq P). With the
zero-stress temperatures A_s⁰ … M_f⁰ (:meth:`WireParams.zero_stress_temperatures_K`) and
σ⁺ = max(σ, 0) (a slack wire carries no stress), heating (A band) is driven by
x = T − σ⁺/C_A, cooling (M band) by y = T − σ⁺/C_M::

    heating  ξ = r_A · ½[1 + cos θ],  θ = clip(π (x − A_s⁰)/(A_f⁰ − A_s⁰), 0, π)
    cooling  1 − ξ = r_M · ½[1 + cos φ],  φ = clip(π (M_s⁰ − y)/(M_s⁰ − M_f⁰), 0, π)

ξ only falls on the A branch and only rises on the M branch; otherwise it is kept
(constant T keeps ξ). The branch scale r ∈ [0, 1] is re-anchored at every step so the
branch passes through the current (T, ξ): a reversal starts a minor loop from the current
ξ, which therefore stays inside the major loop (r = 1). The memory is the state's
``band_progress`` p = ½(1 − cos(angle)) at the end of the last step, signed + in the A band
and − in the M band (0 between them), so r = u / (1 − |p|) with u = ξ (A) or 1 − ξ (M).
If both bands apply at once (only possible when C_A > C_M under high stress) A wins.

Constitutive (Liang & Rogers 1990; Brinson 1993, eq C)::

    σ = E(ξ) [ε + ε_r (1 − ξ)] + Θ (T − T_amb),   E(ξ) = E_A + ξ (E_M − E_A)

``strain`` ε is the engineering strain of the wire relative to its stress-free length in
the cold, installed (martensite) state, at the ambient temperature; ε_r =
``recoverable_strain`` is the transformation strain that martensite holds (Brinson's
ε_L ξ_S0) and gives back on heating. A plant with a wire of rest length L_rest passes
``strain = pre_strain + (L − L_rest) / length_m``. Tension = max(0, σ) · A.

Integration scheme (one step of dt, typically 1–5 ms; τ = ρ c d / 4h ≈ 0.9 s):

1. Thermal: exact exponential (exponential-Euler) update of the linear ODE with the Joule
   power frozen at the step's start ξ: T* = T_ss + (T − T_ss) e^{−dt/τ}. It is the exact
   solution for piecewise-constant heating, unconditionally stable and never overshoots
   T_ss, whatever dt.
2. Phase: the branch equation, the latent-heat term (T = T* + (ΔH/c) Δξ) and the stress
   feedback (σ depends on ξ at the given strain) are solved together by one linearly
   implicit (Newton) step about (T*, ξ): Δu = min(0, r w̄ − u) / (1 + r |dw̄/dz| k), with
   w̄ = ½(1 + cos), z = x or y and k = ΔH/c − (∂σ/∂ξ)/C ≥ 0. Latent heat and stress both
   *oppose* the transformation, so the denominator is ≥ 1: the step is damped, cannot
   overshoot the branch (ξ stays in [0, 1]), and is exact to first order; the next step
   re-anchors on the exact branch, so the linearisation error does not accumulate.
3. Latent heat is then applied exactly as T = T* + (ΔH/c) Δξ, so energy is conserved to
   rounding: Joule in = Δ(sensible + latent) + convected out, with the per-step convected
   energy given by :func:`step_energy_J` (exact for the exponential segment).

Latent heat can be turned off with ``params.replace(latent_heat_J_kg=0.0)``; a
phase-independent resistivity with ``resistivity_martensite_ohm_m = resistivity_austenite_ohm_m``.
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from .wire import WireParams

__all__ = ["SMAState", "initial_state", "step", "stress_Pa", "tension_N", "strain_for_stress",
           "steady_state_temperature_K", "constant_current_temperature_K", "joule_power_W",
           "convective_power_W", "stored_energy_J", "step_energy_J"]


@dataclass(frozen=True)
class SMAState:
    """State of an array of wires (all fields share one shape, read-only arrays).

    temperature_K : wire temperature.
    martensite_fraction : ξ ∈ [0, 1] (1 = cold martensite, 0 = austenite).
    band_progress : hysteresis memory, signed transformation progress along the current
        band at the end of the last step (+ A band, − M band, 0 between the bands).
    """

    temperature_K: np.ndarray
    martensite_fraction: np.ndarray
    band_progress: np.ndarray


def _frozen(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    a.flags.writeable = False
    return a


def initial_state(params: WireParams, shape: tuple[int, ...]) -> SMAState:
    """Relaxed wires: ambient temperature, all martensite, no hysteresis memory."""
    shape = tuple(shape)
    return SMAState(_frozen(np.full(shape, params.ambient_temperature_K)),
                    _frozen(np.ones(shape)), _frozen(np.zeros(shape)))


# Coefficients that depend on params (and dt) only, computed once per params object.
_CACHE: "weakref.WeakKeyDictionary[WireParams, dict]" = weakref.WeakKeyDictionary()


def _coefficients(params: WireParams, dt_s: float) -> SimpleNamespace:
    per_params = _CACHE.setdefault(params, {})
    c = per_params.get(dt_s)
    if c is None:
        p = params
        a_s, a_f, m_s, m_f = p.zero_stress_temperatures_K()
        area = p.area_m2
        conductance = p.convection_W_m2K * np.pi * p.diameter_m             # h π d, W/(m K)
        tau = p.thermal_time_constant_s
        c = SimpleNamespace(
            area=area, T_amb=p.ambient_temperature_K,
            inv_area_conductance=1.0 / (area * conductance),
            b=-np.expm1(-dt_s / tau),                                     # 1 − e^{−dt/τ}
            rho_A=p.resistivity_austenite_ohm_m,
            d_rho=p.resistivity_martensite_ohm_m - p.resistivity_austenite_ohm_m,
            E_A=p.modulus_austenite_Pa, dE=p.modulus_martensite_Pa - p.modulus_austenite_Pa,
            eps_r=p.recoverable_strain, theta=p.thermoelastic_Pa_K,
            L_c=p.latent_heat_J_kg / p.specific_heat_J_kgK,                 # ΔH/c, K
            kA=np.pi / (a_f - a_s), kM=np.pi / (m_s - m_f),                 # rad per K
            inv_CA=1.0 / p.clausius_austenite_Pa_K, inv_CM=1.0 / p.clausius_martensite_Pa_K,
            a_s=a_s, m_s=m_s)
        c.theta_A0 = c.kA * (c.T_amb - a_s)     # θ = kA (x − A_s) = kA (T − T_amb) + theta_A0 − …
        c.phi_M0 = c.kM * (m_s - c.T_amb)
        c.same_C = c.inv_CA == c.inv_CM
        c.same_k = bool(np.all(c.kA == c.kM)) and np.shape(c.kA) == np.shape(c.kM)
        per_params[dt_s] = c
    return c


def stress_Pa(params: WireParams, strain, temperature_K, martensite_fraction):
    """Constitutive law (eq C): σ = E(ξ)[ε + ε_r(1 − ξ)] + Θ(T − T_amb); may be < 0 (slack)."""
    xi = martensite_fraction
    modulus = params.modulus_austenite_Pa + xi * (params.modulus_martensite_Pa - params.modulus_austenite_Pa)
    return (modulus * (strain + params.recoverable_strain * (1.0 - xi))
            + params.thermoelastic_Pa_K * (temperature_K - params.ambient_temperature_K))


def tension_N(params: WireParams, strain, temperature_K, martensite_fraction):
    """Wire tension max(0, σ) · A; a slack wire carries no compression."""
    return np.maximum(stress_Pa(params, strain, temperature_K, martensite_fraction), 0.0) * params.area_m2


def strain_for_stress(params: WireParams, stress, temperature_K, martensite_fraction):
    """The strain at which the wire carries ``stress`` (inverse of eq C), e.g. a dead load."""
    xi = martensite_fraction
    modulus = params.modulus_austenite_Pa + xi * (params.modulus_martensite_Pa - params.modulus_austenite_Pa)
    thermal = params.thermoelastic_Pa_K * (temperature_K - params.ambient_temperature_K)
    return (stress - thermal) / modulus - params.recoverable_strain * (1.0 - xi)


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
    c = _coefficients(params, dt_s)
    T, xi, p = state.temperature_K, state.martensite_fraction, state.band_progress

    # 1. thermal, exact exponential with Joule power at the start-of-step ξ (eq T)
    heat_rise = current_A * current_A * (c.rho_A + c.d_rho * xi) * c.inv_area_conductance  # T_ss − T_amb
    dT = (heat_rise + (c.T_amb - T)) * c.b
    T_star = T + dT

    # 2. stress at (ε, ξ, T*) and the branch angles (eq C, eq P)
    modulus = c.E_A + c.dE * xi
    elastic = (strain + c.eps_r) - c.eps_r * xi                 # ε + ε_r (1 − ξ)
    rel_T = T_star - c.T_amb
    sigma = modulus * elastic + c.theta * rel_T
    sig_pos = np.maximum(sigma, 0.0)
    theta_A = np.clip(c.kA * rel_T + c.theta_A0 - (c.kA * c.inv_CA) * sig_pos, 0.0, np.pi)
    in_A = theta_A > 0.0
    phi_M = np.clip((c.kM * c.inv_CM) * sig_pos - c.kM * rel_T + c.phi_M0, 0.0, np.pi)
    angle = np.where(in_A, theta_A, phi_M)
    cosine = np.cos(angle)
    w_bar = 0.5 + 0.5 * cosine                                   # ½(1 + cos): branch shape
    sine = np.sqrt(np.maximum(1.0 - cosine * cosine, 0.0))     # sin(angle) ≥ 0 on [0, π]

    sgn = in_A * 2.0 - 1.0                                      # +1 A band, −1 otherwise
    u = 0.5 + sgn * (xi - 0.5)                                   # phase being consumed: ξ or 1 − ξ
    r = np.minimum(u / np.maximum(1.0 - np.maximum(sgn * p, 0.0), 1e-12), 1.0)   # branch scale

    # linearly implicit correction: k = dz/d(consumed fraction) via latent heat and stress
    dsig_dxi = np.minimum(c.dE * elastic - modulus * c.eps_r, 0.0) * (sigma > 0.0)
    inv_C = c.inv_CA if c.same_C else c.inv_CM + (c.inv_CA - c.inv_CM) * in_A
    k_rad = c.kA if c.same_k else c.kM + (c.kA - c.kM) * in_A
    q = 0.5 * k_rad * sine * (c.L_c - dsig_dxi * inv_C)          # |dw/du| along the branch
    du = np.minimum(r * w_bar - u, 0.0) / (1.0 + r * q)
    xi_new = np.clip(xi + sgn * du, 0.0, 1.0)
    dxi = xi_new - xi
    T_new = T_star + c.L_c * dxi                                 # latent heat (step 3)
    p_new = sgn * np.maximum(1.0 - w_bar + q * du, 0.0)

    modulus = modulus + c.dE * dxi
    elastic = elastic - c.eps_r * dxi
    tension = np.maximum(modulus * elastic + c.theta * (T_new - c.T_amb), 0.0) * c.area
    return SMAState(_frozen(T_new), _frozen(xi_new), _frozen(p_new)), tension


# --- analytic helpers and heat bookkeeping (used by the physics tests) -----------------

def _resistivity(params, xi):
    return params.resistivity_austenite_ohm_m + xi * (params.resistivity_martensite_ohm_m
                                                      - params.resistivity_austenite_ohm_m)


def steady_state_temperature_K(params: WireParams, current_A, martensite_fraction=1.0):
    """Joule/convection balance at fixed ξ: T_amb + I² ρ_e(ξ) / (A h π d)."""
    conductance = params.convection_W_m2K * np.pi * params.diameter_m
    return params.ambient_temperature_K + (np.square(current_A) * _resistivity(params, martensite_fraction)
                                           / (params.area_m2 * conductance))


def constant_current_temperature_K(params: WireParams, current_A, time_s, initial_temperature_K=None,
                                   martensite_fraction=1.0):
    """T(t) = T_ss + (T_0 − T_ss) e^{−t/τ}: the exact solution at constant current, no latent heat."""
    T0 = params.ambient_temperature_K if initial_temperature_K is None else initial_temperature_K
    T_ss = steady_state_temperature_K(params, current_A, martensite_fraction)
    return T_ss + (T0 - T_ss) * np.exp(-np.asarray(time_s) / params.thermal_time_constant_s)


def joule_power_W(params: WireParams, state: SMAState, current_A):
    """Joule power per wire, I² ρ_e(ξ) L / A (what ``step`` applies over the next step)."""
    return np.square(current_A) * _resistivity(params, state.martensite_fraction) * params.length_m / params.area_m2


def convective_power_W(params: WireParams, state: SMAState):
    """Heat lost to the air per wire, h π d L (T − T_amb)."""
    return (params.convection_W_m2K * np.pi * params.diameter_m * params.length_m
            * (state.temperature_K - params.ambient_temperature_K))


def stored_energy_J(params: WireParams, state: SMAState):
    """Sensible heat above ambient plus latent heat absorbed (1 − ξ), per wire."""
    mass = params.density_kg_m3 * params.area_m2 * params.length_m
    return mass * (params.specific_heat_J_kgK * (state.temperature_K - params.ambient_temperature_K)
                   + params.latent_heat_J_kg * (1.0 - state.martensite_fraction))


def step_energy_J(params: WireParams, state: SMAState, current_A, dt_s: float):
    """(Joule in, convected out) per wire over the next ``step`` of ``dt_s`` from ``state``.

    Exact for the scheme: constant Joule power, exponential temperature segment.
    """
    tau = params.thermal_time_constant_s
    T_ss = steady_state_temperature_K(params, current_A, state.martensite_fraction)
    T0, T_amb = state.temperature_K, params.ambient_temperature_K
    mean_excess = (T_ss - T_amb) + (T0 - T_ss) * (-np.expm1(-dt_s / tau)) * tau / dt_s
    conductance = params.convection_W_m2K * np.pi * params.diameter_m * params.length_m
    return joule_power_W(params, state, current_A) * dt_s, conductance * mean_excess * dt_s
