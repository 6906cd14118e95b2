"""The exact optimum on the two-state plant: value iteration on the count of contracted units.

With N equal two-state units (eq 22-23) and no sensor noise, the output is N_C itself, so
the ensemble is a fully observed Markov decision process on N_C ∈ {0..N}: a broadcast
u = (p_RC, p_CR) moves it to N_C' = N_C + Bin(N − N_C, p_RC) − Bin(N_C, p_CR). Once N_C is
in the 2 % band, broadcasting nothing keeps it there, so a run settles exactly when it
first enters the band (the settling step is the first of three in-band samples), and the
policy that minimises the expected settling step is the one that minimises the expected
first hitting time of the band:

    V(n) = 0 in the band,   V(n) = 1 + min_u Σ_n' P(n' | n, u) V(n')   elsewhere,

solved by value iteration over a grid of broadcasts: each probability alone on a fine
grid (the other 0), and both together on a coarser one. :func:`evaluate` gives any
deterministic policy's exact expected settling step on the same chain, which is how far
policy 1 is from the optimum without Monte Carlo noise.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .control import expected_output
from .ensemble import log_factorial
from .markov import AgentModel
from .metrics import ROUND_OFF, TOLERANCE

#: the largest ensemble the table is built for: its transitions are (broadcasts, N+1, N+1)
#: (at N = 100 about 600 MB and 17 s to build; the cost grows as N³)
MAX_UNITS = 100


def broadcasts(fine: int, coarse: int) -> np.ndarray:
    """The broadcasts searched ``(A, 2)``: each probability alone on ``fine`` + 1 levels and
    both together on ``coarse`` + 1 levels (duplicates removed)."""
    alone = np.linspace(0.0, 1.0, fine + 1)
    zeros = np.zeros_like(alone)
    grid = np.linspace(0.0, 1.0, coarse + 1)
    both = np.stack(np.meshgrid(grid, grid, indexing="ij"), axis=-1).reshape(-1, 2)
    return np.unique(np.concatenate([np.stack([alone, zeros], 1), np.stack([zeros, alone], 1), both]), axis=0)


def _binomial_pmf(n: np.ndarray, p: np.ndarray, k: np.ndarray) -> np.ndarray:
    """P(Bin(n, p) = k), broadcasting; 0 outside 0..n."""
    n, p, k = np.broadcast_arrays(np.asarray(n, float), np.asarray(p, float), np.asarray(k, float))
    inside = (k >= 0) & (k <= n)
    kk, nn = np.where(inside, k, 0), np.where(inside, n, 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        log = (log_factorial(nn) - log_factorial(kk) - log_factorial(nn - kk)
               + np.where(kk > 0, kk * np.log(p), 0.0) + np.where(nn - kk > 0, (nn - kk) * np.log1p(-p), 0.0))
    return np.where(inside, np.exp(log), 0.0)


def transitions(n_total: int, actions: np.ndarray) -> np.ndarray:
    """P(N_C' | N_C, u) ``(A, N+1, N+1)`` for every broadcast of ``actions``."""
    n = np.arange(n_total + 1)
    j = np.arange(n_total + 1)
    up = _binomial_pmf((n_total - n)[None, :, None], actions[:, 0, None, None], j[None, None, :])    # (A, n, j)
    down = _binomial_pmf(n[None, :, None], actions[:, 1, None, None], j[None, None, :])              # (A, n, k)
    T = np.zeros((len(actions), n_total + 1, n_total + 1))
    for d in range(-n_total, n_total + 1):        # N_C' = n + j − k, j − k = d
        k = np.arange(max(0, -d), min(n_total, n_total - d) + 1)
        mass = (up[:, :, k + d] * down[:, :, k]).sum(axis=-1)                                       # (A, n)
        target = n + d
        valid = (target >= 0) & (target <= n_total)
        T[:, n[valid], target[valid]] += mass[:, valid]
    return T


def in_band(n_total: int, y_ref: float) -> np.ndarray:
    """Counts N_C whose output lies within 2 % of y_ref (the metrics' band)."""
    n = np.arange(n_total + 1)
    return np.abs(n - y_ref) <= TOLERANCE * abs(y_ref) + ROUND_OFF


@dataclass(frozen=True)
class Solution:
    """The optimal expected settling step ``value[n]`` from each N_C and its broadcast."""

    value: np.ndarray           # (N+1,)
    action: np.ndarray          # (N+1, 2)
    iterations: int


@functools.lru_cache(maxsize=16)
def solve(n_total: int, y_ref: float, fine: int = 200, coarse: int = 20, tolerance: float = 1e-11) -> Solution:
    """Value iteration to a change below ``tolerance`` (the Bellman residual)."""
    if not 1 <= n_total <= MAX_UNITS:
        raise ValueError(f"the exact optimum is built for 1 to {MAX_UNITS} units, got {n_total}")
    band = in_band(n_total, y_ref)
    if not band.any():
        raise ValueError(f"no count of units lies within 2 % of y_ref={y_ref:g}: nothing can settle")
    actions = broadcasts(fine, coarse)
    T = transitions(n_total, actions)
    value, change, iterations = np.where(band, 0.0, float(n_total)), np.inf, 0
    while change >= tolerance:                                     # a contraction: it converges
        new = np.where(band, 0.0, (1.0 + T @ value).min(axis=0))
        change, value, iterations = np.max(np.abs(new - value)), new, iterations + 1
    q = 1.0 + T @ value
    best = np.where(band, _index_of(actions, (0.0, 0.0)), np.argmin(q, axis=0))
    return Solution(value, actions[best], iterations)


def _index_of(actions: np.ndarray, action) -> int:
    return int(np.flatnonzero(np.all(actions == np.asarray(action), axis=1))[0])


def evaluate(n_total: int, y_ref: float, policy) -> np.ndarray:
    """The exact expected settling step from each N_C of a deterministic ``policy``
    (N_C ``(N+1,)`` → broadcasts ``(N+1, 2)``), which broadcasts nothing in the band."""
    n = np.arange(n_total + 1)
    actions = np.asarray(policy(n), dtype=float)
    band = in_band(n_total, y_ref)
    T = np.stack([transitions(n_total, actions[i:i + 1])[0, i] for i in n])        # row i: from N_C = i
    out = ~band
    value = np.zeros(n_total + 1)
    value[out] = np.linalg.solve(np.eye(out.sum()) - T[np.ix_(out, out)], np.ones(out.sum()))
    return value


@dataclass(frozen=True)
class ExactOptimum:
    """The optimal policy of :func:`solve` for a two-state ``model`` of ``n_total`` units:
    the broadcast of the table at the estimated N_C (rounded)."""

    model: AgentModel
    n_total: int
    fine: int = 200
    coarse: int = 20

    def __post_init__(self):
        if self.model.n_states != 2 or self.model.parameter_names != ("p_RC", "p_CR"):
            raise ValueError("the exact optimum needs the two-state model (R, C; p_RC, p_CR)")
        if tuple(self.model.force_row) != (0.0, 1.0):
            raise ValueError("the exact optimum needs unit forces (force row (0, 1)): the output is N_C")

    def solution(self, y_ref: float) -> Solution:
        return solve(self.n_total, float(y_ref), self.fine, self.coarse)

    def choose(self, counts: np.ndarray, y_ref: np.ndarray) -> np.ndarray:
        y_ref = np.asarray(y_ref, dtype=float)
        n_c = np.clip(np.rint(counts[:, 1]).astype(int), 0, self.n_total)
        out = np.empty((len(n_c), 2))
        for value in np.unique(y_ref):
            rows = y_ref == value
            out[rows] = self.solution(value).action[n_c[rows]]
        return out

    def predicted_output(self, counts: np.ndarray, broadcast: np.ndarray) -> np.ndarray:
        return expected_output(self.model, np.asarray(self.model.force_row), counts, broadcast)
