"""Known answers for the per-agent SplitMix64 streams (Steele, Lea & Flood 2014).

The published first outputs of the reference generator ``splitmix64.c`` seeded with 0
pin the mixer and the stream layout: the t-th draw of the stream with key k is
``mix(k + (t + 1) * 0x9E3779B97F4A7C15)``, its top 53 bits a uniform in [0, 1).
"""
import numpy as np
import pytest

from smamuscle import ensemble

SEED_ZERO = (0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F, 0xF88BB8A8724C81EC,
             0x1B39896A51A8749B)
MASK = 2**64 - 1


def reference_splitmix64(state: int, n: int) -> list[int]:
    """The reference algorithm, in plain Python integers."""
    out = []
    for _ in range(n):
        state = (state + 0x9E3779B97F4A7C15) & MASK
        z = state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        out.append(z ^ (z >> 31))
    return out


def test_seed_zero_gives_the_published_outputs():
    assert reference_splitmix64(0, 5) == list(SEED_ZERO)
    keys = np.zeros((1, 1), dtype=np.uint64)
    for t, word in enumerate(SEED_ZERO):
        assert ensemble.uniforms(keys, t)[0, 0] == (word >> 11) * 2.0 ** -53


def test_every_key_follows_the_reference_stream():
    keys = np.array([[1, 0x0123456789ABCDEF, MASK, 2**63]], dtype=np.uint64)
    for k, key in enumerate(keys[0]):
        words = reference_splitmix64(int(key), 40)
        got = [ensemble.uniforms(keys, t)[0, k] for t in range(40)]
        assert got == [(w >> 11) * 2.0 ** -53 for w in words]


@pytest.mark.parametrize("seed", [0, 7, 2**32 - 1, 2**32 + 5, 2**70 + 3])
@pytest.mark.parametrize("subsystem", [None, 0, 3])
def test_stream_keys_are_numpys_seed_sequence_words_vectorised(seed, subsystem):
    """The vectorised SeedSequence gives generate_state's words exactly (and falls back to it
    for keys it does not cover: a run index of 2^32 or more)."""
    from smamuscle.plant import run_seeds, subsystem_seeds
    seeds = run_seeds(seed, [0, 1, 2, 99_999, 2**32 - 1])
    for n_streams in (1, 2, 3, 50, 129):
        reference = np.stack([(s if subsystem is None else subsystem_seeds([s], subsystem)[0])
                              .generate_state(n_streams, dtype=np.uint64) for s in seeds])
        np.testing.assert_array_equal(ensemble.stream_keys(seeds, n_streams, subsystem), reference)
    large = run_seeds(seed, [2**32, 3])                  # two-word spawn keys: the per-seed path
    np.testing.assert_array_equal(ensemble.stream_keys(large, 4), np.stack([s.generate_state(4, np.uint64)
                                                                           for s in large]))


def test_stream_keys_of_other_seed_sequences_are_theirs():
    """List entropy and another pool size take NumPy's own path (no vectorised shortcut)."""
    seeds = [np.random.SeedSequence([1, 2, 3]), np.random.SeedSequence(5, pool_size=8)]
    for subsystem in (None, 2):
        expected = [s if subsystem is None else np.random.SeedSequence(
            s.entropy, spawn_key=s.spawn_key + (subsystem,), pool_size=s.pool_size) for s in seeds]
        np.testing.assert_array_equal(ensemble.stream_keys(seeds, 3, subsystem),
                                      np.stack([s.generate_state(3, np.uint64) for s in expected]))
