"""The transformation classes of eq P (issue 19, point 4; docs/physics.md §2): the default
wire's inner loops are rounded and stay inside its major loop, it keeps return-point
memory and wipes out nested cycles, and dither neither in temperature nor in stress
ratchets it. The furnace step (sma.step_at_temperature) imposes the temperature, so a
path is exact; the last check drives the heated wire through sma.step."""
import numpy as np
import pytest

from smamuscle.physics import sma
from smamuscle.physics.wire import WireParams

pytestmark = pytest.mark.physics

WIRE = WireParams()
ONE_CLASS = WIRE.replace(transition_spread_low_K=0.0, transition_spread_high_K=0.0, width_spread_K=0.0)
COLD, HOT, STEP_K = 293.15, 400.0, 0.05


def follow(params, temperatures_K, state=None, stress_Pa=0.0):
    """The furnace along a temperature path (and a stress, one value or one per point): the
    last state and ξ at every point."""
    state = sma.initial_state(params, (1,)) if state is None else state
    stresses = np.broadcast_to(stress_Pa, np.shape(temperatures_K))
    xi = []
    for T, sigma in zip(temperatures_K, stresses):
        state, _ = sma.step_at_temperature(params, state, np.array([T]), sigma)
        xi.append(state.martensite_fraction[0])
    return state, np.array(xi)


def ramp(start_K, end_K):
    return np.linspace(start_K, end_K, int(round(abs(end_K - start_K) / STEP_K)) + 1)[1:]


def half_way_on_heating(params):
    """The temperature at which heating from cold first brings ξ to 0.5, and the state there."""
    up = ramp(COLD, HOT)
    _, xi = follow(params, up)
    T_half = up[np.argmax(xi <= 0.5)]
    return T_half, follow(params, up[up <= T_half])[0]


def test_an_inner_loop_returns_sooner_and_rounder_than_one_class_and_stays_inside_the_major_loop():
    """Reversed half-way through heating, the one-class wire keeps ξ for the full 26 K to
    its cooling band and then turns at a corner; the classes start back after 23 K (the
    partly reverted classes of narrow hysteresis first) and join the major cooling branch
    gradually. Every point of the inner loop lies between the major branches."""
    returns = {}
    for name, params in (("one", ONE_CLASS), ("classes", WIRE)):
        T_half, state = half_way_on_heating(params)
        down = ramp(T_half, COLD)
        _, xi = follow(params, down, state)
        start = state.martensite_fraction[0]
        returns[name] = T_half - down[np.argmax(xi > start + 0.01)]
        if params is WIRE:
            _, heating = follow(params, down[::-1])                          # the major branches at the same T
            _, cooling = follow(params, down, follow(params, ramp(COLD, HOT))[0])
            assert np.all(xi <= heating[::-1] + 1e-12) and np.all(xi >= cooling - 1e-12)
            rising = np.diff(xi[xi > start + 1e-9])
            assert rising.size and np.all(rising >= 0.0)
            # rounded: no single step carries more than a few times the average slope of the return
            assert rising.max() < 6 * (xi[-1] - start) / rising.size
    assert returns["one"] == pytest.approx(26.0, abs=0.3)
    assert returns["classes"] < returns["one"] - 2.0


def test_return_point_memory_and_wiping_out_of_nested_cycles():
    """cold → T1 (half-way on heating) → T2 (into the M band) → T3 (back up, below T1) → T2
    → T1 → T4 > T1: each return to a reversal point finds the state it left there, and
    past T1 the wire is where heating straight from cold to T4 puts it, class by class."""
    T1, at_T1 = half_way_on_heating(WIRE)
    a_s, a_f, m_s, m_f = WIRE.zero_stress_temperatures_K()
    T2, T3, T4 = m_s - 0.8 * (m_s - m_f), T1 - 5.0, T1 + 3.0
    at_T2, _ = follow(WIRE, ramp(T1, T2), at_T1)
    assert at_T2.martensite_fraction[0] > at_T1.martensite_fraction[0] + 0.2
    inner, _ = follow(WIRE, ramp(T2, T3), at_T2)
    back_T2, _ = follow(WIRE, ramp(T3, T2), inner)
    np.testing.assert_allclose(back_T2.class_fractions, at_T2.class_fractions, atol=1e-12)
    back_T1, _ = follow(WIRE, ramp(T2, T1), back_T2)
    np.testing.assert_allclose(back_T1.class_fractions, at_T1.class_fractions, atol=1e-12)
    past, _ = follow(WIRE, ramp(T1, T4), back_T1)
    direct, _ = follow(WIRE, ramp(COLD, T4))
    np.testing.assert_allclose(past.class_fractions, direct.class_fractions, atol=1e-12)


@pytest.mark.parametrize("band", ["A", "M"])
def test_temperature_dither_does_not_ratchet(band):
    """100 cycles of a 1 K dither half-way through a band: after the first cycle every cycle
    ends in the same state (a closed minor loop), within 0.02 of where it began."""
    if band == "A":
        T_mid, state = half_way_on_heating(WIRE)
        cycle = np.r_[ramp(T_mid, T_mid - 1.0), ramp(T_mid - 1.0, T_mid)]
    else:
        hot, _ = follow(WIRE, ramp(COLD, HOT))
        down = ramp(HOT, COLD)
        _, xi = follow(WIRE, down, hot)
        T_mid = down[np.argmax(xi >= 0.5)]
        state, _ = follow(WIRE, down[down >= T_mid], hot)
        cycle = np.r_[ramp(T_mid, T_mid + 1.0), ramp(T_mid + 1.0, T_mid)]
    start, ends = state.martensite_fraction[0], []
    for _ in range(100):
        state, xi = follow(WIRE, cycle, state)
        ends.append(state.martensite_fraction[0])
        assert np.abs(xi - start).max() < 0.02
    assert np.ptp(ends) < 1e-12


def test_stress_dither_does_not_ratchet():
    """At a constant temperature half-way through the stress-shifted A band, 100 cycles of a
    10 MPa stress dither (down first, then back) end every cycle in the same state."""
    sigma = 100e6
    up = ramp(COLD, HOT)
    _, xi = follow(WIRE, up, stress_Pa=sigma)
    T_mid = up[np.argmax(xi <= 0.5)]
    state, _ = follow(WIRE, up[up <= T_mid], stress_Pa=sigma)
    start, ends = state.martensite_fraction[0], []
    stresses = sigma + 5e6 * (1 - np.cos(2 * np.pi * np.arange(1, 41) / 40))
    for _ in range(100):
        state, xi = follow(WIRE, np.full(stresses.size, T_mid), state, stresses)
        ends.append(state.martensite_fraction[0])
        assert np.abs(xi - start).max() < 0.02
    assert np.ptp(ends) < 1e-12


@pytest.mark.slow
def test_a_heated_wire_under_a_driver_dither_does_not_ratchet():
    """The heated model (sma.step, 2 ms, Churchill–Chu convection, latent heat): a slack wire
    held by the driver half-way through the A band, then 20 s of a 1 K set-point dither
    (0.5 Hz): ξ stays within 0.02 and the last two cycles end alike."""
    dt, params = 2e-3, WIRE
    T_mid, _ = half_way_on_heating(params)
    state = sma.initial_state(params, (1,))

    def hold(target, seconds, state):
        ends = []
        for k in range(int(round(seconds / dt))):
            set_point = target(k * dt) if callable(target) else target
            current = sma.driver_current_A(params, state.temperature_K, state.martensite_fraction, set_point,
                                           0.3, 0.05, dt)
            state, _ = sma.step(params, state, current, -0.01, dt)
            ends.append(state.martensite_fraction[0])
        return state, np.array(ends)

    state, _ = hold(T_mid, 6.0, state)
    start = state.martensite_fraction[0]
    assert 0.2 < start < 0.8
    state, xi = hold(lambda t: T_mid - 0.5 * (1 - np.cos(np.pi * t)), 20.0, state)
    assert np.abs(xi - start).max() < 0.02
    per_cycle = int(round(2.0 / dt))
    assert abs(xi[-1] - xi[-1 - per_cycle]) < 1e-6
