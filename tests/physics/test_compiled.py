"""The compiled phase step (``pip install '.[fast]'``) gives the bits of the NumPy one.

The roots are those real steps pose: bundles heated and cooled at random (dither), all
at once, slack and taut, on wires of eight classes, classes that grow with stress, one
class, a constant convection coefficient and per-unit spreads.
"""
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


def _roots(params, monkeypatch):
    """The root problems of 400 steps of 24 x 40 wires: dithered, then all heated, all cooled."""
    problems = []

    def record(a):
        problems.append(a)
        return sma._phase_root_numpy(a)
    monkeypatch.setattr(sma, "_phase_root", record)
    rng = np.random.default_rng(7)
    state = sma.initial_state(params, (24, 40), 0.5)
    for i in range(400):
        duty = (0.5, 1.0, 0.0, 0.3)[i // 100]
        current = np.where(rng.random((24, 40)) < duty, 0.25, 0.0)
        strain = 0.033 + 0.004 * rng.standard_normal((24, 40))         # some wires slack as they contract
        state, _ = sma.step(params, state, current, strain, 0.005)
    return problems


@pytest.mark.parametrize("name", WIRES)
def test_the_compiled_root_gives_the_numpy_roots_bits(name, monkeypatch):
    problems = _roots(WIRES[name], monkeypatch)
    assert len(problems) > 300 and sum(a.sig.size for a in problems) > 10_000
    if name == "classes that grow with stress":
        assert all(a.offset_rate is not None for a in problems)
    for a in problems:
        m, gap = sma._phase_root_numpy(a)
        m_compiled, gap_compiled = compiled.phase_root(a)
        assert np.array_equal(m, m_compiled) and np.array_equal(gap, gap_compiled)


def test_numba_off_is_numpy_and_a_monte_carlo_is_the_same_either_way(monkeypatch):
    scenario = catalog.load("sma-kalman").with_parameters(n_threads=1)

    def result(numba: str):
        monkeypatch.setenv("SMAMUSCLE_NUMBA", numba)
        sma._root_solver.cache_clear()
        try:
            solver = sma._root_solver()
            r = montecarlo.montecarlo(scenario, n_runs=6, seed=2, n_steps=12)
        finally:
            sma._root_solver.cache_clear()
        return solver, (r.settling_steps.tolist(), r.rms_errors.tolist(), r.overshoots.tolist(), repr(r.wear))
    numpy_solver, numpy_result = result("0")
    compiled_solver, compiled_result = result("1")
    assert numpy_solver is sma._phase_root_numpy and compiled_solver is compiled.phase_root
    assert numpy_result == compiled_result
