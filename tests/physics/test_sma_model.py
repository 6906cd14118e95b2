"""Physics checks of the SMA unit model (smamuscle.physics.sma, .wire; docs/physics.md §2-4).

Analytic checks use a slack wire (zero stress) or a wire held at a fixed stress, on the
default wire reduced to one transformation class and a constant h (``P``), where the
bands are single cosines and the thermal step is an exact exponential; the class
kinetics and h(T) have their own checks (test_kinetics.py, test_convection.py). The
datasheet reality checks use the default wire (``WIRE``) under the datasheet's own
condition (a 1.40 N dead load) and the isometric rig the plant uses (wire at its
pre-strain, rigid load cell).
"""
import dataclasses
import functools

import numpy as np
import pytest

from smamuscle.physics import datasheet, sma
from smamuscle.physics.wire import FLEXINOL_100_LT, PER_UNIT_FIELDS, Variability, WireParams

pytestmark = pytest.mark.physics

WIRE = WireParams()
#: the default wire with one class and h = 145 W/(m²·K) (Churchill–Chu at about 60 K above ambient)
P = WIRE.replace(convection_W_m2K=145.0, transition_spread_low_K=0.0, transition_spread_high_K=0.0,
                 width_spread_K=0.0)
DT = 1e-3
SLACK = -0.01                       # strain of a slack wire: zero stress, zero tension
A_S0, A_F0, M_S0, M_F0 = P.zero_stress_temperatures_K()


def run(params, current_A, strain, dt_s=DT, state=None, shape=(1,)):
    """Step through per-step currents/strains (callables of the state or arrays); trajectory."""
    state = sma.initial_state(params, shape) if state is None else state
    out = {"T": [], "xi": [], "F": [], "states": [state]}
    for k in range(len(current_A)):
        eps = strain(state) if callable(strain) else strain[k]
        state, tension = sma.step(params, state, current_A[k], eps, dt_s)
        out["T"].append(state.temperature_K)
        out["xi"].append(state.martensite_fraction)
        out["F"].append(tension)
        out["states"].append(state)
    return {k: (np.array(v) if k != "states" else v) for k, v in out.items()}


def major_heating(x):
    return 0.5 * (1 + np.cos(np.pi * np.clip((x - A_S0) / (A_F0 - A_S0), 0, 1)))


def major_cooling(y):
    return 1 - 0.5 * (1 + np.cos(np.pi * np.clip((M_S0 - y) / (M_S0 - M_F0), 0, 1)))


# --- thermal ------------------------------------------------------------------------------

def test_resistance_matches_datasheet():
    ohm_per_m = datasheet.resistance_ohm_per_m(P)
    assert abs(ohm_per_m / FLEXINOL_100_LT.resistance_ohm_per_m - 1) < 0.02, \
        f"{ohm_per_m:.1f} Ω/m vs the datasheet's 126 Ω/m"


def test_constant_current_follows_analytic_exponential_and_joule_convection_balance():
    params = P.replace(latent_heat_J_kg=0.0, resistivity_martensite_ohm_m=P.resistivity_austenite_ohm_m)
    n, current = 8000, P.rated_current_A                    # 8 s ≈ 8 τ, through the transformation
    tr = run(params, np.full(n, current), np.full(n, P.pre_strain))
    t = DT * np.arange(1, n + 1)
    exact = sma.constant_current_temperature_K(params, current, t)
    np.testing.assert_allclose(tr["T"][:, 0], exact, rtol=0, atol=1e-9)
    assert tr["xi"][-1, 0] < 1e-12                        # it did transform on the way

    settled = run(params, np.full(20, current), np.full(20, P.pre_strain), dt_s=3.0)   # 60 s ≫ τ
    T_ss = sma.steady_state_temperature_K(params, current)
    assert abs(settled["T"][-1, 0] - T_ss) < 1e-9
    by_hand = P.ambient_temperature_K + current ** 2 * (P.resistivity_austenite_ohm_m / P.area_m2) / (
        P.convection_W_m2K * np.pi * P.diameter_m)
    assert abs(T_ss - by_hand) < 1e-9
    last = settled["states"][-1]
    assert abs(sma.joule_power_W(params, last, current) / sma.convective_power_W(params, last) - 1) < 1e-12


def test_energy_balance_over_a_heating_cooling_cycle():
    """Joule in = Δ(sensible + latent) + convected out, through the full hysteresis loop."""
    n_on, n = 1500, 8000
    current = np.where(np.arange(n) < n_on, P.rated_current_A, 0.0)
    tr = run(P, current, np.full(n, SLACK))                 # slack: no stress, so no work
    states = tr["states"]
    joule = sum(sma.joule_power_W(P, s, i) * DT for s, i in zip(states[:-1], current))
    exact = np.array([sma.step_energy_J(P, s, i, DT, after) for s, i, after in zip(states[:-1], current, states[1:])])
    stored = sma.stored_energy_J(P, states[-1]) - sma.stored_energy_J(P, states[0])
    latent = P.density_kg_m3 * P.area_m2 * P.length_m * P.latent_heat_J_kg
    assert tr["xi"].min() < 1e-12 and tr["xi"][-1, 0] == 1.0  # full M→A→M cycle
    # the scheme conserves energy exactly (per-step bookkeeping)...
    assert abs(exact[:, 0].sum() - joule[0]) < 1e-12 * joule[0]
    np.testing.assert_allclose(joule - exact[:, 1].sum(), stored, rtol=0, atol=1e-10 * joule[0])
    # ...and an independent trapezoid quadrature of h π d L (T − T_amb) agrees to O(dt²)
    conv = np.array([sma.convective_power_W(P, s)[0] for s in states])
    trapezoid = DT * (conv.sum() - 0.5 * (conv[0] + conv[-1]))
    rel = abs(joule[0] - trapezoid - stored[0]) / joule[0]
    assert rel < 1e-8, f"energy balance off by {rel:.2e} of the Joule input {joule[0] * 1e3:.2f} mJ"
    assert 0.1 * joule[0] < latent < joule[0]             # latent heat matters in this cycle


def test_energy_balance_closes_with_natural_convection_and_per_unit_wires():
    """h(T) (Churchill–Chu) and per-unit wires, slack (no stress, so no work) through a
    full M→A→M cycle at 4 ms: Joule in = Δ(sensible + latent) + convected out, where the
    convected heat books the share 1 − φ(q) of each step's heat of transformation that the
    air took while it was released (S4); without the step's next state it is short by that."""
    params = WIRE.with_variability(np.random.default_rng(5), (3,), Variability(diameter_cv=0.03, temperature_sd_K=2.0))
    dt, n_on, n = 4e-3, 400, 2000
    current = np.where(np.arange(n) < n_on, params.rated_current_A, 0.0)
    tr = run(params, current, np.full((n, 3), SLACK), dt_s=dt, shape=(3,))
    states = tr["states"]
    assert tr["xi"].min() < 1e-12 and np.all(tr["xi"][-1] == 1.0) and np.all(tr["F"] == 0.0)
    booked = np.array([sma.step_energy_J(params, s, i, dt, after) for s, i, after in zip(states[:-1], current,
                                                                                        states[1:])])
    unbooked = np.array([sma.step_energy_J(params, s, i, dt) for s, i in zip(states[:-1], current)])
    joule = booked[:, 0].sum(axis=0)
    stored = sma.stored_energy_J(params, states[-1]) - sma.stored_energy_J(params, states[0])
    np.testing.assert_allclose(joule - booked[:, 1].sum(axis=0), stored, rtol=0, atol=1e-12 * joule.max())
    missed = np.abs(joule - unbooked[:, 1].sum(axis=0) - stored)
    assert np.all(missed > 1e-5 * joule), missed / joule      # the air's share of the heat, 4e-5 of the Joule heat


def test_the_heat_of_transformation_pays_for_the_work_under_a_dead_load():
    """The default wire under 172 MPa (1.35 N), heated 2.5 s at 0.2 A (4 ms steps): the
    Joule heat that neither the air took nor the wire stored as sensible and latent heat is
    the work the recovered strain did, σ ε_L V Δη = 5.40 mJ, to the step's first-order error
    (4.0 % at 4 ms, 2.0 % at 2 ms, measured: the step's work uses the stress at fixed strain,
    which the dead load then restores); cooled back to 7 s, the load's work on the forming
    martensite returns it (a net 0.34 mJ of the 5.4)."""
    sigma, dt, n_on, n = 172e6, 4e-3, 625, 1750
    state = sma.initial_state(WIRE, (1,), sma.oriented_share(WIRE, sigma))
    states, currents = [state], np.where(np.arange(n) < n_on, WIRE.rated_current_A, 0.0)
    for current in currents:
        state, _ = datasheet.step_at_stress(WIRE, state, current, sigma, dt)
        states.append(state)
    energy = np.array([sma.step_energy_J(WIRE, s, i, dt, after)
                       for s, i, after in zip(states[:-1], currents, states[1:])])[:, :, 0]
    volume = WIRE.area_m2 * WIRE.length_m

    def unpaid(k):
        joule, convected = energy[:k].sum(axis=0)
        return joule - convected - (sma.stored_energy_J(WIRE, states[k]) - sma.stored_energy_J(WIRE, states[0]))[0]

    work = sigma * WIRE.max_recoverable_strain * volume * (states[0].detwinned_fraction[0]
                                                          - states[n_on].detwinned_fraction[0])
    assert states[n_on].martensite_fraction[0] == 0.0 and work == pytest.approx(5.40e-3, rel=0.01)
    assert unpaid(n_on) == pytest.approx(work, rel=0.05)
    assert states[n].martensite_fraction[0] == 1.0 and abs(unpaid(n)) < 0.1 * work


# --- phase kinetics -----------------------------------------------------------------------

def test_zero_stress_bands_and_major_loop():
    """Slack wire, heated at the rated current then cooled: ξ follows the Liang–Rogers cosines."""
    n, n_on = 9000, 2500
    current = np.where(np.arange(n) < n_on, P.rated_current_A, 0.0)
    tr = run(P, current, np.full(n, SLACK))
    T, xi = tr["T"][:, 0], tr["xi"][:, 0]
    assert np.all(tr["F"] == 0.0)
    heat, cool = slice(0, n_on), slice(n_on, n)
    # each end of the band is crossed within the step that reaches it (ξ < 1e-12 lies
    # within 1e-5 K of A_f⁰ on the cosine), so the wire's temperature there overshoots
    # the band's end by at most that step's rise
    T_heat = T[heat]
    begin, end = np.flatnonzero(xi[heat] < 1.0)[0], np.flatnonzero(xi[heat] < 1e-12)[0]
    assert A_S0 <= T_heat[begin] <= A_S0 + (T_heat[begin] - T_heat[begin - 1])
    assert A_F0 - 1e-5 < T_heat[end] <= A_F0 + (T_heat[end] - T_heat[end - 1])
    np.testing.assert_allclose(xi[heat], major_heating(T[heat]), atol=2e-3)
    assert np.all(xi[cool][T[cool] > M_S0] < 1e-12)
    assert np.all(xi[cool][T[cool] < M_F0] == 1.0)
    np.testing.assert_allclose(xi[cool], major_cooling(T[cool]), atol=2e-3)


@pytest.mark.parametrize("stress_MPa", [60.0, 172.0])
def test_stress_shifts_transformation_temperatures_by_sigma_over_C(stress_MPa):
    """Wire held at a constant stress σ: both bands move up by σ/C (Clausius–Clapeyron)."""
    sigma, n, n_on = stress_MPa * 1e6, 7000, 2500
    current = np.where(np.arange(n) < n_on, P.rated_current_A, 0.0)
    state, path = sma.initial_state(P, (1,), sma.oriented_share(P, sigma)), []
    for k in range(n):
        state, eps = datasheet.step_at_stress(P, state, current[k], sigma, DT)
        tension = sma.tension_N(P, eps, state.temperature_K, state.martensite_fraction, state.detwinned_fraction)
        path.append((state.temperature_K[0], state.martensite_fraction[0], tension[0]))
    T, xi, F = np.array(path).T
    assert np.allclose(F, sigma * P.area_m2, rtol=0.05)      # held to 5 % (fixed point in the step)
    assert xi[n_on - 1] < 1e-12 and xi[-1] == 1.0
    half_heat = T[:n_on][np.argmax(xi[:n_on] <= 0.5)]
    half_cool = T[n_on:][np.argmax(xi[n_on:] >= 0.5)]
    shift_A, shift_M = half_heat - (A_S0 + A_F0) / 2, half_cool - (M_S0 + M_F0) / 2
    assert abs(shift_A - sigma / P.clausius_austenite_Pa_K) < 0.15, f"A band moved {shift_A:.2f} K"
    assert abs(shift_M - sigma / P.clausius_martensite_Pa_K) < 0.15, f"M band moved {shift_M:.2f} K"
    if stress_MPa == 172.0:     # the datasheet temperatures hold at the datasheet stress
        assert abs(half_heat - (P.austenite_start_K + P.austenite_finish_K) / 2) < 0.15


def test_partial_reversal_stays_inside_major_loop():
    """Heat into the A band, cool, re-heat from inside the M band, cool: minor loops."""
    params, state, path = P, sma.initial_state(P, (1,)), []
    for current, stop in [(1.0, lambda s: s.martensite_fraction < 0.5), (0.0, lambda s: s.martensite_fraction > 0.8),
                          (1.0, lambda s: s.martensite_fraction < 0.6),
                          (0.0, lambda s: s.temperature_K < P.ambient_temperature_K + 1.0)]:
        for _ in range(20000):
            state, _ = sma.step(params, state, current * P.rated_current_A, SLACK, DT)
            path.append((state.temperature_K[0], state.martensite_fraction[0]))
            if stop(state)[0]:
                break
        else:
            pytest.fail("a stage did not finish")
    T, xi = np.array(path).T
    assert np.all((xi >= 0.0) & (xi <= 1.0))
    assert np.all(xi <= major_heating(T) + 2e-3), "above the major heating branch"
    assert np.all(xi >= major_cooling(T) - 2e-3), "below the major cooling branch"
    # the first reversal, in the A band, held ξ until the M band was reached
    first_cool = np.flatnonzero(np.diff(T) < 0)[0]
    reached_M = first_cool + np.argmax(T[first_cool:] < M_S0)
    assert np.ptp(xi[first_cool:reached_M]) < 1e-12
    assert xi[-1] == 1.0


def test_constant_temperature_keeps_phase():
    """At a temperature held inside the A band, ξ stops where the branch is and stays."""
    params = P.replace(latent_heat_J_kg=0.0, resistivity_martensite_ohm_m=P.resistivity_austenite_ohm_m)
    T_mid = (A_S0 + A_F0) / 2
    current = np.sqrt((T_mid - P.ambient_temperature_K) / (
        sma.steady_state_temperature_K(params, 1.0) - P.ambient_temperature_K))
    settled = run(params, np.full(60, current), np.full(60, SLACK), dt_s=0.5)["states"][-1]
    held = run(params, np.full(2000, current), np.full(2000, SLACK), state=settled)
    assert abs(settled.temperature_K[0] - T_mid) < 1e-9
    assert abs(settled.martensite_fraction[0] - 0.5) < 1e-6
    assert np.ptp(held["xi"]) == 0.0


def _hold_temperature(state, target_K, dt_s=DT, params=P, strain=SLACK):
    """The current that takes a slack wire to ``target_K`` in one step (latent heat aside)."""
    decay = np.exp(-dt_s / params.thermal_time_constant_s)
    excess = (target_K - state.temperature_K * decay) / (1 - decay) - params.ambient_temperature_K
    unit = sma.steady_state_temperature_K(params, 1.0, state.martensite_fraction) - params.ambient_temperature_K
    return np.sqrt(np.maximum(excess, 0.0) / unit)


def _follow(temperatures_K, state, strain=SLACK, params=P):
    """Drive a wire along a temperature path (one target per step); the states."""
    states = []
    for target in temperatures_K:
        state, _ = sma.step(params, state, _hold_temperature(state, target, params=params, strain=strain),
                            strain if not callable(strain) else strain(state), DT)
        states.append(state)
    return states


def _ramp(start_K, end_K, seconds, settle_s=5.0):
    """A linear temperature path, then ``settle_s`` at its end (free cooling lags a ramp)."""
    return np.concatenate([np.linspace(start_K, end_K, int(seconds / DT) + 1)[1:], np.full(int(settle_s / DT), end_K)])


@pytest.mark.slow
@pytest.mark.parametrize("band", ["A", "M"])
def test_temperature_dither_inside_a_band_traces_closed_minor_loops(band):
    """Half-way through a band, 60 s of a 1 K dither (0.5 Hz) leave ξ where it was: no ratchet."""
    if band == "A":
        middle, approach = (A_S0 + A_F0) / 2, _ramp(P.ambient_temperature_K, (A_S0 + A_F0) / 2, 6.0)
        state = _follow(approach, sma.initial_state(P, (1,)))[-1]
        dither = middle - 0.5 * (1 - np.cos(2 * np.pi * 0.5 * DT * np.arange(1, 60001)))      # reversal down
    else:
        hot = _follow(_ramp(P.ambient_temperature_K, A_F0 + 5, 6.0), sma.initial_state(P, (1,)))[-1]
        middle = (M_S0 + M_F0) / 2
        state = _follow(_ramp(A_F0 + 5, middle, 6.0), hot)[-1]
        dither = middle + 0.5 * (1 - np.cos(2 * np.pi * 0.5 * DT * np.arange(1, 60001)))      # reversal up
    start = state.martensite_fraction[0]
    assert 0.3 < start < 0.7
    xi = np.array([s.martensite_fraction[0] for s in _follow(dither, state)])
    assert np.abs(xi - start).max() < 0.02, f"ξ drifted from {start:.3f} to {xi.min():.3f}..{xi.max():.3f}"


@pytest.mark.slow
@pytest.mark.parametrize("band", ["A", "M"])
def test_stress_dither_inside_a_band_traces_closed_minor_loops(band):
    """A wire at constant temperature inside a band under a 10 MPa stress dither for 60 s."""
    sigma_0 = 100e6
    T = (A_S0 + A_F0) / 2 + sigma_0 / P.clausius_austenite_Pa_K if band == "A" else \
        (M_S0 + M_F0) / 2 + sigma_0 / P.clausius_martensite_Pa_K
    state = sma.initial_state(P, (1,), sma.oriented_share(P, sigma_0))

    def load(sigma):
        return lambda s: sma.strain_for_stress(P, sigma, s.temperature_K, s.martensite_fraction, s.detwinned_fraction)

    if band == "M":                                  # through the A band first, then cool in
        state = _follow(_ramp(P.ambient_temperature_K, T + 40, 6.0), state, load(sigma_0))[-1]
    state = _follow(_ramp(state.temperature_K[0], T, 6.0), state, load(sigma_0))[-1]
    start = state.martensite_fraction[0]
    assert 0.3 < start < 0.7
    sign = 1.0 if band == "A" else -1.0              # move away from the band's progress first
    xi = []
    for k in range(1, 60001):
        sigma = sigma_0 + sign * 5e6 * (1 - np.cos(2 * np.pi * 0.5 * DT * k))
        state = _follow([T], state, load(sigma))[-1]
        xi.append(state.martensite_fraction[0])
    assert np.abs(np.array(xi) - start).max() < 0.02, f"ξ drifted from {start:.3f}"


def test_returning_to_a_temperature_after_a_partial_excursion_returns_to_the_same_xi():
    """Heat to the middle of the A band, cool partly into the M band, heat back: same ξ."""
    middle = (A_S0 + A_F0) / 2
    state = _follow(_ramp(P.ambient_temperature_K, middle, 6.0), sma.initial_state(P, (1,)))[-1]
    before = state.martensite_fraction[0]
    low_K = M_S0 - 0.8 * (M_S0 - M_F0)
    low = _follow(_ramp(middle, low_K, 6.0), state)[-1]
    assert low.martensite_fraction[0] > before + 0.3            # the excursion transformed back
    back = _follow(_ramp(low_K, middle, 6.0), low)[-1]
    assert abs(back.martensite_fraction[0] - before) < 0.01


def test_band_shape_polynomial_is_the_cosine():
    z = np.concatenate([np.linspace(-0.5, 1.5, 200001), [0.0, 1.0]])
    w, half_sin = sma._progress(z)
    exact = 0.5 * (1 - np.cos(np.pi * np.clip(z, 0, 1)))
    assert np.abs(w - exact).max() < 1e-11
    assert np.abs(half_sin - 0.5 * np.sin(np.pi * np.clip(z, 0, 1))).max() < 1e-5
    assert w.min() == 0.0 and w.max() == 1.0 and np.all(np.diff(w[:-2]) >= 0)


# --- orientation, stroke and the thermoelastic term -----------------------------------------

def test_stroke_grows_with_the_bias_from_none_to_the_full_transformation_strain():
    strokes = [stroke for _, stroke in datasheet.stroke_against_bias(P, (0.0, 20.0, 35.0, 50.0, 70.0, 172.0))]
    assert np.all(np.diff(strokes) > 0), strokes
    assert abs(strokes[0]) < 0.1, f"a wire cooled slack is twinned: {strokes[0]:.2f} % stroke"
    full = 100 * P.max_recoverable_strain
    assert full <= strokes[-2] < full + 0.5 and full <= strokes[-1] < full + 0.6   # + the modulus change


def test_a_wire_cooled_slack_shows_no_stroke_until_a_load_orients_it():
    hot = _follow(_ramp(P.ambient_temperature_K, A_F0 + 10, 4.0), sma.initial_state(P, (1,)))[-1]
    cold = _follow(_ramp(A_F0 + 10, P.ambient_temperature_K, 8.0), hot)[-1]
    assert cold.martensite_fraction[0] == 1.0 and cold.detwinned_fraction[0] == 0.0
    stretched, _ = sma.step(P, cold, 0.0, sma.cold_strain_for_stress(P, 100e6), DT)
    assert stretched.detwinned_fraction[0] > 0.99


def test_a_large_stretch_of_twinned_martensite_orients_it_only_as_far_as_the_stress_requires():
    """One step from twinned to 0.5-2 % strain lands on the quasi-static root η = g(σ(η))
    (σ stays in the orientation band instead of overshooting to slack)."""
    strain = np.array([0.005, 0.01, 0.02])
    state, tension = sma.step(P, sma.initial_state(P, (3,)), 0.0, strain, DT)
    np.testing.assert_allclose(state.detwinned_fraction, sma.installed_detwinned_fraction(P, strain), atol=1e-9)
    sigma = tension / P.area_m2
    assert np.all((sigma > P.detwinning_start_Pa) & (sigma < P.detwinning_finish_Pa))


def test_a_partly_oriented_wire_stretched_in_one_step_lands_on_its_orientation_root():
    """From η = 0.206 (cold, at ambient) to 1.2 % strain in one step: η solves
    η = ξ g(σ(η)), found here by bisection on the public stress law (the step used to stop
    short of it after 8 Newton steps, at 0.2706 against 0.2667)."""
    T = np.array([P.ambient_temperature_K])
    start = sma.SMAState(T, np.ones(1), np.array([0.206]))
    new, _ = sma.step(P, start, 0.0, 0.012, DT)
    low, high = 0.206, 1.0
    for _ in range(200):
        mid = 0.5 * (low + high)
        sigma = sma.stress_Pa(P, 0.012, new.temperature_K, 1.0, mid)
        low, high = (mid, high) if mid < sma.oriented_share(P, sigma)[0] else (low, mid)
    assert new.detwinned_fraction[0] == pytest.approx(low, abs=1e-9)


def test_the_driver_takes_scalars_and_arrays():
    hold = P.ambient_temperature_K + 50
    one = sma.driver_current_A(P, P.ambient_temperature_K, 1.0, hold, 0.2, 0.1, DT)
    many = sma.driver_current_A(P, np.full(3, P.ambient_temperature_K), np.ones(3), hold, 0.2, 0.1, DT)
    assert np.ndim(one) == 0 and one == 0.2 and np.all(many == one)
    held = sma.driver_current_A(P, hold, 0.0, hold, 0.2, 0.1, DT)
    loss = P.convection_W_m2K * np.pi * P.diameter_m * (hold - P.ambient_temperature_K)
    assert held ** 2 * P.resistivity_austenite_ohm_m / P.area_m2 == pytest.approx(loss, rel=1e-12)


def test_thermoelastic_term_is_thermal_expansion():
    """Θ = ∂σ/∂T at fixed strain = −E α: a held austenite wire pulls less as it warms."""
    strain, T = 0.004, P.ambient_temperature_K + 70.0
    dsigma = sma.stress_Pa(P, strain, T + 1.0, 0.0, 0.0) - sma.stress_Pa(P, strain, T, 0.0, 0.0)
    assert dsigma == pytest.approx(-P.modulus_austenite_Pa * P.thermal_expansion_austenite_per_K, rel=1e-9)
    assert -0.9e6 < dsigma < -0.7e6


#: eight classes whose spreads grow with stress (trained_detwinned_fraction takes them at zero stress)
GROWN = WIRE.replace(convection_W_m2K=145.0, transition_spread_low_growth_K_Pa=0.03e-6,
                     transition_spread_high_growth_K_Pa=0.01e-6)


@pytest.mark.parametrize("P", [P, GROWN], ids=["one class", "spreads grow with stress"])
def test_trained_orientation_is_what_one_fixed_length_cycle_leaves(P):
    """To 2e-4 (measured: 1.2e-5 for one class, 2.8e-5 with the grown spreads)."""
    eta = sma.trained_detwinned_fraction(P, P.pre_strain)
    state = sma.initial_state(P, (1,), sma.installed_detwinned_fraction(P, P.pre_strain))
    for k in range(12000):
        state, _ = sma.step(P, state, P.rated_current_A if k < 2000 else 0.0, P.pre_strain, DT)
    assert state.martensite_fraction[0] == 1.0
    assert abs(state.detwinned_fraction[0] - eta) < 2e-4


# --- the heater driver ----------------------------------------------------------------------

@pytest.mark.parametrize("hold_C", [70.0, 90.0])
@pytest.mark.parametrize("dt_s", [0.001, 0.02])
def test_driver_holds_its_set_point(hold_C, dt_s):
    hold, state = hold_C + 273.15, sma.initial_state(P, (1,), sma.trained_detwinned_fraction(P, P.pre_strain))
    temperature = []
    for _ in range(int(10.0 / dt_s)):
        current = sma.driver_current_A(P, state.temperature_K, state.martensite_fraction, hold, 0.2, 0.1, dt_s)
        state, _ = sma.step(P, state, current, P.pre_strain, dt_s)
        temperature.append(state.temperature_K[0])
    steady = np.array(temperature[int(5.0 / dt_s):])
    assert np.abs(steady - hold).max() < 0.5, f"held {steady.min() - 273.15:.2f}..{steady.max() - 273.15:.2f} °C"


# --- datasheet reality checks ------------------------------------------------------------

@functools.cache
def default_rows() -> dict:
    """The datasheet rows of the default wire, by id (computed once: about 30 s)."""
    return {row.id: row for row in datasheet.checks(WIRE)}


@pytest.mark.parametrize("row_id, bound", [("resistance_ohm_per_m", 0.10), ("contraction_time_s", 0.30),
                                           ("relaxation_time_s", 0.30), ("pull_force_N", 0.10)])
def test_datasheet_rows_hold_their_floor(row_id, bound):
    """The default wire under the datasheet's conditions: the times within ±30 % (the
    floor; the goal is ±20 %), the pull and the resistance within ±10 %."""
    row = default_rows()[row_id]
    assert abs(row.model / row.datasheet - 1) <= bound, \
        f"{row_id}: model {row.model:.3g} {row.unit} vs datasheet {row.datasheet:g} ({row.conditions})"


def test_isometric_pull_is_strain_limited_and_below_the_recovery_stress_limit():
    force, n_on, cold = datasheet.isometric_cycle(WIRE)
    hot = force[n_on - 1]
    assert 0.0 < cold < 0.15 * hot, f"cold preload {cold:.3f} N should be small against {hot:.2f} N"
    assert hot / P.area_m2 < 300e6, "recovery stress must stay well below the ~600 MPa maximum"
    settled, *_ = datasheet.isometric_cycle(WIRE, heat_s=6.0, total_s=6.0)
    assert settled[-1] < hot, "held on, the hotter wire pulls less (thermal expansion)"


# --- vectorisation and parameters ----------------------------------------------------------

def test_vectorised_step_equals_scalar_computation():
    rng = np.random.default_rng(7)
    shape, n = (3, 50), 150
    params = P.with_variability(rng, shape, Variability(diameter_cv=0.03, length_cv=0.01, temperature_sd_K=3.0))
    on = rng.random((n // 30 + 1,) + shape) < 0.6
    current = np.repeat(on, 30, axis=0)[:n] * P.rated_current_A
    strain = P.pre_strain + 1e-3 * rng.standard_normal(shape)
    strain[0, :5] = SLACK
    batch = run(params, current, np.broadcast_to(strain, (n,) + shape), dt_s=0.01, shape=shape)
    assert np.ptp(batch["xi"]) > 0.9                      # the batch went through transformations
    for i, j in np.ndindex(*shape):
        one = params.replace(**{f: float(np.asarray(getattr(params, f))[i, j])
                                for f in PER_UNIT_FIELDS})
        scalar = run(one, current[:, i, j], np.full(n, strain[i, j]), dt_s=0.01, shape=())
        for key in ("T", "xi", "F"):
            np.testing.assert_allclose(batch[key][:, i, j], scalar[key], rtol=1e-12, atol=1e-15)


def test_step_takes_any_layout_and_dtype_and_per_unit_params_of_one_run():
    """The outputs are C-ordered float64 whatever the state's layout or dtype, and wire
    parameters of shape (n_units,) broadcast against an (n_runs, n_units) state."""
    shape = (7, 9)
    params = P.with_variability(np.random.default_rng(2), (9,), Variability(length_cv=0.005, temperature_sd_K=3.0))
    current = np.where(np.arange(9) % 2, P.rated_current_A, 0.0)

    def heat(state, convert, steps=400):
        for _ in range(steps):
            state, tension = sma.step(params, sma.SMAState(*(None if a is None else convert(a) for a in (
                state.temperature_K, state.martensite_fraction, state.detwinned_fraction,
                state.class_fractions))), current, P.pre_strain, DT)
        return state, tension

    ref = heat(sma.initial_state(params, shape), np.asarray)
    assert 0 < ref[0].martensite_fraction.min() < 1 or np.ptp(ref[0].martensite_fraction) > 0.5
    for convert in (np.asfortranarray, lambda a: a[:, ::-1].copy()[:, ::-1]):
        got = heat(sma.initial_state(params, shape), convert)
        for a, b in zip((*ref[0].__dict__.values(), ref[1]), (*got[0].__dict__.values(), got[1])):
            if a is None and b is None:                   # one transformation class: no class fractions
                continue
            np.testing.assert_array_equal(a, b)
            assert b.dtype == np.float64 and b.flags.c_contiguous
    whole = sma.SMAState(np.full(shape, P.ambient_temperature_K), np.ones(shape, dtype=int), np.zeros(shape))
    assert np.array_equal(heat(whole, lambda a: a, steps=1)[0].temperature_K,
                          heat(sma.initial_state(params, shape), np.asarray, steps=1)[0].temperature_K)
    assert heat(whole, lambda a: a, steps=1)[0].martensite_fraction.dtype == np.float64


def test_with_variability_draws_from_rng_and_zero_spread_is_nominal():
    a = P.with_variability(np.random.default_rng(3), (4, 5), Variability(length_cv=0.005))
    b = P.with_variability(np.random.default_rng(3), (4, 5), Variability(length_cv=0.005))
    assert np.array_equal(a.diameter_m, b.diameter_m) and a.diameter_m.shape == (4, 5)
    assert 0.005 < np.std(np.log(a.diameter_m / P.diameter_m)) < 0.04
    shift = a.austenite_start_K - P.austenite_start_K
    np.testing.assert_allclose(a.martensite_finish_K - P.martensite_finish_K, shift, atol=1e-9)
    zero = P.with_variability(np.random.default_rng(3), (4, 5), Variability.none())
    for f in PER_UNIT_FIELDS:
        assert np.all(np.asarray(getattr(zero, f)) == getattr(P, f)), f


@pytest.mark.parametrize("change, words", [
    (dict(diameter_m=-1e-4), "diameter_m must be > 0"),
    (dict(austenite_start_K=68.0), "kelvin"),
    (dict(max_recoverable_strain=0.1), "lower max_recoverable_strain"),
    (dict(detwinning_finish_Pa=10e6), "must exceed detwinning_start_Pa"),
    (dict(width_spread_K=15.0), "narrowest transformation class's bands overlap"),
    (dict(clausius_austenite_Pa_K=40e6, transformation_stress_Pa=0.0), "bands overlap"),
    (dict(convection_W_m2K=np.array([1.0, 2.0])), "must be a scalar"),
    (dict(diameter_m=np.full(3, 1e-4), length_m=np.full(4, 0.1)), "broadcast"),
])
def test_invalid_params_raise_clear_errors(change, words):
    with pytest.raises(ValueError, match=words):
        P.replace(**change)


def test_params_are_frozen_and_step_is_pure():
    with pytest.raises(dataclasses.FrozenInstanceError):
        P.convection_W_m2K = 1.0
    state = sma.initial_state(P, (2, 3))
    before = [a.copy() for a in (state.temperature_K, state.martensite_fraction, state.detwinned_fraction)]
    new, tension = sma.step(P, state, P.rated_current_A, P.pre_strain, DT)
    assert all(np.array_equal(x, y) for x, y in zip(before, (state.temperature_K, state.martensite_fraction,
                                                            state.detwinned_fraction)))
    assert new.temperature_K.shape == tension.shape == (2, 3) and not new.temperature_K.flags.writeable
    with pytest.raises(ValueError, match="broadcast to the state shape"):
        sma.step(P, state, np.zeros((4, 3)), P.pre_strain, DT)


def test_the_datasheet_table_is_the_checks_above():
    rows = default_rows()
    assert list(rows)[:5] == ["resistance_ohm_per_m", "contraction_time_s", "relaxation_time_s", "pull_force_N",
                              "stroke_percent"]
    contraction, relaxation, stroke = datasheet.dead_load_times(WIRE)
    assert (rows["contraction_time_s"].model, rows["relaxation_time_s"].model) == (contraction, relaxation)
    assert rows["stroke_percent"].model == 100 * stroke and rows["pull_force_N"].datasheet == 1.40
    assert all(row.conditions for row in rows.values())
