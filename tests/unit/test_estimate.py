import numpy as np
import pytest

from smamuscle import estimate, markov


def _random_model(rng):
    d_heat, d_cool = rng.integers(0, 4, size=2)
    force = np.r_[0, rng.uniform(0.1, 1.0, d_heat + d_cool + 1)]
    return markov.refractory(int(d_heat), int(d_cool), force_row=tuple(force))


@pytest.mark.parametrize("process_noise", ["estimated", "bound"])
@pytest.mark.parametrize("with_output_variance", [False, True])
def test_batched_kalman_equals_filterpy(rng, process_noise, with_output_variance):
    for _ in range(3):
        model = _random_model(rng)
        r = tuple(rng.uniform(0, 0.05, model.n_states)) if with_output_variance else None
        kalman = estimate.Kalman(model, 50, process_noise, r, sensor_variance=0.01 * with_output_variance)
        oracle = estimate.with_engine(kalman, "filterpy")
        n_runs = 7
        fast = slow = kalman.initial(n_runs)
        previous = None
        for _ in range(12):
            y = rng.uniform(0, 50 * max(model.force_row), n_runs)
            fast = kalman.step(fast, y, previous)
            slow = oracle.step(slow, y, previous)
            np.testing.assert_allclose(fast.counts, slow.counts, atol=1e-9, rtol=0)
            np.testing.assert_allclose(fast.covariance, slow.covariance, atol=1e-9, rtol=0)
            previous = rng.uniform(size=(n_runs, 2))


def test_kalman_estimates_stay_on_the_simplex_and_P_is_symmetric_psd(rng):
    model = markov.refractory()
    kalman = estimate.Kalman(model, 50, "bound", tuple(np.full(6, 0.01)), 0.1)
    state, previous = kalman.initial(200), None
    for _ in range(30):
        state = kalman.step(state, rng.uniform(-5, 60, 200), previous)
        assert np.all(state.counts >= 0)
        np.testing.assert_allclose(state.counts.sum(axis=1), 50, atol=1e-9)
        P = state.covariance
        np.testing.assert_allclose(P, P.transpose(0, 2, 1), atol=1e-9)
        assert np.linalg.eigvalsh(P).min() > -1e-8
        previous = rng.uniform(size=(200, 2))


def test_count_row_makes_S_singular_and_pinv_handles_it():
    model = markov.refractory()
    kalman = estimate.Kalman(model, 50)
    state = kalman.step(kalman.initial(1), np.array([0.0]), None)
    state = kalman.step(state, np.array([10.0]), np.array([[0.5, 0.0]]))
    P = state.covariance[0]
    np.testing.assert_allclose(P @ np.ones(6), 0, atol=1e-9)   # P·1 = 0
    S = model.H @ P @ model.H.T
    assert abs(S[1, 1]) < 1e-9                                 # count row has zero innovation variance
    assert np.all(np.isfinite(estimate.symmetric_pinv(S)))


def test_pseudo_inverse_is_exact_for_the_two_state_model():
    model = markov.two_state()
    est = estimate.PseudoInverse(model, 50)
    state = est.step(est.initial(3), np.array([0.0, 12.5, 50.0]), None)
    np.testing.assert_allclose(state.counts, [[50, 0], [37.5, 12.5], [0, 50]])


def test_simplex_projection(rng):
    x = rng.normal(5, 10, size=(1000, 6))
    p = estimate.project_to_simplex(x, 50.0)
    assert np.all(p >= 0)
    np.testing.assert_allclose(p.sum(axis=1), 50)
    inside = rng.dirichlet(np.ones(6), size=10) * 50
    np.testing.assert_allclose(estimate.project_to_simplex(inside, 50.0), inside)
    # optimality: the projection is closer than random feasible points
    other = rng.dirichlet(np.ones(6), size=1000) * 50
    assert np.all(np.linalg.norm(x - p, axis=1) <= np.linalg.norm(x - other, axis=1) + 1e-9)


def test_process_noise_eq_15_and_bound_dominates(rng):
    model = markov.refractory()
    A = model.transition_matrix(rng.uniform(size=(50, 2)))
    counts = rng.dirichlet(np.ones(6), size=50) * 50
    Q = estimate.process_noise(counts, A, "estimated", 50)
    Qb = estimate.process_noise(counts, A, "bound", 50)
    for k in range(50):
        expected = sum(counts[k, j] * (np.diag(A[k, :, j]) - np.outer(A[k, :, j], A[k, :, j])) for j in range(6))
        np.testing.assert_allclose(Q[k], expected, atol=1e-12)
        assert np.linalg.eigvalsh(Qb[k] - Q[k]).min() > -1e-9
    np.testing.assert_allclose(Q @ np.ones(6), 0, atol=1e-9)


def test_bad_kalman_options():
    with pytest.raises(ValueError, match="process_noise"):
        estimate.Kalman(markov.refractory(), 50, "guess")
    with pytest.raises(ValueError, match="unit_output_variance"):
        estimate.Kalman(markov.refractory(), 50, unit_output_variance=(0.1,))
