import numpy as np
import pytest

from smamuscle import markov


def test_two_state_matches_eq_22_23():
    model = markov.two_state()
    A = model.transition_matrix([0.3, 0.2])
    np.testing.assert_array_equal(A, [[0.7, 0.2], [0.3, 0.8]])  # columns (R, C): eq 23
    np.testing.assert_array_equal(model.H, [[0, 1], [1, 1]])
    assert model.K == 1
    np.testing.assert_array_equal(model.H_star, model.H)


def test_six_state_matches_eq_24_25_29():
    model = markov.refractory()
    assert model.state_names == ("R", "C1", "C2", "C", "R1", "R2")
    a_rc, a_cr = 0.3, 0.2
    expected = np.array([
        [1 - a_rc, 0, 0, 0, 0, 1],
        [a_rc, 0, 0, 0, 0, 0],
        [0, 1, 0, 0, 0, 0],
        [0, 0, 1, 1 - a_cr, 0, 0],
        [0, 0, 0, a_cr, 0, 0],
        [0, 0, 0, 0, 1, 0]])
    np.testing.assert_allclose(model.transition_matrix([a_rc, a_cr]), expected, atol=1e-15)
    np.testing.assert_array_equal(model.H[0], [0, .65, .9, 1, .35, .1])
    assert model.K == 3  # K - 1 = 2 delay steps
    np.testing.assert_allclose(model.H_star, [[0, 1, 1, 1, 0, 0], [1, 1, 1, 1, 1, 1]], atol=1e-15)


@pytest.mark.parametrize("d_heat,d_cool", [(0, 0), (1, 3), (3, 1), (4, 4)])
def test_K_is_derived_from_the_delays(d_heat, d_cool):
    force = np.linspace(0, 1, d_heat + 2).tolist() + np.linspace(0.5, 0.1, d_cool).tolist()
    model = markov.refractory(d_heat, d_cool, force_row=force)
    assert model.n_states == d_heat + d_cool + 2
    assert max(d_heat, d_cool) + 1 == model.K
    A0 = model.A0
    H = model.H
    K = model.K
    np.testing.assert_allclose(H @ np.linalg.matrix_power(A0, K - 1), H @ np.linalg.matrix_power(A0, K))
    if K > 1:
        assert not np.allclose(H @ np.linalg.matrix_power(A0, K - 2), H @ np.linalg.matrix_power(A0, K - 1))
    # H* sends every delay state to its destination's force
    heat_end, cool_end = force[d_heat + 1], 0.0
    assert np.allclose(model.H_star[0][1:d_heat + 2], heat_end)
    assert np.allclose(model.H_star[0][d_heat + 2:], cool_end)


def test_batched_transition_matrices_are_column_stochastic(rng):
    model = markov.refractory()
    A = model.transition_matrix(rng.uniform(size=(100, 2)))
    assert A.shape == (100, 6, 6)
    np.testing.assert_allclose(A.sum(axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize("bad,message", [
    (np.ones((2, 3)) / 2, "square"),
    (np.eye(3), "3x3"),
    (np.array([[np.nan, 0], [1, 1]]), "non-finite"),
    (np.array([[1.5, 0], [-0.5, 1]]), r"\[0, 1\]"),
    (np.array([[0.5, 0], [0.4, 1]]), "sum to 1"),
])
def test_invalid_broadcast_matrices_are_rejected(bad, message):
    with pytest.raises(ValueError, match=message):
        markov.validate_transition_matrix(bad, 2)


def test_invalid_parameters_are_rejected():
    model = markov.two_state()
    with pytest.raises(ValueError, match="2 broadcast parameters"):
        model.transition_matrix([0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        model.transition_matrix([1.2, 0.0])
    with pytest.raises(ValueError, match="force_row"):
        markov.refractory(force_row=(0, 1))
    with pytest.raises(ValueError, match="unknown states"):
        markov.AgentModel(("R", "C"), (("p", "R", "X"),), (), (0, 1))


def test_support_lists_every_reachable_state():
    model = markov.refractory()
    A = model.transition_matrix([0.4, 0.6])
    for j, row in enumerate(model.support):
        assert set(np.flatnonzero(A[:, j])) <= set(row)
