"""The compiled wire step and driver (``pip install '.[fast]'``) give the bits of the
NumPy ones.

The steps are those real steps pose: bundles heated and cooled at random (dither), all
at once, slack and taut, on wires of eight classes, classes that grow with stress, one
class, a constant convection coefficient and per-unit spreads (per wire, and per unit
shared by every run).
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
    "per-unit spread shared by the runs": WireParams().with_variability(np.random.default_rng(5), (40,),
                                                                        Variability()),
}


def _problems(params, monkeypatch):
    """The wire steps, their phase steps and the driver's currents of 400 steps of 24 x 40
    wires, as posed (copies of their arguments): dithered, then all heated, all cooled."""
    steps, transforms, drivers, detwins = [], [], [], []

    def record(calls, numpy_step):
        def step(*args):
            calls.append(_copies(args))
            return numpy_step(*args)
        return step
    monkeypatch.setattr(sma, "_kernels", lambda: SimpleNamespace(step=record(steps, sma._step_numpy),
                                                                 driver=record(drivers, sma._driver_numpy)))
    monkeypatch.setattr(sma, "_transform_numpy", record(transforms, sma._transform_numpy))
    monkeypatch.setattr(sma, "_detwin_numpy", record(detwins, sma._detwin_numpy))
    rng = np.random.default_rng(7)
    state = sma.initial_state(params, (24, 40), 0.5)
    for i in range(400):
        duty = (0.5, 1.0, 0.0, 0.3)[i // 100]
        limit = np.where(rng.random((24, 40)) < duty, 0.25, 0.0)
        current = sma.driver_current_A(params, state.temperature_K, state.martensite_fraction, 363.15, limit, 0.1,
                                       0.005)
        strain = 0.033 + 0.004 * rng.standard_normal((24, 40))         # some wires slack as they contract
        state, _ = sma.step(params, state, current, strain, 0.005)
    monkeypatch.undo()                                             # the kernels themselves again
    assert sum(a[1].size for a in detwins) > 1000                 # the steps orient martensite
    return steps, transforms, drivers


def _copies(args) -> tuple:
    """``args`` with a copy of each array (a kernel changes some in place)."""
    return tuple(np.array(a) if isinstance(a, np.ndarray) else a for a in args)


def _both_ways(numpy_kernel, compiled_kernel, args):
    """What ``numpy_kernel`` and ``compiled_kernel`` return, and leave in their array
    arguments, from copies of ``args``."""
    results = []
    for kernel in (numpy_kernel, compiled_kernel):
        mine = _copies(args)
        returned = kernel(*mine)
        results.append((returned, mine))
    return results


def _assert_same_bits(numpy_result, compiled_result, equal_nan=False):
    for got, want in zip(_arrays(compiled_result), _arrays(numpy_result), strict=True):
        assert got.shape == want.shape and got.dtype == want.dtype
        if got.dtype != np.float64:
            assert np.array_equal(got, want)
        else:
            assert np.array_equal(got, want, equal_nan=True) if equal_nan else \
                np.array_equal(got.view(np.uint64), want.view(np.uint64))


def _arrays(result) -> list:
    """The arrays of a kernel's result or arguments, None (class fractions not kept) as an array."""
    if isinstance(result, np.ndarray):
        return [result]
    if isinstance(result, tuple | list):
        return [a for part in result for a in _arrays(part)]
    return [np.array(True)] if result is None else []            # params, coefficients, scalars


@pytest.mark.parametrize("name", WIRES)
def test_the_compiled_step_and_driver_give_the_numpy_bits(name, monkeypatch):
    params = WIRES[name]
    steps, transforms, drivers = _problems(params, monkeypatch)
    constant = params.convection_W_m2K is not None                  # NumPy's: the compiled ones are for h(T)
    assert len(steps) == 400 and len(drivers) == (0 if constant else 400) and len(transforms) > 300
    assert sum(a[3].size for a in transforms) > 10_000
    heated = [np.greater(a[4].reshape(-1)[a[3]], 0.0) for a in transforms]      # z_A > 0: may revert
    assert 0.1 < np.mean(np.concatenate(heated)) < 0.9                           # both ways
    for args in transforms:
        _assert_same_bits(*_both_ways(sma._transform_numpy, compiled.transform, args))
    for args in steps:
        numpy_result, compiled_result = _both_ways(sma._step_numpy, compiled.step, args)
        assert compiled_result[0] is not None
        _assert_same_bits(numpy_result, compiled_result)
    held = 0                                                       # wires the driver holds at 90 °C
    for args in drivers:
        numpy_current, compiled_current = _both_ways(sma._driver_numpy, compiled.driver, args)
        assert compiled_current[0] is not None
        _assert_same_bits(numpy_current, compiled_current)
        held += np.sum((compiled_current[0] > 0.0) & (compiled_current[0] < 0.25))
    assert constant or held > 10_000                               # (a constant h: a closed-form driver)


def test_a_wire_colder_than_the_air_or_a_long_step_is_left_to_numpy(monkeypatch):
    """np.power and np.expm1 (SIMD in NumPy) give other bits than the compiled code's libm:
    a step that needs them is NumPy's, whole."""
    params = WIRES["eight classes"]
    state = sma.initial_state(params, (3, 4), 0.5)
    colder = sma.SMAState(state.temperature_K - np.array([0.0, 0.0, 0.0, 1.0]), state.martensite_fraction,
                          state.detwinned_fraction)
    for wires, dt_s in ((colder, 0.005), (state, 2.0)):
        c, k = sma._coefficients(params, dt_s), sma._kinetics(params)
        args = (c, k, *(np.array(a) for a in (wires.temperature_K, wires.martensite_fraction,
                                               wires.detwinned_fraction)), None, 0.2, 0.035)
        assert compiled.step(*args) is None
        driver = sma._driver_coefficients(params, 363.15, 0.1, dt_s)
        assert compiled.driver(params, driver, wires.temperature_K, wires.martensite_fraction, 0.2) is None
        monkeypatch.delenv("SMAMUSCLE_NUMBA", raising=False)
        sma._kernels.cache_clear()
        try:
            assert sma._kernels().step is compiled.step
            new, _ = sma.step(params, wires, 0.2, 0.035, dt_s)
        finally:
            sma._kernels.cache_clear()
        _assert_same_bits(sma._step_numpy(*args)[:3], (new.temperature_K, new.martensite_fraction,
                                                         new.detwinned_fraction))


@pytest.mark.parametrize("steps", [1, 2, 3])
def test_a_root_out_of_newton_steps_ends_alike(steps, monkeypatch):
    """Most roots need 3-4 steps: fewer leave them where both paths stop alike."""
    _, transforms, _ = _problems(WIRES["classes that grow with stress"], monkeypatch)
    monkeypatch.setattr(sma, "ROOT_STEPS", steps)
    for args in transforms[::10]:
        _assert_same_bits(*_both_ways(sma._transform_numpy, compiled.transform, args))


def test_a_wire_gone_to_nan_is_nan_both_ways(monkeypatch):
    steps, transforms, _ = _problems(WIRES["eight classes"], monkeypatch)
    args = list(max(transforms, key=lambda a: a[3].size))
    flat = np.arange(args[9].size).reshape(args[9].shape)
    args[9] = np.where(flat % 7 == 0, np.nan, args[9])              # σ*
    args[4] = np.where(flat % 5 == 1, np.nan, args[4])              # z_A
    numpy_result, compiled_result = _both_ways(sma._transform_numpy, compiled.transform, tuple(args))
    assert np.isnan(numpy_result[1][6]).any()                      # ξ
    _assert_same_bits(numpy_result, compiled_result, equal_nan=True)
    args = list(steps[150])
    args[2] = np.where(np.arange(args[2].size).reshape(args[2].shape) % 9 == 0, np.nan, args[2])   # T
    numpy_result, compiled_result = _both_ways(sma._step_numpy, compiled.step, tuple(args))
    assert np.isnan(numpy_result[0][0]).any()
    _assert_same_bits(numpy_result, compiled_result, equal_nan=True)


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
        return kernels.step, (r.settling_steps.tolist(), r.rms_errors.tolist(), r.overshoots.tolist(),
                                    repr(r.wear))
    numpy_root, numpy_result = result("0")
    compiled_root, compiled_result = result("1")
    assert numpy_root is sma._step_numpy and compiled_root is compiled.step
    assert numpy_result == compiled_result


def test_one_control_step_loads_every_compiled_kernel():
    """The single-run benchmarks warm up with one control step (smamuscle.bench._timed_warm):
    in a fresh interpreter, it loads every kernel, the phase step's included, whether or not
    a wire transforms in that step (numba compiles a kernel's callees with it)."""
    import subprocess
    import sys

    probe = ("from smamuscle import catalog; from smamuscle.simulate import simulate; "
             "from smamuscle.physics import compiled; "
             "simulate(catalog.load('sma-kalman'), seed=0, n_steps=1); "
             "print([len(getattr(compiled, k).signatures) "
             "for k in ('_prologue', '_transform', '_epilogue', '_driver')])")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[1, 1, 1, 1]"
