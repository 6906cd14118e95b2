"""The compiled phase step (``pip install '.[fast]'``) gives the bits of the NumPy one.

The roots are those real steps pose: bundles heated and cooled at random (dither), all
at once, slack and taut, on wires of eight classes, classes that grow with stress, one
class, a constant convection coefficient and per-unit spreads.
"""
from types import SimpleNamespace

import numpy as np
import pytest

from smamuscle import catalog, montecarlo
from smamuscle.physics import sma
from smamuscle.physics.wire import Variability, WireParams

compiled = pytest.importorskip("smamuscle.physics.compiled", exc_type=ImportError)

WIRES = {
    "eight classes": WireParams(),
    "classes that grow with stress": WireParams().replace(transition_spread_low_growth_K_Pa=2e-8,
                                                          transition_spread_high_growth_K_Pa=5e-8),
    "one class": WireParams().replace(transition_spread_low_K=0.0, transition_spread_high_K=0.0, width_spread_K=0.0),
    "constant convection": WireParams().replace(convection_W_m2K=150.0),
    "per-unit spread": WireParams().with_variability(np.random.default_rng(4), (24, 40), Variability()),
}


def _problems(params, monkeypatch):
    """The heating tests and roots of 400 steps of 24 x 40 wires: dithered, then all heated,
    all cooled."""
    tests, roots = [], []

    def heating(*args):
        tests.append(args)
        return sma._heating_numpy(*args)

    def phase_root(a):
        roots.append(a)
        return sma._phase_root_numpy(a)
    monkeypatch.setattr(sma, "_kernels", lambda: SimpleNamespace(heating=heating, phase_root=phase_root))
    rng = np.random.default_rng(7)
    state = sma.initial_state(params, (24, 40), 0.5)
    for i in range(400):
        duty = (0.5, 1.0, 0.0, 0.3)[i // 100]
        current = np.where(rng.random((24, 40)) < duty, 0.25, 0.0)
        strain = 0.033 + 0.004 * rng.standard_normal((24, 40))         # some wires slack as they contract
        state, _ = sma.step(params, state, current, strain, 0.005)
    return tests, roots


@pytest.mark.parametrize("name", WIRES)
def test_the_compiled_phase_step_gives_the_numpy_bits(name, monkeypatch):
    tests, roots = _problems(WIRES[name], monkeypatch)
    assert len(roots) > 300 and sum(a.sig.size for a in roots) > 10_000
    assert 0.1 < np.mean(np.concatenate([a.heating for a in roots])) < 0.9           # both ways
    if name == "classes that grow with stress":
        assert all(a.offset_rate is not None for a in roots)
    for args in tests:
        assert np.array_equal(sma._heating_numpy(*args), compiled.heating(*args))
    for a in roots:
        _assert_same_bits(sma._phase_root_numpy(a), compiled.phase_root(a))


def _assert_same_bits(numpy_result, compiled_result):
    for got, want in zip(compiled_result, numpy_result):
        assert got.shape == want.shape and np.array_equal(got.view(np.uint64), want.view(np.uint64))


@pytest.mark.parametrize("steps", [1, 2, 3])
def test_a_root_out_of_newton_steps_ends_alike(steps, monkeypatch):
    """Most roots need 3-4 steps: fewer leave them where both paths stop alike."""
    _, roots = _problems(WIRES["classes that grow with stress"], monkeypatch)
    monkeypatch.setattr(sma, "ROOT_STEPS", steps)
    for a in roots[::10]:
        _assert_same_bits(sma._phase_root_numpy(a), compiled.phase_root(a))


def test_a_wire_gone_to_nan_is_nan_both_ways(monkeypatch):
    _, roots = _problems(WIRES["eight classes"], monkeypatch)
    a = max(roots, key=lambda a: a.sig.size)
    broken = a._replace(sig=np.where(np.arange(a.sig.size) % 7 == 0, np.nan, a.sig),
                        x=np.where(np.arange(a.sig.size)[:, None] % 5 == 1, np.nan, a.x))
    numpy_result, compiled_result = sma._phase_root_numpy(broken), compiled.phase_root(broken)
    assert np.isnan(numpy_result[1]).any()
    for got, want in zip(compiled_result, numpy_result):
        assert np.array_equal(got, want, equal_nan=True)


def test_numba_off_is_numpy_and_a_monte_carlo_is_the_same_either_way(monkeypatch):
    scenario = catalog.load("sma-kalman").with_parameters(n_threads=1)

    def result(numba: str):
        monkeypatch.setenv("SMAMUSCLE_NUMBA", numba)
        sma._kernels.cache_clear()
        try:
            kernels = sma._kernels()
            r = montecarlo.montecarlo(scenario, n_runs=6, seed=2, n_steps=12)
        finally:
            sma._kernels.cache_clear()
        return kernels.phase_root, (r.settling_steps.tolist(), r.rms_errors.tolist(), r.overshoots.tolist(),
                                    repr(r.wear))
    numpy_root, numpy_result = result("0")
    compiled_root, compiled_result = result("1")
    assert numpy_root is sma._phase_root_numpy and compiled_root is compiled.phase_root
    assert numpy_result == compiled_result
