"""Natural convection at the wire's temperature (issue 19, point 5; docs/physics.md §2):
h(T) against Churchill & Chu's correlation evaluated by hand, the steady state it gives at
the rated current, and the thermal step against the exact solution of eq T."""
import numpy as np
import pytest

from smamuscle.physics import sma
from smamuscle.physics.wire import WireParams

pytestmark = pytest.mark.physics

P = WireParams()
#: air at 1 atm, Incropera & DeWitt Table A.4: T (K) -> (k W/(m·K), ν m²/s)
AIR = {300.0: (26.3e-3, 15.89e-6), 350.0: (30.0e-3, 20.92e-6), 400.0: (33.8e-3, 26.41e-6)}


def churchill_chu_by_hand(delta_K: float, T_amb: float = P.ambient_temperature_K, d: float = P.diameter_m) -> float:
    """h of a horizontal cylinder, Nu = {0.60 + 0.387 Ra^(1/6)/[1 + (0.559/Pr)^(9/16)]^(8/27)}²,
    with k and ν at the film temperature from straight lines through the table (Pr = 0.70),
    β = 1/T_f."""
    T_f = T_amb + delta_K / 2.0
    grid = sorted(AIR)
    k = np.polyval(np.polyfit(grid, [AIR[t][0] for t in grid], 1), T_f)
    nu = np.polyval(np.polyfit(grid, [AIR[t][1] for t in grid], 1), T_f)
    pr = 0.70
    ra = 9.81 * (1.0 / T_f) * abs(delta_K) * d ** 3 / (nu * nu / pr)
    nu_d = (0.60 + 0.387 * ra ** (1 / 6) / (1 + (0.559 / pr) ** (9 / 16)) ** (8 / 27)) ** 2
    return nu_d * k / d


@pytest.mark.parametrize("delta_K", [1e-3, 20.0, 50.0, 100.0])
def test_h_is_churchill_chu_at_the_wire_temperature(delta_K):
    """Within 1 % of the hand evaluation (the model fits the table with lines, the hand
    evaluation interpolates it piecewise); h rises with ΔT as the plume strengthens."""
    h = float(sma.convection_W_m2K(P, P.ambient_temperature_K + delta_K))
    assert h == pytest.approx(churchill_chu_by_hand(delta_K), rel=0.01)


def test_h_values_of_the_docstring_and_a_colder_wire():
    h = sma.convection_W_m2K(P, P.ambient_temperature_K + np.array([0.0, 20.0, 50.0, 100.0]))
    np.testing.assert_allclose(h, [92.8, 134.0, 145.0, 158.0], rtol=0.005)
    assert np.all(np.diff(h) > 0)
    colder = float(sma.convection_W_m2K(P, P.ambient_temperature_K - 10.0))
    assert colder == pytest.approx(churchill_chu_by_hand(-10.0), rel=0.01)


def test_a_set_h_overrides_the_correlation():
    fixed = P.replace(convection_W_m2K=145.0)
    assert np.all(sma.convection_W_m2K(fixed, np.array([300.0, 400.0])) == 145.0)


def test_steady_state_at_the_rated_current_is_the_churchill_chu_balance():
    """0.2 A in austenite: I² ρ_A/A = h(T) π d (T − T_amb), solved here by bisection on the
    hand evaluation: 122.2 °C (a constant h = 145 gives 131.8 °C)."""
    heating = P.rated_current_A ** 2 * P.resistivity_austenite_ohm_m / P.area_m2
    low, high = 1.0, 300.0
    for _ in range(80):
        mid = 0.5 * (low + high)
        loss = churchill_chu_by_hand(mid) * np.pi * P.diameter_m * mid
        low, high = (mid, high) if loss < heating else (low, mid)
    by_hand = P.ambient_temperature_K + low
    model = float(sma.steady_state_temperature_K(P, P.rated_current_A, 0.0))
    assert model == pytest.approx(by_hand, abs=1.0)
    assert model - 273.15 == pytest.approx(122.2, abs=0.1)
    constant = float(sma.steady_state_temperature_K(P.replace(convection_W_m2K=145.0), P.rated_current_A, 0.0))
    assert constant - model > 8.0                     # the constant h ran about 10 K too hot


@pytest.mark.parametrize("dt_s", [1e-3, 4e-3])
def test_the_thermal_step_follows_the_exact_solution(dt_s):
    """Heating at 0.2 A and free cooling, phase frozen (latent heat 0, equal resistivities,
    slack): the step (h frozen at the start of each step, exponential inside it) stays within
    a first-order error of the DOP853 solution of eq T: about 4 mK at 1 ms, halving with dt."""
    params = P.replace(latent_heat_J_kg=0.0, resistivity_martensite_ohm_m=P.resistivity_austenite_ohm_m)
    n = int(round(6.0 / dt_s))
    t = dt_s * np.arange(1, n + 1)
    state, heated = sma.initial_state(params, (1,)), []
    for _ in range(n):
        state, _ = sma.step(params, state, P.rated_current_A, -0.01, dt_s)
        heated.append(state.temperature_K[0])
    exact = sma.constant_current_temperature_K(params, P.rated_current_A, t)
    error = np.abs(np.array(heated) - exact).max()
    assert error < 5e-3 * dt_s / 1e-3, f"{error * 1e3:.2f} mK at {dt_s * 1e3:g} ms"
    cooled, hot = [], state.temperature_K[0]
    for _ in range(n):
        state, _ = sma.step(params, state, 0.0, -0.01, dt_s)
        cooled.append(state.temperature_K[0])
    exact = sma.constant_current_temperature_K(params, 0.0, t, initial_temperature_K=hot)
    assert np.abs(np.array(cooled) - exact).max() < 5e-3 * dt_s / 1e-3
