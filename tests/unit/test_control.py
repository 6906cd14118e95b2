import numpy as np
import pytest

from smamuscle import control, markov


def test_two_state_rule_of_physics_md(rng):
    policy = control.LookAhead(markov.two_state())
    counts = np.array([[40.0, 10.0], [10.0, 40.0], [20.0, 30.0]])
    p = policy.choose(counts, np.array([30.0, 30.0, 30.0]))
    np.testing.assert_allclose(p[0], [(30 - 10) / 40, 0])
    np.testing.assert_allclose(p[1], [0, (40 - 30) / 40])
    np.testing.assert_allclose(p[2], [0, 0])


@pytest.mark.parametrize("horizon", ["one-step", "K-step"])
@pytest.mark.parametrize("delays", [(2, 2), (1, 3), (0, 0)])
def test_expected_output_equals_reference_when_reachable(rng, horizon, delays):
    d_heat, d_cool = delays
    force = tuple(rng.uniform(0.2, 1.0, d_heat + d_cool + 2) * np.r_[0, np.ones(d_heat + d_cool + 1)])
    model = markov.refractory(d_heat, d_cool, force_row=force)
    policy = control.LookAhead(model, horizon)
    counts = rng.dirichlet(np.ones(model.n_states), size=500) * 50
    y_ref = rng.uniform(0, 50 * max(force), size=500)
    p = policy.choose(counts, y_ref)
    assert np.all((p >= 0) & (p <= 1))
    A = model.transition_matrix(p)
    expected = np.einsum("i,rij,rj->r", policy.output_row, A, counts)
    interior = np.any((p > 0) & (p < 1), axis=1)  # not clipped: the reference was reachable
    assert interior.sum() > 50
    np.testing.assert_allclose(expected[interior], y_ref[interior], rtol=1e-10, atol=1e-9)
    # clipped ones went as far as they could towards y_ref
    baseline = np.einsum("i,ij,rj->r", policy.output_row, model.A0, counts)
    moved = expected - baseline
    assert np.all(moved * (y_ref - baseline) >= -1e-9)


def test_k_step_row_is_h_star():
    model = markov.refractory()
    np.testing.assert_allclose(control.LookAhead(model, "K-step").output_row, [0, 1, 1, 1, 0, 0], atol=1e-15)
    with pytest.raises(ValueError, match="horizon"):
        control.LookAhead(model, "two-step")
