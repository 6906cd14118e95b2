"""Seeded statistical checks of the ensemble; bounds come from the sampling statistics."""
import math

import numpy as np
import pytest

from smamuscle import ensemble, markov
from smamuscle.plant import MarkovPlant, run_seeds

N_SAMPLES = 4000
Z = 4.5  # |z| bound: a false alarm per check has probability ~7e-6


def _one_step(mode, A_params, start_state_counts, seed):
    model = markov.refractory()
    plant = MarkovPlant(model, int(sum(start_state_counts)), mode)
    plant.reset(run_seeds(seed, range(N_SAMPLES)))
    # put every run in the same start distribution by stepping a deterministic path
    states = np.repeat(np.arange(6), start_state_counts)
    run = plant._run        # the plant's run state, set directly for this test only
    if mode == "per-agent":
        run.states = np.tile(states.astype(np.int8), (N_SAMPLES, 1))
        run.counts = ensemble.counts_of(run.states, 6)
    else:
        run.counts = np.tile(np.asarray(start_state_counts), (N_SAMPLES, 1))
    plant.advance(np.tile(A_params, (N_SAMPLES, 1)))
    return model.transition_matrix(A_params), plant.counts()


START = np.array([20, 5, 5, 10, 6, 4])
PARAMS = np.array([0.3, 0.45])


def _check_moments(samples, A):
    mean, Q = ensemble.moments_one_step(START, A)
    centred = samples - samples.mean(axis=0)
    for i in range(6):
        se = np.sqrt(Q[i, i] / N_SAMPLES)
        if Q[i, i] == 0:
            assert np.all(samples[:, i] == mean[i])
        else:
            assert abs(samples[:, i].mean() - mean[i]) < Z * se, (i, samples[:, i].mean(), mean[i])
    cov = centred.T @ centred / (N_SAMPLES - 1)
    for i in range(6):
        for j in range(6):
            # standard error of a sample covariance (Gaussian approximation)
            se = np.sqrt((Q[i, i] * Q[j, j] + Q[i, j] ** 2) / N_SAMPLES)
            assert abs(cov[i, j] - Q[i, j]) <= Z * se + 1e-12, (i, j, cov[i, j], Q[i, j])


def test_per_agent_one_step_mean_and_covariance_match_eq_13_15():
    A, samples = _one_step("per-agent", PARAMS, START, seed=1)
    _check_moments(samples, A)


def test_aggregate_one_step_mean_and_covariance_match_eq_13_15():
    A, samples = _one_step("aggregate", PARAMS, START, seed=2)
    _check_moments(samples, A)


def test_modes_agree_in_distribution():
    """Two-sample chi-square on the number of R agents after one step (binomial-based)."""
    _, a = _one_step("per-agent", PARAMS, START, seed=3)
    _, b = _one_step("aggregate", PARAMS, START, seed=4)
    values = np.union1d(a[:, 0], b[:, 0])
    ca = np.array([(a[:, 0] == v).sum() for v in values], dtype=float)
    cb = np.array([(b[:, 0] == v).sum() for v in values], dtype=float)
    keep = (ca + cb) >= 10
    ca, cb = np.r_[ca[keep], ca[~keep].sum()], np.r_[cb[keep], cb[~keep].sum()]
    total = ca + cb
    nonzero = total > 0
    ea, eb = total * ca.sum() / total.sum(), total * cb.sum() / total.sum()
    chi2 = (((ca - ea) ** 2 / ea + (cb - eb) ** 2 / eb)[nonzero]).sum()
    dof = nonzero.sum() - 1
    # Wilson-Hilferty: chi2 quantile at z = 4.5
    bound = dof * (1 - 2 / (9 * dof) + Z * np.sqrt(2 / (9 * dof))) ** 3
    assert chi2 < bound, (chi2, bound, dof)


def test_uniform_streams_are_uniform_and_independent():
    keys = ensemble.stream_keys(run_seeds(5, range(20)), 500)
    u = np.stack([ensemble.uniforms(keys, t) for t in range(20)])
    n = u.size
    assert abs(u.mean() - 0.5) < Z * np.sqrt(1 / 12 / n)
    assert np.all((u >= 0) & (u < 1))
    counts = np.histogram(u, bins=20, range=(0, 1))[0]
    chi2 = ((counts - n / 20) ** 2 / (n / 20)).sum()
    assert chi2 < 19 * (1 - 2 / 171 + Z * np.sqrt(2 / 171)) ** 3
    lag = np.corrcoef(u[:-1].ravel(), u[1:].ravel())[0, 1]
    assert abs(lag) < Z / np.sqrt(n)


@pytest.mark.parametrize("n, p", [(25, 0.45), (40, 0.1), (1000, 0.37), (300, 0.96)])
def test_the_vectorised_binomial_sampler_has_the_exact_distribution(n, p):
    """Chi-square of 200,000 draws against the exact pmf (cells with ≥ 20 expected), for
    inversion (n·p < 10) and BTRS; the 99.9 % quantile of χ²(dof) is below dof + 4.5·√(2·dof)."""
    draws = 200_000
    keys = np.random.default_rng(n).integers(0, 2**63, size=draws, dtype=np.uint64)
    d = ensemble.binomial(np.full(draws, n), np.full(draws, p), keys, 5)
    k = np.arange(n + 1)
    pmf = np.exp([math.lgamma(n + 1) - math.lgamma(j + 1) - math.lgamma(n - j + 1) + j * math.log(p)
                  + (n - j) * math.log1p(-p) for j in k])
    expected, observed = pmf * draws, np.bincount(d, minlength=n + 1)
    keep = expected >= 20
    chi2, dof = (((observed - expected)[keep]) ** 2 / expected[keep]).sum(), keep.sum() - 1
    assert chi2 < dof + 4.5 * np.sqrt(2 * dof), (chi2, dof)


def test_binomials_of_a_billion_have_the_right_mean_and_variance():
    draws, n, p = 100_000, 10**9, 0.2
    keys = np.random.default_rng(1).integers(0, 2**63, size=draws, dtype=np.uint64)
    d = ensemble.binomial(np.full(draws, n), np.full(draws, p), keys, 0)
    var = n * p * (1 - p)
    assert abs(d.mean() - n * p) < 4 * np.sqrt(var / draws)
    assert abs(d.var() / var - 1) < 4 * np.sqrt(2 / draws)
    assert ensemble.binomial(np.array([0, 7, 7]), np.array([0.5, 0.0, 1.0]), keys[:3], 0).tolist() == [0, 0, 7]
