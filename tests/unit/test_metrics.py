import numpy as np
import pytest

from smamuscle import metrics


def test_settling_step_needs_three_consecutive_in_band():
    y_ref = np.full(8, 30.0)
    y = np.array([[0, 29.5, 30.6, 31, 29.4, 30.6, 30.0, 30], [0, 30, 30, 20, 30, 30, 25, 30]]).T
    np.testing.assert_array_equal(metrics.settling_step(y, y_ref), [4, -1])


def test_band_is_two_percent_inclusive():
    y_ref = np.full(3, 50.0)
    np.testing.assert_array_equal(metrics.settling_step(np.array([[49.0], [51.0], [50.0]]), y_ref), [0])
    np.testing.assert_array_equal(metrics.settling_step(np.array([[48.9], [51.0], [50.0]]), y_ref), [-1])


def test_overshoot_iae_rms():
    y_ref = np.full(4, 10.0)
    y = np.array([[0.0], [12.0], [11.0], [10.0]])
    np.testing.assert_allclose(metrics.overshoot(y, y_ref), [0.2])
    np.testing.assert_allclose(metrics.integrated_absolute_error(y, y_ref), [13.0])
    np.testing.assert_allclose(metrics.rms_error(y, y_ref), [np.sqrt((100 + 4 + 1) / 4)])


def test_statistics_and_histogram():
    stats = metrics.settling_statistics(np.array([3, 3, 5, -1]))
    assert stats["unsettled"] == 1 and stats["median"] == 3 and stats["max"] == 5
    assert stats["histogram"] == [0, 0, 0, 2, 0, 1]


def test_the_error_split_by_hand():
    """Two runs, errors (1, 3) and (3, 1) about a zero reference: the mean error is 2 at both
    steps (common 2), each run departs from it by ±1 (spread 1), and 2² + 1² = 5 is the
    runs' mean squared error (1 + 9) / 2."""
    y = np.array([[1.0, 3.0], [3.0, 1.0]])
    common, spread = metrics.error_split(y, np.zeros(2))
    assert (common, spread) == pytest.approx((2.0, 1.0), rel=1e-15)
    assert common ** 2 + spread ** 2 == pytest.approx(np.mean(y ** 2), rel=1e-15)


def test_harmonics_recover_the_amplitudes_of_a_sum_of_sines():
    t = np.arange(200)
    x = 0.5 + 2.0 * np.sin(2 * np.pi * t / 50 + 0.3) + 0.4 * np.cos(2 * np.pi * 3 * t / 50)
    assert metrics.harmonics(x, 50.0) == pytest.approx([2.0, 0.0, 0.4, 0.0, 0.0], abs=1e-12)
