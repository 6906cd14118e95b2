"""Lumped SMA wire model, vectorised over any array shape (usually ``(n_runs, n_units)``).

Pure functions of immutable state: ``step(params, state, current_A, strain, dt_s)``
returns a new :class:`SMAState` and the wire tensions. Equations (docs/physics.md §2, §4):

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
(constant T keeps ξ). The branch scale r ≤ 1 is re-anchored so that the branch passes
through the current (T, ξ): a reversal starts a minor loop from the current ξ, which
therefore stays inside the major loop (r = 1). The memory is the state's ``band_progress``
w = ½(1 − cos) at the end of the last step, signed + in the A band and − in the M band or
between the bands (where w = 0); r = u / (1 − |w|) with u = ξ (A band) or 1 − ξ (M band).
Once a band has nothing left to transform (u = 0) the size of w no longer matters and it is
kept as ±1. C_A ≤ C_M (validated) keeps the stress-shifted bands apart.

Constitutive (Liang & Rogers 1990; Brinson 1993, eq C)::

    σ = E(ξ) [ε + ε_r (1 − ξ)] + Θ (T − T_amb),   E(ξ) = E_A + ξ (E_M − E_A)

``strain`` ε is the engineering strain of the wire relative to its stress-free length in
the cold, installed (martensite) state at ambient temperature; ε_r = ``recoverable_strain``
is the transformation strain that martensite holds (Brinson's ε_L ξ_S0) and gives back on
heating. A plant with a wire of rest length L_rest passes
``strain = pre_strain + (L − L_rest) / length_m``. Tension = max(0, σ) · A ≥ 0.

Integration scheme, one step of dt (1–5 ms; τ = ρ c d / 4h ≈ 0.90 s):

1. Thermal: exact exponential (exponential-Euler) update of the linear ODE with the Joule
   power frozen at the step's start ξ: T* = T_ss + (T − T_ss) e^{−dt/τ}. Exact for
   piecewise-constant heating, unconditionally stable, never overshoots T_ss.
2. Phase: the branch equation, the latent heat (T = T* + (ΔH/c) Δξ) and the stress
   feedback (σ depends on ξ at the given strain) are solved together by one linearly
   implicit (Newton) step about (T*, ξ)::

       Δu = min(0, u (w_prev − w*)) / ((1 − w_prev) + u dw/du),
       dw/du = π/(band width) · ½ sin(angle) · (ΔH/c − (dσ⁺/dξ)/C) ≥ 0.

   Latent heat and stress both *oppose* the transformation (dw/du ≥ 0), so the step is
   damped and lands between the current ξ and the branch: ξ stays in [0, 1] and cannot
   overshoot, for any dt. It is exact to first order, and the next step re-anchors on the
   exact branch, so the linearisation error (≈ 4e-4 in ξ at dt = 1 ms) does not
   accumulate; the whole step converges at first order in dt (0.1 K, 4 mN at 5 ms).
3. Latent heat is applied exactly as T = T* + (ΔH/c) Δξ, so energy is conserved to
   rounding: Joule in = Δ(sensible + latent) + convected out (see :func:`step_energy_J`).

Latent heat is switched off by ``params.replace(latent_heat_J_kg=0.0)``; resistivity is
made phase-independent by ``resistivity_martensite_ohm_m = resistivity_austenite_ohm_m``.

Speed: no loop over units, and arithmetic in place in per-thread scratch arrays. Every
wire gets the thermal step, its stress and its band; the phase step, most of the work,
only the wires that can move (u > 0), which in a controlled bundle are a few percent at
any time: they are gathered, or all wires are stepped when most can move (the same bits
either way, tested). The cosine is an exact-to-1e-11 polynomial (np.cos costs as much as
the rest of the step). For 6,400 wires a step takes about 60 µs when none can move and
300 µs when all can.
"""
from __future__ import annotations

import threading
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
        band at the end of the last step (+ A band, − M band or between the bands; ±1 once
        the band has nothing left to transform).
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
_CACHE: weakref.WeakKeyDictionary[WireParams, dict] = weakref.WeakKeyDictionary()


def _coefficients(params: WireParams, dt_s: float) -> SimpleNamespace:
    per_params = _CACHE.setdefault(params, {})
    c = per_params.get(dt_s)
    if c is not None:
        return c
    p = params
    a_s, a_f, m_s, m_f = p.zero_stress_temperatures_K()
    area = p.area_m2
    b = -np.expm1(-dt_s / p.thermal_time_constant_s)                  # 1 − e^{−dt/τ}
    joule = b / (area * p.convection_W_m2K * np.pi * p.diameter_m)     # (1 − e^{−dt/τ}) / (A h π d)
    theta, eps_r, dE = p.thermoelastic_Pa_K, p.recoverable_strain, p.modulus_martensite_Pa - p.modulus_austenite_Pa
    L_c = p.latent_heat_J_kg / p.specific_heat_J_kgK                    # ΔH / c, K
    gA, gM = 1.0 / (a_f - a_s), 1.0 / (m_s - m_f)                       # band fraction per K
    c = SimpleNamespace(
        area=area, a=1.0 - b, b_Tamb=b * p.ambient_temperature_K,
        joule=joule, rho_A=p.resistivity_austenite_ohm_m,
        d_rho=p.resistivity_martensite_ohm_m - p.resistivity_austenite_ohm_m,
        E_A=p.modulus_austenite_Pa, dE=dE, eps_r=eps_r, dE_eps_r=dE * eps_r,
        # dσ/dξ at fixed strain, latent heating included: dE ε − 2 dE ε_r ξ + dsig_0
        two_dE_eps_r=2.0 * dE * eps_r, dsig_0=dE * eps_r - eps_r * p.modulus_austenite_Pa + theta * L_c,
        theta=theta, theta_Tamb=theta * p.ambient_temperature_K, L_c=L_c,
        inv_CA=1.0 / p.clausius_austenite_Pa_K, inv_CM=1.0 / p.clausius_martensite_Pa_K,
        a_s=a_s, same_width=bool(np.array_equal(gA, gM)),
        band=np.stack(np.broadcast_arrays(gA, gM, m_s)))  # what the phase step gathers per wire
    per_params[dt_s] = c
    return c


# ½(1 − cos π z) = ½ + t P(t²), t = z − ½, for z in [0, 1]: a degree-11 least-squares fit on
# Chebyshev nodes, endpoints exact (0 and 1), monotone, |error| < 9e-12 (tested against np.cos);
# 2–3x faster than np.cos.
_P = (1.570796326575687, -2.583856366738096, 1.2750813073618132, -0.2996228520859554,
      0.041012106641756425, -0.003494992898813649)


def _progress(z, out, scratch):
    """Liang–Rogers band progress w = ½(1 − cos π z), z clipped to [0, 1] in place, into ``out``."""
    t = np.maximum(z, 0.0, out=z)
    np.minimum(t, 1.0, out=t)
    t -= 0.5
    t2 = np.multiply(t, t, out=scratch)
    w = np.multiply(t2, _P[5], out=out)
    for coefficient in _P[4:0:-1]:
        w += coefficient
        w *= t2
    w += _P[0]
    w *= t
    w += 0.5
    return w


#: below this fraction of wires that can move, the phase step gathers them
GATHER_BELOW = 0.7

_SCRATCH = threading.local()
#: every wire's scratch arrays, and the flat ones of the phase step (first k used)
_BUFFERS = ("tmp", "sigma", "x_A", "u")
_PHASE_BUFFERS = ("xi", "T", "sgn", "u", "sigma", "gA", "gM", "m_s", "z_A", "z", "w", "t2", "w_prev",
                  "dsig", "tmp", "slope", "q", "du", "dxi")


def _workspace(shape: tuple[int, ...]) -> SimpleNamespace:
    """Scratch arrays for ``step`` (per thread and shape; never returned to callers)."""
    spaces = _SCRATCH.__dict__.setdefault("spaces", {})
    ws = spaces.get(shape)
    if ws is None:
        if len(spaces) >= 8:
            spaces.clear()
        size = int(np.prod(shape))
        ws = SimpleNamespace(**{name: np.empty(shape) for name in _BUFFERS}, mask=np.empty(shape, bool),
                             phase=SimpleNamespace(**{name: np.empty(size) for name in _PHASE_BUFFERS},
                                                   in_A=np.empty(size, bool), taut=np.empty(size, bool)))
        spaces[shape] = ws
    return ws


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
    shape = T.shape
    if np.shape(current_A) != shape or np.shape(strain) != shape:
        _check_broadcast(shape, current_A, strain)
    if not shape:                                   # 0-d state: work on shape (1,), return 0-d
        T, xi, p = T.reshape(1), xi.reshape(1), p.reshape(1)
    ws = _workspace(T.shape)
    tmp = ws.tmp
    # In-place arithmetic into a per-thread workspace keeps allocations to the outputs
    # (allocating and first-touching large temporaries costs more than the math).

    # 1. thermal (eq T): exact exponential step, Joule power at the start-of-step ξ
    T_new = np.multiply(xi, c.d_rho, out=np.empty(T.shape))   # outputs: C-ordered float64
    T_new += c.rho_A                                # ρ_e(ξ)
    T_new *= c.joule                                # · (1 − e^{−dt/τ}) / (A h π d)
    T_new *= current_A
    T_new *= current_A                              # (1 − e^{−dt/τ}) (T_ss − T_amb)
    T_new += np.multiply(T, c.a, out=tmp)
    T_new += c.b_Tamb                               # T* = T_ss + (T − T_ss) e^{−dt/τ}

    # 2. stress at (ε, ξ, T*) (eq C) and the band the wire is in (eq P)
    # (few scratch arrays: after a MuJoCo step each one is a cache miss)
    sigma = np.multiply(xi, c.dE, out=ws.sigma)
    sigma += c.E_A                                  # E(ξ)
    elastic = np.multiply(xi, -c.eps_r, out=tmp)
    elastic += strain
    elastic += c.eps_r                              # ε + ε_r (1 − ξ)
    sigma *= elastic
    sigma += np.multiply(T_new, c.theta, out=tmp)
    sigma -= c.theta_Tamb                           # σ*
    x_A = np.maximum(sigma, 0.0, out=ws.x_A)        # σ⁺: a slack wire is stress-free
    x_A *= -c.inv_CA
    x_A += T_new
    x_A -= c.a_s                                    # x − A_s⁰, x = T − σ⁺/C_A: the A band is x_A > 0
    p_new = np.copysign(1.0, x_A)                   # +1: A band, −1: M band or between
    u = np.subtract(xi, 0.5, out=ws.u)
    u *= p_new
    u += 0.5                                        # fraction being consumed: ξ (A) or 1 − ξ (M)

    # 3. phase: only a wire with something left to consume in its band (u > 0) can move;
    #    the others keep ξ and T*, and their memory is complete (±1)
    xi_new = np.array(xi, dtype=np.float64, order="C")
    moving = np.flatnonzero(np.greater(u, 0.0, out=ws.mask))
    if moving.size:
        # gather the wires that can move, unless most can: then step all (gathers cost more)
        at = moving if moving.size < GATHER_BELOW * u.size else slice(None)
        eps = strain if np.ndim(strain) == 0 else np.broadcast_to(strain, T.shape)
        _transform(c, at, T.shape, ws.phase, *(a.reshape(-1) if np.ndim(a) else a for a in (
            x_A, u, p, eps, sigma, xi_new, T_new, p_new)))
    tension = np.maximum(sigma, 0.0)
    tension *= c.area
    if not shape:
        T_new, xi_new, p_new, tension = (a.reshape(()) for a in (T_new, xi_new, p_new, tension))
    for a in (T_new, xi_new, p_new):
        a.flags.writeable = False
    return SMAState(T_new, xi_new, p_new), tension


def _transform(c, at, shape, ws, x_A, u, p, strain, sigma, xi, T, p_new):
    """The linearly implicit phase step (module docstring) of the wires ``at`` (flat indices
    of the flattened arrays): ``xi``, ``T`` (holding T*), ``p_new`` (holding the band sign)
    and ``sigma`` (holding σ*) are updated there.

    With r = u / (1 − w_prev), u_new = r (1 − w(z_new)) and z_new = z* + (dz/du) Δu are
    solved to first order in Δu. Every temporary lives in the scratch ``ws`` (first k
    entries): freshly allocated ones would page-fault on every step when many wires move.
    """
    every = isinstance(at, slice)
    k = xi.size if every else at.size

    def take(a, name, copy=False):
        """The wires' values of ``a``: gathered into scratch, or, stepping every wire, ``a``
        itself (scratch, or an output read before it is written), unless ``copy``."""
        if every and not copy:
            return a
        out = getattr(ws, name)[:k]
        if every:
            np.copyto(out, a)
        else:
            a.take(at, out=out, mode="clip")
        return out

    xi_0, T_star, sgn, u, s = (take(a, name) for a, name in (
        (xi, "xi"), (T, "T"), (p_new, "sgn"), (u, "u"), (sigma, "sigma")))
    gA, gM, m_s = _band_at(c.band, shape, take)
    z_A = take(x_A, "z_A")
    z_A *= gA                                       # (x − A_s⁰)/(A_f⁰ − A_s⁰)
    z = np.maximum(s, 0.0, out=ws.z[:k])            # σ⁺
    z *= c.inv_CM
    z -= T_star
    z += m_s
    z *= gM                                         # (M_s⁰ − y)/(M_s⁰ − M_f⁰), y = T − σ⁺/C_M
    np.maximum(z, z_A, out=z)                       # the bands cannot overlap (C_A ≤ C_M)
    w = _progress(z, ws.w[:k], ws.t2[:k])           # progress along the band, ½(1 − cos π z)
    w_prev = take(p, "w_prev", copy=True)           # p is the caller's state
    w_prev *= sgn
    np.maximum(w_prev, 0.0, out=w_prev)             # progress where the branch was anchored
    dsig = np.multiply(xi_0, -c.two_dE_eps_r, out=ws.dsig[:k])
    dsig += c.dsig_0                                # dσ/dξ at fixed strain, latent heating
    tmp = ws.tmp[:k]                                # included: dE ε − 2 dE ε_r ξ + dsig_0
    if np.ndim(strain):
        dsig += np.multiply(take(strain, "tmp"), c.dE, out=tmp)
    else:
        dsig += strain * c.dE
    # dw/du = π g ½ sin(π z) (ΔH/c − (∂σ⁺/∂ξ)/C), g and C those of the wire's band
    in_A = np.greater(sgn, 0.0, out=ws.in_A[:k])
    slope = np.minimum(dsig, 0.0, out=ws.slope[:k])
    slope *= np.greater(s, 0.0, out=ws.taut[:k])    # ∂σ⁺/∂ξ ≤ 0 (0 for a slack wire)
    slope *= -np.pi * c.inv_CA if c.inv_CA == c.inv_CM else _per_band(
        -np.pi * c.inv_CA, -np.pi * c.inv_CM, in_A, ws.tmp[:k])
    slope += np.pi * c.L_c
    slope *= gA if c.same_width else _per_band(gA, gM, in_A, ws.tmp[:k])
    q = np.subtract(1.0, w, out=ws.q[:k])
    q *= w
    np.sqrt(q, out=q)                               # ½ sin(π z)
    q *= slope                                      # dw/du ≥ 0: latent heat and stress oppose
    du = np.subtract(w_prev, w, out=ws.du[:k])
    du *= u
    np.minimum(du, 0.0, out=du)                     # u (w_prev − w): only consume, never restore
    den = np.multiply(u, q, out=slope)
    den += 1.0
    den -= w_prev
    np.maximum(den, 1e-300, out=den)                # (1 − w_prev) + u dw/du
    du /= den                                       # Δu ∈ [−u, 0]
    xi_new = np.multiply(sgn, du, out=w_prev)
    xi_new += xi_0
    np.maximum(xi_new, 0.0, out=xi_new)
    np.minimum(xi_new, 1.0, out=xi_new)
    dxi = np.subtract(xi_new, xi_0, out=ws.dxi[:k])
    xi[at] = xi_new
    T_star += np.multiply(dxi, c.L_c, out=tmp)
    T[at] = T_star                                  # latent heat, applied exactly
    memory = np.multiply(q, du, out=q)
    memory += w
    np.maximum(memory, 0.0, out=memory)
    if every:                                       # wires with nothing left (u = 0): complete
        np.copyto(memory, 1.0, where=np.less_equal(u, 0.0, out=ws.taut[:k]))
    memory *= sgn
    p_new[at] = memory                              # memory: signed progress at the new point
    dsig -= np.multiply(dxi, c.dE_eps_r, out=tmp)
    dsig *= dxi
    s += dsig
    sigma[at] = s                                   # eq C at (ξ_new, T_new): σ is quadratic in ξ


def _band_at(band, shape, take):
    """(g_A, g_M, M_s⁰) at the wires being stepped; ``band`` stacks them, each a scalar or
    per unit (broadcastable to ``shape``)."""
    if band.ndim == 1:
        return band
    return [take(np.broadcast_to(row, shape).reshape(-1), name) for row, name in zip(band, ("gA", "gM", "m_s"))]


def _per_band(in_A_value, otherwise, in_A, out):
    """``in_A_value`` where ``in_A``, else ``otherwise`` (scalars or arrays), into ``out``."""
    np.copyto(out, otherwise)
    np.copyto(out, in_A_value, where=in_A)
    return out


def _check_broadcast(shape, current_A, strain):
    try:
        ok = np.broadcast_shapes(shape, np.shape(current_A), np.shape(strain)) == shape
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"sma.step: current_A {np.shape(current_A)} and strain {np.shape(strain)} must "
                         f"broadcast to the state shape {shape}; build the state with that shape")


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
