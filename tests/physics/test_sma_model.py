"""Physics checks of the SMA unit model (smamuscle.physics.sma, .wire; docs/physics.md §2-4).

Analytic checks use a slack wire (zero stress) or a wire held at a fixed stress; the
datasheet reality checks use the datasheet's own condition (a 1.40 N dead load) and the
isometric rig the plant uses (wire at its pre-strain, rigid load cell).
"""
import dataclasses

import numpy as np
import pytest

from smamuscle.physics import datasheet, sma
from smamuscle.physics.wire import FLEXINOL_100_LT, PER_UNIT_FIELDS, Variability, WireParams

pytestmark = pytest.mark.physics

P = WireParams()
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
    tr = run(P, current, np.full(n, P.pre_strain))
    states = tr["states"]
    joule = sum(sma.joule_power_W(P, s, i) * DT for s, i in zip(states[:-1], current))
    exact = np.array([sma.step_energy_J(P, s, i, DT) for s, i in zip(states[:-1], current)])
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


# --- phase kinetics -----------------------------------------------------------------------

def test_zero_stress_bands_and_major_loop():
    """Slack wire, heated at the rated current then cooled: ξ follows the Liang–Rogers cosines."""
    n, n_on = 9000, 2500
    current = np.where(np.arange(n) < n_on, P.rated_current_A, 0.0)
    tr = run(P, current, np.full(n, SLACK))
    T, xi = tr["T"][:, 0], tr["xi"][:, 0]
    assert np.all(tr["F"] == 0.0)
    heat, cool = slice(0, n_on), slice(n_on, n)
    started = T[heat][xi[heat] < 1.0].min()
    finished = T[heat][xi[heat] < 1e-12].min()
    assert A_S0 <= started < A_S0 + 0.1 and A_F0 - 0.5 < finished < A_F0 + 0.05
    np.testing.assert_allclose(xi[heat], major_heating(T[heat]), atol=2e-3)
    assert np.all(xi[cool][T[cool] > M_S0] < 1e-12)
    assert np.all(xi[cool][T[cool] < M_F0] == 1.0)
    np.testing.assert_allclose(xi[cool], major_cooling(T[cool]), atol=2e-3)


@pytest.mark.parametrize("stress_MPa", [60.0, 172.0])
def test_stress_shifts_transformation_temperatures_by_sigma_over_C(stress_MPa):
    """Wire held at a constant stress σ: both bands move up by σ/C (Clausius–Clapeyron)."""
    sigma, n, n_on = stress_MPa * 1e6, 7000, 2500
    current = np.where(np.arange(n) < n_on, P.rated_current_A, 0.0)
    hold = lambda s: sma.strain_for_stress(P, sigma, s.temperature_K, s.martensite_fraction)   # noqa: E731
    tr = run(P, current, hold)
    T, xi = tr["T"][:, 0], tr["xi"][:, 0]
    assert np.allclose(tr["F"][:, 0], sigma * P.area_m2, rtol=1e-2)      # held to 1 %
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
    assert np.all(xi <= major_heating(T) + 1e-4), "above the major heating branch"
    assert np.all(xi >= major_cooling(T) - 1e-4), "below the major cooling branch"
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


def test_band_shape_polynomial_is_the_cosine():
    z = np.concatenate([np.linspace(-0.5, 1.5, 200001), [0.0, 1.0]])
    w = sma._progress(z.copy(), np.empty_like(z), np.empty_like(z))
    exact = 0.5 * (1 - np.cos(np.pi * np.clip(z, 0, 1)))
    assert np.abs(w - exact).max() < 1e-11
    assert w.min() == 0.0 and w.max() == 1.0 and np.all(np.diff(w[:-2]) >= 0)


# --- datasheet reality checks ------------------------------------------------------------

def test_datasheet_contraction_and_off_time_under_rated_load():
    """Wire hanging from the datasheet's 143 g (1.40 N = 178 MPa, ≈ its 172 MPa) load, fully
    detwinned (ε_r = ε_L), heated at the rated 200 mA until fully contracted, then cooled."""
    contraction, relaxation, stroke = datasheet.dead_load_times(P)
    assert stroke > 0.035, f"stroke {stroke:.3%}: the wire must lift its rated load through ~ε_L"
    assert 0.5 <= contraction <= 1.5, \
        f"90 % contraction at 200 mA under 1.40 N took {contraction:.2f} s (datasheet ~1 s)"
    assert 0.5 <= relaxation <= 2.0, \
        f"90 % relaxation after the current stops took {relaxation:.2f} s (datasheet off time 1.1 s)"


def test_isometric_pull_force_is_of_the_datasheet_order():
    force, n_on, cold = datasheet.isometric_cycle(P)
    hot = force[n_on - 1]
    assert 0.0 < cold < 0.15 * hot, f"cold preload {cold:.3f} N should be small against {hot:.2f} N"
    assert 0.5 * FLEXINOL_100_LT.pull_force_N <= hot <= 2.0 * FLEXINOL_100_LT.pull_force_N, \
        f"isometric pull {hot:.2f} N vs the datasheet's 1.40 N"
    assert hot / P.area_m2 < 300e6, "recovery stress must stay well below the ~600 MPa maximum"
    settled, *_ = datasheet.isometric_cycle(P, heat_s=6.0, total_s=6.0)
    assert settled[-1] < 2.0 * FLEXINOL_100_LT.pull_force_N, f"held on, the force reaches {settled[-1]:.2f} N"


def test_isometric_rise_and_fall_times():
    """The rig the plant simulates. Rise is datasheet-like; relaxation is slower than the
    datasheet off time because the stress collapses as martensite forms, which lowers M_s
    and M_f by up to Δσ/C_M ≈ 18 K, towards ambient (a physical effect, not a fit)."""
    _, rise, fall = datasheet.isometric_times(P)
    assert 0.5 <= rise <= 1.5, f"isometric 90 % force rise {rise:.2f} s (datasheet contraction ~1 s)"
    assert 1.0 <= fall <= 4.0, f"isometric 90 % force drop {fall:.2f} s after a 1.5 s activation"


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


@pytest.mark.parametrize("widths_differ", [False, True])
def test_phase_step_gives_the_same_bits_gathering_the_moving_wires_or_stepping_all(monkeypatch, widths_differ):
    """Only wires with something left to transform are stepped through the phase block:
    gathered when few, all at once when most; the two give identical states, and a wire's
    result does not depend on how many others move."""
    rng = np.random.default_rng(11)
    shape = (4, 30)
    params = P.with_variability(rng, shape, Variability(diameter_cv=0.03, length_cv=0.005, temperature_sd_K=3.0))
    if widths_differ:   # per-band g and C chosen per wire
        params = params.replace(martensite_finish_K=params.martensite_finish_K - 2.0,
                                clausius_martensite_Pa_K=12e6)
    on = rng.random((6,) + shape) < 0.5
    current = np.repeat(on, 40, axis=0) * P.rated_current_A * rng.uniform(0.5, 1.2, shape)
    strain = np.broadcast_to(P.pre_strain + 1e-3 * rng.standard_normal(shape), current.shape)
    trajectories = []
    for gather_below in (0.0, 2.0):                  # always all / always gathered
        monkeypatch.setattr(sma, "GATHER_BELOW", gather_below)
        out = run(params, current, strain, dt_s=0.005, shape=shape)
        trajectories.append([getattr(s, f) for s in out["states"] for f in
                             ("temperature_K", "martensite_fraction", "band_progress")] + [out["F"]])
    moved = np.array([s.martensite_fraction for s in out["states"]])
    assert 0.0 < np.mean(np.diff(moved, axis=0) != 0) < 0.5   # some wires move, not all
    assert all(np.array_equal(a, b) for a, b in zip(*trajectories))


def test_step_takes_any_layout_and_dtype_and_per_unit_params_of_one_run():
    """The outputs are C-ordered float64 whatever the state's layout or dtype, and wire
    parameters of shape (n_units,) broadcast against an (n_runs, n_units) state."""
    shape = (7, 9)
    params = P.with_variability(np.random.default_rng(2), (9,), Variability(length_cv=0.005, temperature_sd_K=3.0))
    current = np.where(np.arange(9) % 2, P.rated_current_A, 0.0)

    def heat(state, convert, steps=400):
        for _ in range(steps):
            state, tension = sma.step(params, sma.SMAState(*map(convert, (
                state.temperature_K, state.martensite_fraction, state.band_progress))), current, P.pre_strain, DT)
        return state, tension

    ref = heat(sma.initial_state(params, shape), np.asarray)
    assert 0 < ref[0].martensite_fraction.min() < 1 or np.ptp(ref[0].martensite_fraction) > 0.5
    for convert in (np.asfortranarray, lambda a: a[:, ::-1].copy()[:, ::-1]):
        got = heat(sma.initial_state(params, shape), convert)
        for a, b in zip((*ref[0].__dict__.values(), ref[1]), (*got[0].__dict__.values(), got[1])):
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
    (dict(recoverable_strain=0.1), "lower recoverable_strain"),
    (dict(clausius_austenite_Pa_K=14e6), "cannot overlap"),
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
    before = [a.copy() for a in (state.temperature_K, state.martensite_fraction, state.band_progress)]
    new, tension = sma.step(P, state, P.rated_current_A, P.pre_strain, DT)
    assert all(np.array_equal(x, y) for x, y in zip(before, (state.temperature_K, state.martensite_fraction,
                                                            state.band_progress)))
    assert new.temperature_K.shape == tension.shape == (2, 3) and not new.temperature_K.flags.writeable
    with pytest.raises(ValueError, match="broadcast to the state shape"):
        sma.step(P, state, np.zeros((4, 3)), P.pre_strain, DT)


def test_the_datasheet_table_is_the_checks_above():
    rows = {row.id: row for row in datasheet.checks()}
    assert list(rows)[:5] == ["resistance_ohm_per_m", "contraction_time_s", "relaxation_time_s", "pull_force_N",
                              "stroke_percent"]
    contraction, relaxation, stroke = datasheet.dead_load_times(P)
    assert (rows["contraction_time_s"].model, rows["relaxation_time_s"].model) == (contraction, relaxation)
    assert rows["stroke_percent"].model == 100 * stroke and rows["pull_force_N"].datasheet == 1.40
    assert all(row.conditions for row in rows.values())
