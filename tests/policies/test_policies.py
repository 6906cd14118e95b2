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
