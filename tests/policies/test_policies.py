"""The policies beyond the paper (issue 12): properties derived by hand, then seeded goals."""
import numpy as np
import pytest

from smamuscle import catalog, control, markov, optimal
from smamuscle.ensemble import transition_covariance
from smamuscle.montecarlo import montecarlo

MODEL = markov.refractory()


def _counts(rng, n_runs=200, n_total=50):
    return rng.multinomial(n_total, rng.dirichlet(np.ones(MODEL.n_states), size=n_runs)).astype(float)


def test_mmse_without_the_variance_term_is_the_k_step_look_ahead():
    rng = np.random.default_rng(0)
    counts, y_ref = _counts(rng), rng.uniform(5, 45, 200)
    k_step = control.LookAhead(MODEL, "K-step").choose(counts, y_ref)
    mmse = control.MeanSquare(MODEL, variance_weight=0.0).choose(counts, y_ref)
    np.testing.assert_allclose(mmse, k_step, atol=1e-9)


def test_mmse_objective_is_the_squared_mean_error_plus_eq_15_variance():
    """J(u) against a direct evaluation: (c A N − y)² + c Q(N, A) cᵀ with Q of eq 15."""
    rng = np.random.default_rng(1)
    counts, y_ref = _counts(rng, 20), rng.uniform(5, 45, 20)
    u = rng.uniform(0, 1, (20, 2))
    policy = control.MeanSquare(MODEL, variance_weight=1.0)
    A, c = MODEL.transition_matrix(u), MODEL.H_star[0]
    mean = np.einsum("i,rij,rj->r", c, A, counts)
    variance = np.einsum("i,rij,j->r", c, transition_covariance(counts, A), c)
    np.testing.assert_allclose(policy.objective(counts, y_ref, u), (mean - y_ref) ** 2 + variance, rtol=1e-10)


def test_mmse_choice_is_the_minimum_over_a_fine_grid():
    rng = np.random.default_rng(2)
    counts, y_ref = _counts(rng, 30), rng.uniform(5, 45, 30)
    policy = control.MeanSquare(MODEL, variance_weight=1.0)
    best = policy.objective(counts, y_ref, policy.choose(counts, y_ref))
    grid = np.linspace(0, 1, 101)
    for p_rc in grid[::5]:
        for p_cr in grid[::5]:
            u = np.tile([p_rc, p_cr], (30, 1))
            assert np.all(best <= policy.objective(counts, y_ref, u) + 1e-9)


def test_the_dp_value_satisfies_the_bellman_equation():
    n, y_ref = 50, 30.0
    solution = optimal.solve(n, y_ref)
    actions = optimal.broadcasts(200, 20)
    T = optimal.transitions(n, actions)
    band = optimal.in_band(n, y_ref)
    bellman = np.where(band, 0.0, (1.0 + T @ solution.value).min(axis=0))
    np.testing.assert_allclose(bellman, solution.value, atol=1e-8)
    assert band.tolist() == [k == 30 for k in range(51)]


def test_the_dp_beats_or_equals_policy_1_from_every_count_exactly():
    n, y_ref = 50, 30.0
    one_step = control.LookAhead(markov.two_state(), "one-step")

    def policy_1(n_c):
        counts = np.stack([n - n_c, n_c], axis=1).astype(float)
        return one_step.choose(counts, np.full(len(n_c), y_ref))
    exact_1 = optimal.evaluate(n, y_ref, policy_1)
    best = optimal.solve(n, y_ref).value
    assert np.all(best <= exact_1 + 1e-9)
    assert best[0] < exact_1[0]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["two-state-onestep", "two-state-dp"])
def test_two_state_monte_carlo_matches_the_exact_expectation(name):
    """10,000 runs from N_C = 0: the mean settling step within 4 standard errors of the exact
    expectation of the same policy on the same chain."""
    n, y_ref = 50, 30.0
    result = montecarlo(catalog.load(name), 10_000, seed=0)
    steps = result.settling_steps[result.settling_steps >= 0]
    assert result.settling_statistics["unsettled"] == 0
    if name == "two-state-dp":
        exact = optimal.solve(n, y_ref).value[0]
    else:
        one_step = control.LookAhead(markov.two_state(), "one-step")
        exact = optimal.evaluate(n, y_ref, lambda n_c: one_step.choose(
            np.stack([n - n_c, n_c], 1).astype(float), np.full(len(n_c), y_ref)))[0]
    assert abs(steps.mean() - exact) < 4 * steps.std() / np.sqrt(steps.size), (steps.mean(), exact)


def test_the_mpc_cost_is_the_predicted_squared_error_and_variance_of_its_plan():
    """For one first broadcast, the plan's cost by hand: the first step under it, the next under
    the K-step look-ahead on the predicted mean, each with eq 15's covariance propagated."""
    rng = np.random.default_rng(3)
    counts, y_ref = _counts(rng, 5), rng.uniform(10, 40, 5)
    policy = control.RecedingHorizon(MODEL, horizon=3, variance_weight=0.7, transition_weight=0.5)
    first = np.array([[0.4, 0.0]])
    c, k_step = MODEL.H_star[0], control.LookAhead(MODEL, "K-step")
    expected = 0.5 * 0.4
    mean, cov = counts.copy(), np.zeros((5, 6, 6))
    for h in range(3):
        A = MODEL.transition_matrix(np.tile(first, (5, 1)) if h == 0 else k_step.choose(mean, y_ref))
        cov = A @ cov @ A.transpose(0, 2, 1) + transition_covariance(mean, A)
        mean = np.einsum("rij,rj->ri", A, mean)
        expected = expected + (mean @ c - y_ref) ** 2 + 0.7 * np.einsum("i,rij,j->r", c, cov, c)
    np.testing.assert_allclose(policy.cost(counts, y_ref, first)[:, 0], expected, rtol=1e-10)


def test_the_mpc_picks_its_cheapest_candidate_and_refuses_a_horizon_below_k():
    rng = np.random.default_rng(4)
    counts, y_ref = _counts(rng, 40), rng.uniform(10, 40, 40)
    policy = control.RecedingHorizon(MODEL, horizon=4)
    costs = policy.cost(counts, y_ref, policy.candidates)
    chosen = policy.choose(counts, y_ref)
    np.testing.assert_array_equal(chosen, policy.candidates[np.argmin(costs, axis=1)])
    with pytest.raises(ValueError, match="mpc_horizon"):
        control.RecedingHorizon(MODEL, horizon=2)


def test_cautious_without_the_overshoot_weight_is_the_k_step_look_ahead():
    rng = np.random.default_rng(5)
    counts, y_ref = _counts(rng), rng.uniform(5, 45, 200)
    k_step = control.LookAhead(MODEL, "K-step").choose(counts, y_ref)
    np.testing.assert_array_equal(control.Cautious(MODEL, overshoot_weight=0.0).choose(counts, y_ref), k_step)


def test_cautious_waits_are_the_steps_before_a_recruited_unit_can_be_switched_off():
    """By hand on Fig. 4 (R → C1 → C2 → C): from all relaxed, the units switched on now reach C,
    the only state with p_CR, 3 steps on, 2 after the next; already in C1, 1; in C2, 0."""
    policy = control.Cautious(MODEL)
    R, C1, C2, C = (np.eye(6)[MODEL.state_names.index(s)] for s in ("R", "C1", "C2", "C"))
    counts = np.array([50 * R, 30 * R + 20 * C1, 30 * R + 20 * C2, 30 * R + 20 * C])
    raise_ = np.tile([0.3, 0.0], (4, 1))
    np.testing.assert_array_equal(policy.wait(counts, raise_, np.ones(4, bool)), [2, 1, 0, 0])
    # lowering from C: relaxed units can be switched on at once
    np.testing.assert_array_equal(policy.wait(counts[3:], np.array([[0.0, 0.5]]), np.zeros(1, bool)), [0])
    # the two-state model has no delay states: it never waits, and is the one-step look-ahead
    two = markov.two_state()
    two_counts = np.array([[50.0, 0.0], [20.0, 30.0]])
    moves = np.array([[0.6, 0.0], [0.0, 0.1]])
    assert control.Cautious(two).wait(two_counts, moves, np.array([True, False])).tolist() == [0, 0]
    np.testing.assert_array_equal(control.Cautious(two).choose(two_counts, np.array([30.0, 25.0])),
                                  control.LookAhead(two, "K-step").choose(two_counts, np.array([30.0, 25.0])))


def test_cautious_aims_at_the_newsvendor_quantile_of_eq_15():
    """Where it waits, the chosen p solves c A N + κ sqrt(c Q cᵀ) = y_ref with Q of eq 15 and
    κ = Φ⁻¹(1 − 1/(2 + βW)), on the K-step look-ahead's transitions."""
    import statistics
    rng = np.random.default_rng(6)
    counts = np.zeros((100, 6))
    counts[:, 0] = rng.integers(30, 46, 100)                 # relaxed, the rest on their way up
    counts[:, 1] = 50 - counts[:, 0]
    y_ref = counts[:, 1] + rng.uniform(1, 8, 100)
    beta = 1.5
    policy = control.Cautious(MODEL, beta)
    u = policy.choose(counts, y_ref)
    wait = policy.wait(counts, (u > 0).astype(float), np.ones(100, bool))
    assert set(wait.tolist()) == {1}
    assert np.all(u[:, 1] == 0) and np.all((u[:, 0] > 0) & (u[:, 0] < 1))
    kappa = statistics.NormalDist().inv_cdf(1 - 1 / (2 + beta * 1))
    A, c = MODEL.transition_matrix(u), MODEL.H_star[0]
    mean = np.einsum("i,rij,rj->r", c, A, counts)
    sd = np.sqrt(np.einsum("i,rij,j->r", c, transition_covariance(counts, A), c))
    np.testing.assert_allclose(mean + kappa * sd, y_ref, rtol=1e-9)
    assert np.all(u[:, 0] < control.LookAhead(MODEL, "K-step").choose(counts, y_ref)[:, 0])


def test_cautious_meets_the_paper_plant_goal():
    """The issue's goal, seed 0, 10,000 runs, horizon 1000: a mean more than 4 standard errors
    below paper-kalman's, and a lower p99."""
    results = {name: montecarlo(catalog.load(name), 10_000, seed=0).settling_steps
               for name in ("paper-kalman", "paper-cautious")}
    assert all(np.all(s >= 0) for s in results.values())
    k, c = results["paper-kalman"], results["paper-cautious"]
    se = np.hypot(k.std() / np.sqrt(k.size), c.std() / np.sqrt(c.size))
    assert k.mean() - c.mean() > 4 * se, (k.mean(), c.mean(), se)
    assert np.percentile(c, 99) < np.percentile(k, 99)


def test_cautious_recruits_everything_when_even_that_stays_short_and_waits_for_small_targets_too():
    """Review fixes. From 50 relaxed towards 50 the only exact broadcast is p_RC = 1 (no spread
    at all), and with counts (3, 20, 0, 0, 27, 0) p_RC = 1 lands exactly on 23. A target of
    half a unit still waits the 2 steps of the delay states, and on the two-state model not at
    all (it is the one-step look-ahead there)."""
    policy = control.Cautious(MODEL)
    counts = np.array([[50.0, 0, 0, 0, 0, 0], [3.0, 20, 0, 0, 27, 0]])
    np.testing.assert_array_equal(policy.choose(counts, np.array([50.0, 23.0])), [[1.0, 0.0], [1.0, 0.0]])
    half = np.array([[50.0, 0, 0, 0, 0, 0]])
    u = control.LookAhead(MODEL, "K-step").choose(half, np.array([0.5]))
    assert policy.wait(half, u, np.array([True])).tolist() == [2]
    two, start = markov.two_state(), np.array([[50.0, 0.0]])
    np.testing.assert_array_equal(control.Cautious(two).choose(start, np.array([0.5])),
                                  control.LookAhead(two, "one-step").choose(start, np.array([0.5])))
    with pytest.raises(ValueError, match="broadcast_loss"):
        control.Cautious(MODEL, 1.0, broadcast_loss=1.5)
