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
  to the next states as one multinomial draw (eq 10-11), as conditional binomials drawn
  by an exact vectorised sampler (inversion, or BTRS) from one SplitMix64 stream per
  run, column and split. Its cost is independent of N, every run of a batch is drawn in
  the same NumPy operations, and a run's counts never depend on the batch.
"""
from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import overload

import numpy as np

GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = (np.uint64(s) for s in (30, 27, 31, 11))
_TO_UNIT = 2.0 ** -53


class RunSeeds(Sequence[np.random.SeedSequence]):
    """The seed of each run index k of campaign seed ``seed``: ``SeedSequence(seed, spawn_key=(k,))``,
    made when read (a Monte Carlo of 10,000 runs needs only their stream keys, which
    :func:`stream_keys` computes from ``entropy`` and ``spawn_keys``)."""

    def __init__(self, seed: int, runs: Iterable[int] | np.ndarray):
        self.entropy = int(seed)
        self.runs = tuple(int(k) for k in runs)

    def __len__(self) -> int:
        return len(self.runs)

    @overload
    def __getitem__(self, i: int) -> np.random.SeedSequence: ...

    @overload
    def __getitem__(self, i: slice) -> RunSeeds: ...

    def __getitem__(self, i):
        if isinstance(i, slice):
            return RunSeeds(self.entropy, self.runs[i])
        return np.random.SeedSequence(self.entropy, spawn_key=(self.runs[i],))

    @property
    def spawn_keys(self) -> list[tuple[int, ...]]:
        return [(k,) for k in self.runs]


def stream_keys(run_seeds: Sequence[np.random.SeedSequence], n_streams: int,
                subsystem: int | None = None) -> np.ndarray:
    """64-bit stream keys ``(n_runs, n_streams)``, one per agent: ``generate_state`` of each
    run's seed, or of its child ``subsystem`` (``SeedSequence(entropy, spawn_key + (subsystem,))``).

    Runs of one integer entropy whose spawn keys are small integers of one length (every
    run of a campaign) take NumPy's SeedSequence algorithm vectorised over the runs:
    the same words, without a Python object per run."""
    extra = () if subsystem is None else (subsystem,)
    entropies: list[object]
    if isinstance(run_seeds, RunSeeds):                 # no object per run
        entropies, keys = [run_seeds.entropy], [k + extra for k in run_seeds.spawn_keys]
    else:
        usual = all(isinstance(seq.entropy, int) and seq.pool_size == _POOL for seq in run_seeds)
        entropies = [seq.entropy for seq in run_seeds] if usual else [None, None]
        keys = [tuple(seq.spawn_key) + extra for seq in run_seeds]
    entropy = entropies[0] if len(set(entropies)) == 1 else None
    if isinstance(entropy, int) and entropy >= 0 and len({len(k) for k in keys}) == 1:
        spawn = np.array(keys, dtype=object).reshape(len(keys), -1)
        if spawn.size and (spawn < 2**32).all() and (spawn >= 0).all():
            return _seed_sequence_keys(entropy, spawn.astype(np.uint32), n_streams)
    children = run_seeds if subsystem is None else [
        np.random.SeedSequence(seq.entropy, spawn_key=tuple(seq.spawn_key) + extra, pool_size=seq.pool_size)
        for seq in run_seeds]
    return np.stack([seq.generate_state(n_streams, dtype=np.uint64) for seq in children])


# NumPy's SeedSequence (numpy/random/bit_generator.pyx, after O'Neill's seed_seq): its pool of
# four 32-bit words from the entropy and the spawn key, then the words it generates from it
_POOL, _INIT_A, _MULT_A, _INIT_B, _MULT_B = 4, 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R, _XSHIFT = np.uint32(0xCA01F9DD), np.uint32(0x4973F715), np.uint32(16)


def _words(n: int) -> list[int]:
    """An integer as little-endian 32-bit words (0 is one word), as SeedSequence coerces it."""
    words = [n & 0xFFFFFFFF]
    while n >> 32:
        n >>= 32
        words.append(n & 0xFFFFFFFF)
    return words


def _seed_sequence_keys(entropy: int, spawn: np.ndarray, n_streams: int) -> np.ndarray:
    """``SeedSequence(entropy, spawn_key=row).generate_state(n_streams, uint64)`` for every row
    of ``spawn`` ``(n_runs, L)`` (uint32 words), vectorised over the rows."""
    n_runs = spawn.shape[0]
    run_words = _words(entropy)
    run_words += [0] * max(0, _POOL - len(run_words))          # padded when there is a spawn key
    data = [np.full(n_runs, w, dtype=np.uint32) for w in run_words] + list(spawn.T)
    hash_const = _INIT_A

    def hashmix(value):
        nonlocal hash_const
        value = value ^ np.uint32(hash_const)
        hash_const = (hash_const * _MULT_A) & 0xFFFFFFFF
        value = value * np.uint32(hash_const)
        return value ^ (value >> _XSHIFT)

    def mix(x, y):
        result = _MIX_L * x - _MIX_R * y
        return result ^ (result >> _XSHIFT)

    pool = [hashmix(data[i]) for i in range(_POOL)]
    for i_src in range(_POOL):
        for i_dst in range(_POOL):
            if i_src != i_dst:
                pool[i_dst] = mix(pool[i_dst], hashmix(pool[i_src]))
    for value in data[_POOL:]:
        for i_dst in range(_POOL):
            pool[i_dst] = mix(pool[i_dst], hashmix(value))
    n_words = 2 * n_streams                  # word i: pool[i mod 4], hashed with INIT_B·MULT_B^i, ^(i+1)
    multipliers = np.full(n_words + 1, _MULT_B, dtype=np.uint32)
    multipliers[0] = _INIT_B
    word_hash = np.cumprod(multipliers, dtype=np.uint32)                   # INIT_B·MULT_B^i mod 2^32
    pool_words = np.stack(pool, axis=1)[:, np.arange(n_words) % _POOL]      # (n_runs, n_words)
    value = (pool_words ^ word_hash[:-1]) * word_hash[1:]
    state = value ^ (value >> _XSHIFT)
    return np.ascontiguousarray(state, dtype="<u4").view("<u8").astype(np.uint64)


def uniforms(keys: np.ndarray, step: int) -> np.ndarray:
    """The ``step``-th uniform in [0, 1) of every SplitMix64 stream in ``keys``."""
    z = keys + np.uint64((int(GAMMA) * (step + 1)) % 2**64)
    shifted = np.empty_like(z)                 # one scratch array: the mix is memory-bound
    for shift, multiplier in ((_S30, _M1), (_S27, _M2), (_S31, None)):
        np.right_shift(z, shift, out=shifted)
        z ^= shifted
        if multiplier is not None:
            z *= multiplier
    np.right_shift(z, _S11, out=z)
    u = z.astype(np.float64)
    u *= _TO_UNIT
    return u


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


#: below this many agents in a batch, one thread moves them all (a hand-off costs more)
THREADED_AGENTS = 1 << 17


@functools.cache
def _pool(n_threads: int) -> ThreadPoolExecutor:
    return ThreadPoolExecutor(n_threads, thread_name_prefix="smamuscle-agents")


def advance_agents(states: np.ndarray, keys: np.ndarray, step: int, A: np.ndarray, n_states: int,
                   support: np.ndarray | None = None, n_threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """One period of per-agent mode: the new states and their counts ``(n_runs, m)``.

    Large batches are split along the agent axis into ``n_threads`` slices moved in
    parallel (NumPy releases the GIL); every operation is per agent, so the result is the
    same bit for bit on any number of threads."""
    def move(part):
        moved = next_states(states[:, part], A, uniforms(keys[:, part], step), support)
        return moved, counts_of(moved, n_states)

    n_units = states.shape[1]
    if n_threads <= 1 or states.size < THREADED_AGENTS:
        return move(slice(None))
    edges = np.linspace(0, n_units, n_threads + 1).astype(int)
    parts = list(_pool(n_threads).map(move, [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]))
    return np.concatenate([p[0] for p in parts], axis=1), np.sum([p[1] for p in parts], axis=0)


def counts_of(states: np.ndarray, n_states: int) -> np.ndarray:
    """Counts per state ``(n_runs, m)`` of a state array ``(n_runs, n_units)``."""
    n_runs = states.shape[0]
    flat = states + (np.arange(n_runs) * n_states)[:, None]
    return np.bincount(flat.ravel(), minlength=n_runs * n_states).reshape(n_runs, n_states)


#: uniforms a stream may use per period (two per rejection attempt: at most 64 attempts,
#: which BTRS, accepting ≥ 0.75 of its attempts, exceeds with probability < 1e-37)
UNIFORMS_PER_PERIOD = 128
#: below this mean, a binomial is drawn by inversion (sequential search), above by BTRS
INVERSION_MEAN = 10.0
_LOG_FACTORIAL_TABLE = np.array([0.0, 0.0, 0.6931471805599453, 1.791759469228055, 3.1780538303479458,
                                 4.787491742782046, 6.579251212010101, 8.525161361065415, 10.60460290274525,
                                 12.801827480081469])


def log_factorial(k: np.ndarray) -> np.ndarray:
    """log k! for integer-valued ``k`` ≥ 0: a table below 10, else Stirling's series to
    the k⁻⁵ term (relative error < 1e-11 for k ≥ 10)."""
    k = np.asarray(k, dtype=float)
    small = k < 10
    x = np.where(small, 10.0, k) + 1.0
    series = (x - 0.5) * np.log(x) - x + 0.5 * np.log(2 * np.pi) + 1 / (12 * x) - 1 / (360 * x ** 3) \
        + 1 / (1260 * x ** 5)
    return np.where(small, _LOG_FACTORIAL_TABLE[np.where(small, k, 0).astype(int)], series)


def binomial(n: np.ndarray, p: np.ndarray, keys: np.ndarray, step: int) -> np.ndarray:
    """Binomial(n, p) draws, elementwise, each from its own SplitMix64 stream in ``keys``
    (the uniforms of period ``step`` only), so a draw never depends on the others in the
    batch. Inversion below a mean of :data:`INVERSION_MEAN`, else BTRS (Hörmann 1993,
    "The generation of binomial random variates"), on min(p, 1 − p)."""
    n, p = np.asarray(n, dtype=np.int64), np.clip(np.asarray(p, dtype=float), 0.0, 1.0)
    flip = p > 0.5
    q = np.where(flip, 1.0 - p, p)
    out = np.zeros(n.shape, dtype=np.int64)
    random = (n > 0) & (q > 0)                            # the others are 0 (then n − 0 if flipped)
    small = random & (n * q < INVERSION_MEAN)
    first = step * UNIFORMS_PER_PERIOD
    if small.any():
        out[small] = _inversion(n[small], q[small], keys[small], first)
    large = random & ~small
    if large.any():
        out[large] = _btrs(n[large], q[large], keys[large], first)
    return np.where(flip, n - out, out)


def _inversion(n, p, keys, first):
    """Sequential search of the CDF from 0 (mean n·p < 10: a few dozen terms at most), on
    the draws still searching only."""
    u = uniforms(keys, first)
    k = np.zeros(n.shape, dtype=np.int64)
    pmf = np.exp(n * np.log1p(-p))                        # P(0) = (1 − p)^n
    cdf, ratio = pmf.copy(), p / (1.0 - p)
    live = np.flatnonzero((u > cdf) & (k < n))
    while live.size:
        k[live] += 1
        pmf[live] *= (n[live] - k[live] + 1) / k[live] * ratio[live]
        cdf[live] += pmf[live]
        live = live[(u[live] > cdf[live]) & (k[live] < n[live]) & (pmf[live] > 0)]
    return k


def _btrs(n, p, keys, first):
    """BTRS: transformed rejection with squeeze, for n·p ≥ 10 and p ≤ 0.5."""
    spq = np.sqrt(n * p * (1 - p))
    b = 1.15 + 2.53 * spq
    a = -0.0873 + 0.0248 * b + 0.01 * p
    c = n * p + 0.5
    v_r = 0.92 - 4.2 / b
    alpha = (2.83 + 5.1 / b) * spq
    lpq = np.log(p / (1 - p))
    mode = np.floor((n + 1) * p)
    h = log_factorial(mode) + log_factorial(n - mode)
    out = np.full(n.shape, -1, dtype=np.int64)
    for attempt in range(UNIFORMS_PER_PERIOD // 2):
        pending = out < 0
        if not pending.any():
            break
        u = uniforms(keys, first + 2 * attempt) - 0.5
        v = uniforms(keys, first + 2 * attempt + 1)
        us = 0.5 - np.abs(u)
        k = np.floor((2 * a / us + b) * u + c)
        inside = (k >= 0) & (k <= n)
        quick = inside & (us >= 0.07) & (v <= v_r)
        kk = np.clip(k, 0, n)
        log_v = np.log(v * alpha / (a / (us * us) + b))
        accept = quick | (inside & (log_v <= h - log_factorial(kk) - log_factorial(n - kk) + (kk - mode) * lpq))
        out = np.where(pending & accept, kk.astype(np.int64), out)
    if np.any(out < 0):
        raise RuntimeError(f"binomial sampling rejected {UNIFORMS_PER_PERIOD // 2} times in a row "
                           "(probability < 1e-37): a broken stream")
    return out


def step_counts(counts: np.ndarray, A: np.ndarray, keys: np.ndarray, step: int,
                support: np.ndarray) -> np.ndarray:
    """Aggregate mode: N(t+1)_i = Σ_j T_ij with T_.j ~ Multinomial(N_j, A_.j) (eq 10-11),
    each multinomial as conditional binomials along ``support[j]`` (the stay first, kept
    as the remainder), vectorised over the runs.

    ``counts`` ``(n_runs, m)``, ``A`` ``(n_runs, m, m)``, ``keys`` ``(n_runs, m, D − 1)``:
    one stream per run, column and split, so a run's counts never depend on the batch.
    The cost is independent of the number of agents.
    """
    n_runs, m = counts.shape
    columns = np.arange(m)
    remaining = counts.astype(np.int64)
    left = np.ones((n_runs, m))                          # probability not yet assigned in each column
    moved = np.zeros((n_runs, m), dtype=np.int64)
    for s in range(1, support.shape[1]):
        destination = support[:, s]
        fresh = destination != support[:, s - 1]          # padding repeats the last state
        p = A[:, destination, columns]
        share = np.divide(p, left, out=np.zeros_like(p), where=left > 1e-300)
        draw = binomial(remaining, np.where(fresh, np.minimum(share, 1.0), 0.0), keys[..., s - 1], step)
        np.add.at(moved.T, destination, draw.T)  # into destination, from each column (of each run)
        remaining -= draw
        left = left - np.where(fresh, p, 0.0)
    np.add.at(moved.T, support[:, 0], remaining.T)
    return moved


def transition_covariance(counts: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Q_ij = Σ_k N_k A_ik (δ_ij − A_jk), the covariance of N(t+1) given N(t) (eq 15)."""
    counts = np.asarray(counts, dtype=float)
    diag = np.einsum("...ik,...k->...i", A, counts)
    return diag[..., None] * np.eye(A.shape[-1]) - np.einsum("...ik,...k,...jk->...ij", A, counts, A)


def moments_one_step(counts: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean A N (eq 13) and covariance Q (eq 15) of the next counts."""
    return np.einsum("...ik,...k->...i", A, np.asarray(counts, dtype=float)), transition_covariance(counts, A)
