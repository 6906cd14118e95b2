"""The joint's cascade without the physics: targets derived by hand, the estimator's bundle
layout, the dispatch of the loop, and the absolute settling band of an angle."""
import math

import numpy as np
import pytest

from smamuscle import control, controllers, estimate, markov, metrics, paper
from smamuscle.joint_control import JointEstimator, JointPolicy, JointState, Limb
from smamuscle.scenario import compose

R, TAU0, N, F_C = 0.005, 0.02 * 9.81 * 0.05, 20, 1.592     # the joint scene's pulley and link, a unit's pull
COUNTING = controllers.contracted_count_model(markov.refractory(2, 2))


def _policy(**settings):
    return JointPolicy(control.LookAhead(COUNTING, "K-step"), N, Limb(R, TAU0), F_C, **settings)


def _every_error(**settings):
    """The policy whose integral sums every error (no band)."""
    return _policy(angle_integral_band_deg=math.inf, **settings)


def test_targets_are_the_feed_forward_of_gravity_plus_the_angle_feedback():
    """a = τ_0 cos θ_ref / (r N F_c) + g (θ_ref − θ); k_flexor = N (c + a⁺), k_extensor = N (c + a⁻)."""
    policy = _policy(co_contraction=0.3, angle_gain_per_deg=0.1)
    ff = TAU0 / (R * N * F_C)                                     # 0.0616: the link's weight, level
    flexor, extensor = policy.targets(np.array([-2.0, 5.0, 0.0]), np.array([0.0, 0.0, 60.0]))
    np.testing.assert_allclose(flexor, [N * (0.3 + ff + 0.2), N * 0.3, N])     # the last clipped at N
    np.testing.assert_allclose(extensor, [N * 0.3, N * (0.3 + 0.5 - ff), N * 0.3])


def test_a_return_spring_is_fed_forward_with_gravity():
    """τ_h(θ) = τ_0 cos θ + k θ; at zero error a = τ_h(θ_ref) / (r N F_c), so the flexor holds
    the spring's pull above 0° and the extensor below it."""
    k = 1.5
    limb = Limb(R, TAU0, k)
    np.testing.assert_allclose(limb.holding_torque_N_m([0.0, 10.0, -10.0]),
                               [TAU0, TAU0 * np.cos(np.radians(10)) + k * np.radians(10),
                                TAU0 * np.cos(np.radians(10)) - k * np.radians(10)])
    policy = JointPolicy(control.LookAhead(COUNTING, "K-step"), N, limb, F_C, co_contraction=0.1)
    flexor, extensor = policy.targets(np.array([2.0, -2.0]), np.array([2.0, -2.0]))
    a = limb.holding_torque_N_m([2.0, -2.0]) / (R * N * F_C)
    np.testing.assert_allclose(a, [0.3905, -0.2673], atol=1e-4)          # (9.80 ± 52.36) mN m / 0.1592 N m
    np.testing.assert_allclose(flexor, [N * (0.1 + a[0]), N * 0.1])
    np.testing.assert_allclose(extensor, [N * 0.1, N * (0.1 - a[1])])
    assert Limb(R, TAU0).spring_N_m_per_rad == 0.0
    with pytest.raises(ValueError, match="spring_N_m_per_rad must be a finite number >= 0"):
        Limb(R, TAU0, -1.0)


def test_the_policy_steers_each_bundle_with_its_own_counts_and_refuses_counts_alone():
    policy = _policy(co_contraction=0.0, angle_gain_per_deg=0.1)
    relaxed = np.zeros((1, COUNTING.n_states))
    relaxed[0, 0] = N
    state = JointState.of((estimate.EstimatorState(relaxed), estimate.EstimatorState(relaxed)), np.array([-10.0]))
    u = control.decide(policy, state, np.array([0.0]), t=0)      # 10° short: recruit flexors only
    assert u.shape == (1, 2 * len(COUNTING.parameter_names))
    flexor, extensor = u[0, :2], u[0, 2:]
    p_rc = COUNTING.parameter_names.index("p_RC")
    assert flexor[p_rc] == 1.0 and extensor[p_rc] == 0.0         # a = ff + 1: every flexor, no extensor
    with pytest.raises(TypeError, match="choose_from"):
        policy.choose(relaxed, np.array([0.0]))


def test_the_estimator_predicts_each_bundle_through_its_own_broadcast_and_keeps_the_angle():
    model = controllers.contracted_count_model(markov.two_state())
    joint = JointEstimator(estimate.Kalman(model, N, "estimated"))
    state = joint.initial(2)
    assert state.counts.shape == (2, 4) and state.covariance.shape == (2, 4, 4)
    contract = np.array([[1.0, 0.0, 0.0, 0.0]] * 2)               # (p_c, p_r) of the flexor, then the extensor
    state = joint.step(state, np.array([3.0, 4.0]), None)
    state = joint.step(state, np.array([np.nan, 5.0]), contract)
    np.testing.assert_allclose(state.counts, [[0.0, N, N, 0.0]] * 2, atol=1e-9)
    np.testing.assert_array_equal(state.angle_deg, [3.0, 5.0])  # a dropped sample keeps the last angle
    np.testing.assert_array_equal(state.angles_deg, [[3.0, 3.0], [4.0, 5.0]])          # and so does the history
    np.testing.assert_array_equal(joint.estimated_output(state), [3.0, 5.0])
    kept = state.take(np.array([1]))
    assert kept.counts.shape == (1, 4) and kept.angle_deg.tolist() == [5.0] and kept.angles_deg.tolist() == [[4.0, 5.0]]


def test_a_joint_controller_on_a_plant_without_a_limb_is_refused():
    scenario = compose("joint-on-paper", "", paper.REFRACTORY, controllers.RECIPES["joint"])
    with pytest.raises(ValueError, match="moves a joint"):
        scenario.setup()


def test_an_angle_settles_in_an_absolute_band_after_every_step():
    assert metrics.band("deg") == (0.0, 0.5) and metrics.band("N") == (metrics.TOLERANCE, 0.0)
    y_ref = np.array([0.0] * 5 + [15.0] * 6)
    y = np.array([0.0, 0.2, 0.4, 0.6, 0.1, 5.0, 14.0, 14.6, 15.4, 14.5, 15.0])[:, None]
    # level 0: in band from t = 0 (0, 0.2, 0.4); level 15: 14.6, 15.4, 14.5 from its step 2
    np.testing.assert_array_equal(metrics.step_settling_steps(y, y_ref, 0.0, 0.5)[:, 0], [0, 2])
    np.testing.assert_array_equal(metrics.step_settling_steps(y, y_ref, 0.0, 0.45)[:, 0], [0, -1])


def test_the_sine_response_is_the_gain_and_phase_put_in():
    """y = 0.5 sin(ωt − 60°) + 2 against y_ref = sin(ωt): gain 0.5, phase −60°, whatever the offset."""
    period, t = 25.0, np.arange(100)
    y_ref = np.sin(2 * np.pi * t / period)
    y = np.stack([0.5 * np.sin(2 * np.pi * t / period - np.radians(60)) + 2.0, y_ref], axis=1)
    gain, phase = metrics.sine_response(y, y_ref, period, skip_steps=25)
    np.testing.assert_allclose(gain, [0.5, 1.0], rtol=1e-9)
    np.testing.assert_allclose(phase, [-60.0, 0.0], atol=1e-9)


def test_a_tracking_monte_carlo_runs_every_run_to_the_horizon_and_keeps_its_rms_error():
    """A run settled on the first level of a staircase goes on (it once retired there, and its
    RMS error covered the first level only): each run's RMS equals simulate's over the horizon."""
    from smamuscle.montecarlo import montecarlo
    from smamuscle.scenario import STAIRCASE
    from smamuscle.simulate import simulate

    stairs = compose("stairs", "", paper.REFRACTORY, controllers.RECIPES["kalman"], STAIRCASE).with_parameters(
        y_ref_start=10.0, y_ref=30.0, staircase_levels=3, level_steps=15)
    result = montecarlo(stairs, 6, seed=2)
    assert result.tracking and result.horizon_steps == 45
    np.testing.assert_allclose(result.rms_errors, simulate(stairs, seed=2, runs=range(6)).rms_error(), rtol=1e-12)
    assert result.to_json()["rms_error"]["max"] == pytest.approx(result.rms_errors.max())
    constant = montecarlo(compose("flat", "", paper.REFRACTORY, controllers.RECIPES["kalman"]), 6, seed=2)
    assert not constant.tracking and constant.rms_errors is not None


def test_a_staircase_monte_carlo_reports_each_levels_settling_as_the_trace_does(capsys):
    """The online per-level settling of a Monte Carlo equals metrics.step_settling_steps of
    the runs' traces, level by level; the CLI prints how many levels settle; a reference
    that is not a staircase has none."""
    from smamuscle import cli
    from smamuscle.montecarlo import montecarlo
    from smamuscle.scenario import STAIRCASE
    from smamuscle.simulate import simulate

    stairs = compose("stairs", "", paper.REFRACTORY, controllers.RECIPES["kalman"], STAIRCASE).with_parameters(
        y_ref_start=10.0, y_ref=30.0, staircase_levels=3, level_steps=15)
    result = montecarlo(stairs, 6, seed=2)
    offline = simulate(stairs, seed=2, runs=range(6)).step_settling_steps().T
    np.testing.assert_array_equal(result.level_settling_steps, offline)
    assert (offline >= 0).any() and result.level_settling_steps.shape == (6, 3)
    levels = result.to_json()["level_settling_step"]
    settled = offline[offline >= 0]
    assert levels == {"levels": 3, "steps": 18, "settled": settled.size, "median": float(np.median(settled)),
                      "p90": float(np.percentile(settled, 90)), "max": int(settled.max())}
    assert result.to_json()["level_settling_steps"] == offline.tolist()
    batched = montecarlo(stairs, 6, seed=2, batch_size=4)                  # two batches, the same numbers
    np.testing.assert_array_equal(batched.level_settling_steps, offline)
    one_level = montecarlo(stairs, 6, seed=2, n_steps=15)                   # not tracking: settled runs retire
    assert not one_level.tracking
    np.testing.assert_array_equal(one_level.level_settling_steps[:, 0], one_level.settling_steps)
    np.testing.assert_array_equal(one_level.level_settling_steps,
                                  simulate(stairs, seed=2, runs=range(6), n_steps=15).step_settling_steps().T)
    assert montecarlo(compose("flat", "", paper.REFRACTORY, controllers.RECIPES["kalman"]), 4,
                      seed=2).level_settling_steps is None
    assert cli.main(["montecarlo", "paper-kalman", "--runs", "4", "--set", "y_ref=30"]) == 0
    assert "each level" not in capsys.readouterr().out


def test_a_previewing_policy_aims_at_the_reference_ahead_and_at_its_end_past_it():
    policy = _policy(co_contraction=0.0, angle_gain_per_deg=0.05, preview_steps=2)
    relaxed = np.zeros((1, COUNTING.n_states))
    relaxed[0, 0] = N
    state = JointState.of((estimate.EstimatorState(relaxed),) * 2, np.array([0.0]))
    profile = np.array([0.0, 0.0, 8.0, 12.0])
    now = _policy(co_contraction=0.0, angle_gain_per_deg=0.05)
    np.testing.assert_array_equal(control.decide(policy, state, profile, t=0),
                                  now.choose_from(state, np.array([8.0]), 0))
    np.testing.assert_array_equal(control.decide(policy, state, profile, t=3),
                                  now.choose_from(state, np.array([12.0]), 0))
    assert not np.array_equal(control.decide(policy, state, profile, t=0), control.decide(now, state, profile, t=0))


def test_the_integral_sums_the_errors_since_the_set_point_began_and_only_while_it_holds():
    """Profile 0, 0, 10, 10, 10 and angles 0, 0, 2, 4, 5: at t = 4 the set-point 10 began at
    t = 2 (its angle, 2°, was measured before any broadcast aimed at 10), so
    g_I ((10 − 4) + (10 − 5)) = 11 g_I; none while the reference moves (a sine, even where
    it holds a peak for two steps), nor on a value held for less than the settling window,
    nor at the step it changes, nor where the preview already sees the next value; clipped
    at a whole bundle (every error summed: no band)."""
    profile, angles = np.array([0.0, 0.0, 10.0, 10.0, 10.0]), np.array([[0.0, 0.0, 2.0, 4.0, 5.0]])
    policy = _every_error(angle_integral_gain_per_deg=0.01)
    assert policy.integral(angles, profile, 4) == pytest.approx([0.11], rel=1e-12)
    assert policy.integral(angles[:, :3], profile, 2) == 0.0                             # it has just changed
    assert policy.integral(angles[:, :2], profile, 1) == pytest.approx([0.0])            # 0 = 0: no error
    assert _every_error(angle_integral_gain_per_deg=0.01, preview_steps=1).integral(angles[:, :2], profile, 1) == 0.0
    sine = np.sin(2 * np.pi * np.arange(60) / 50)      # sampled, it holds its peaks for two steps
    assert sine[12] == sine[13]
    assert all(np.all(policy.integral(np.zeros((1, t + 1)), sine, t) == 0.0) for t in range(60))
    short = np.array([0.0, 10.0, 10.0, 0.0])                      # a value held for less than the window
    assert policy.integral(np.zeros((1, 3)), short, 2) == 0.0
    assert _every_error(angle_integral_gain_per_deg=1.0).integral(angles, profile, 4) == pytest.approx([1.0])
    assert _every_error(angle_integral_gain_per_deg=0.0).integral(angles, profile, 4) == pytest.approx([0.0])
    # the targets carry it: a = ff + g (θ_ref − θ) + integral
    a = policy.activation(np.array([5.0]), np.array([10.0]), policy.integral(angles, profile, 4))
    np.testing.assert_allclose(a, policy.activation(np.array([5.0]), np.array([10.0])) + 0.11, rtol=1e-12)


def test_the_integral_sums_only_the_errors_within_its_band():
    """Profile 0, 0, 10, 10, 10 and angles 0, 0, 2, 4, 5 at t = 4: the errors since the set-point
    began are 6° and 5°; a 5.5° band sums only the 5° (5 g_I), a 6° band both (11 g_I), a 4°
    band neither, nor the default 3°; no band (inf) both; a band must be > 0."""
    profile, angles = np.array([0.0, 0.0, 10.0, 10.0, 10.0]), np.array([[0.0, 0.0, 2.0, 4.0, 5.0]])
    for band, sum_deg in ((5.5, 5.0), (6.0, 11.0), (4.0, 0.0), (math.inf, 11.0)):
        policy = _policy(angle_integral_gain_per_deg=0.01, angle_integral_band_deg=band)
        assert policy.integral(angles, profile, 4) == pytest.approx([0.01 * sum_deg], rel=1e-12, abs=1e-15)
    assert _policy(angle_integral_gain_per_deg=0.01).integral(angles, profile, 4) == pytest.approx([0.0])
    for band in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="angle_integral_band_deg"):
            _policy(angle_integral_band_deg=band)


def test_the_bandwidth_script_interpolates_the_minus_3dB_crossing_in_log_frequency():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[2] / "scenarios" / "joint_bandwidth.py"
    spec = importlib.util.spec_from_file_location("joint_bandwidth", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    rows = [{"frequency_Hz": f, "gain_dB": g} for f, g in ((0.1, 0.0), (0.2, -1.0), (0.4, -5.0))]
    assert script.minus_3dB_Hz(rows) == pytest.approx(0.2 * 2 ** 0.5, rel=1e-12)     # halfway in log f
    assert script.minus_3dB_Hz(rows[:2]) is None
