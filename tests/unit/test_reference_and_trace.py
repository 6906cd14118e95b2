import numpy as np
import pytest

from smamuscle import catalog, reference
from smamuscle.simulate import simulate
from smamuscle.trace import Trace


def test_reference_profiles():
    np.testing.assert_array_equal(reference.Constant(3).values(4), [3, 3, 3, 3])
    np.testing.assert_array_equal(reference.Steps((0, 2, 3), (1.0, 5.0, 2.0)).values(5), [1, 1, 5, 2, 2])
    np.testing.assert_array_equal(reference.staircase(10, 5, 3, 2).values(7), [10, 10, 15, 15, 20, 20, 20])
    np.testing.assert_allclose(reference.Ramp(0, 10, 4).values(6), [0, 2.5, 5, 7.5, 10, 10])
    np.testing.assert_allclose(reference.Sine(5, 2, 4).values(5), [5, 7, 5, 3, 5], atol=1e-12)
    with pytest.raises(ValueError, match="starts"):
        reference.Steps((1, 2), (1.0, 2.0))


def test_trace_round_trips_through_a_file(tmp_path):
    trace = simulate(catalog.load("paper-kalman"), seed=4, runs=range(3), n_steps=12)
    trace.save(tmp_path / "t.npz")
    back = Trace.load(tmp_path / "t.npz")
    for name in ("y", "y_ref", "counts", "estimates", "covariances", "broadcast", "estimated_output", "prediction"):
        np.testing.assert_array_equal(getattr(back, name), getattr(trace, name))
    assert back.metadata == trace.metadata
    one = trace.run(1)
    np.testing.assert_array_equal(one.y[:, 0], trace.y[:, 1])
    assert one.metadata["runs"] == [1]
