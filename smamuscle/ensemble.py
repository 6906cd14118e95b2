"""The ensemble: every agent moves independently under the broadcast A (eq 3).

Two exact samplers of the same process:

- **Per-agent mode** keeps one state array ``(n_runs, n_units)``. Each agent owns
  a SplitMix64 stream (Steele, Lea & Flood 2014): its t-th uniform is
  ``mix(key + (t + 1) * GAMMA)``, a pure function of the agent's 64-bit key and
  the step, like the local PRNG of a hardware motor unit. Keys are drawn from each
  run's own ``SeedSequence``, so agent j of run k draws the same numbers whatever
  the number of agents, runs, batches or workers, and the whole ensemble advances
  in a handful of vectorised NumPy operations with no loop over agents or runs.
- **Aggregate mode** moves only the counts: each column j of A sends its N_j agents
  to the next states as one multinomial draw (eq 10-11), so its cost is independent
  of N. It takes a ``numpy.random.Generator``.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = (np.uint64(s) for s in (30, 27, 31, 11))
_TO_UNIT = 2.0 ** -53


def stream_keys(run_seeds: Sequence[np.random.SeedSequence], n_streams: int) -> np.ndarray:
    """64-bit stream keys ``(n_runs, n_streams)``, one per agent, from each run's seed."""
    return np.stack([seq.generate_state(n_streams, dtype=np.uint64) for seq in run_seeds])


def uniforms(keys: np.ndarray, step: int) -> np.ndarray:
    """The ``step``-th uniform in [0, 1) of every SplitMix64 stream in ``keys``."""
    z = keys + np.uint64((int(GAMMA) * (step + 1)) % 2**64)
    z ^= z >> _S30
    z *= _M1
    z ^= z >> _S27
    z *= _M2
    z ^= z >> _S31
    return (z >> _S11).astype(np.float64) * _TO_UNIT


def next_states(states: np.ndarray, A: np.ndarray, u: np.ndarray,
                support: np.ndarray | None = None) -> np.ndarray:
    """Move each agent by inverse-CDF sampling of its column of A (eq 3).

    Parameters
    ----------
    states : int array (n_runs, n_units)
    A : array (n_runs, m, m), column-stochastic, one broadcast per run
    u : array (n_runs, n_units), uniforms in [0, 1)
    support : int array (m, D), optional
        ``support[j]`` lists every state reachable from j (``AgentModel.support``);
        entries of A outside it must be zero. Sampling costs O(D) per agent instead
        of O(m). Default: every state (dense).
    """
    n_runs, m = A.shape[0], A.shape[-1]
    if support is None:
        support = np.broadcast_to(np.arange(m), (m, m))
    width = support.shape[1]
    # thresholds[r, j, s] = P(next in support[j, :s+1] | now = j), for s < D - 1
    probs = A[:, support, np.arange(m)[:, None]]
    thresholds = np.cumsum(probs[..., :-1], axis=-1).reshape(n_runs * m, width - 1)
    rows = states + (np.arange(n_runs) * m)[:, None]
    if width == 2:
        slot = u >= thresholds[rows, 0]
    else:
        slot = np.count_nonzero(u[..., None] >= thresholds[rows], axis=-1)
    return support.ravel()[states * width + slot].astype(states.dtype)


def counts_of(states: np.ndarray, n_states: int) -> np.ndarray:
    """Counts per state ``(n_runs, m)`` of a state array ``(n_runs, n_units)``."""
    n_runs = states.shape[0]
    flat = states + (np.arange(n_runs) * n_states)[:, None]
    return np.bincount(flat.ravel(), minlength=n_runs * n_states).reshape(n_runs, n_states)


def step_counts(counts: np.ndarray, A: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Aggregate mode: N(t+1)_i = sum_j T_ij with T_.j ~ Multinomial(N_j, A_.j) (eq 10-11).

    ``counts`` is ``(..., m)`` and ``A`` broadcasts to ``(..., m, m)``. The cost is
    independent of the number of agents.
    """
    counts = np.asarray(counts)
    A = np.broadcast_to(A, counts.shape + counts.shape[-1:])
    pvals = np.swapaxes(A, -1, -2)  # pvals[..., j, :] = column j of A
    moved = rng.multinomial(counts, np.clip(pvals, 0.0, 1.0))
    return moved.sum(axis=-2)


def transition_covariance(counts: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Q_ij = Σ_k N_k A_ik (δ_ij − A_jk), the covariance of N(t+1) given N(t) (eq 15)."""
    counts = np.asarray(counts, dtype=float)
    diag = np.einsum("...ik,...k->...i", A, counts)
    return diag[..., None] * np.eye(A.shape[-1]) - np.einsum("...ik,...k,...jk->...ij", A, counts, A)


def moments_one_step(counts: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean A N (eq 13) and covariance Q (eq 15) of the next counts."""
    return np.einsum("...ik,...k->...i", A, np.asarray(counts, dtype=float)), transition_covariance(counts, A)
