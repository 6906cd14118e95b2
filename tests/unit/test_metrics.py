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
    """Three steps of two runs, errors (1, 3), (2, 2), (0, 4) about a zero reference: the
    runs' mean is 2 at every step and they depart from it by ±1, 0, ±2, so spread² = (1 + 0 +
    4) / 3 · 2 / (2 − 1) = 10/3 and shared² = 2² − spread² / 2 = 7/3, which sum to the runs'
    mean squared error 34/6. The example is not symmetric in steps and runs, so a split along
    the wrong axis fails."""
    y = np.array([[1.0, 3.0], [2.0, 2.0], [0.0, 4.0]])
    shared, spread = metrics.error_split(y, np.zeros(3))
    assert (shared, spread) == pytest.approx((np.sqrt(7 / 3), np.sqrt(10 / 3)), rel=1e-15)
    assert shared ** 2 + spread ** 2 == pytest.approx(np.mean(y ** 2), rel=1e-15)
    for one_run in (y[:, :1], y[:, 0]):
        with pytest.raises(ValueError, match="at least 2 runs"):
            metrics.error_split(one_run, np.zeros(3))
    runs_sharing_nothing = np.array([[1.0, -1.0], [2.0, -2.0]])        # shared² = 0 − 5/2: clipped
    assert metrics.error_split(runs_sharing_nothing, np.zeros(2)) == pytest.approx((0.0, np.sqrt(5.0)))


def test_the_error_split_is_unbiased_in_the_number_of_runs():
    """A shared error of RMS 1 (a sine) plus independent noise of sd 1 in each of 4 runs, over
    2,000 seeded steps: the plain mean of 4 runs would read √(1 + 1/4) = 1.118 shared and
    √(3/4) = 0.866 spread; the split reads 1 and 1, within 5 % (its standard error is about
    1 %)."""
    t = np.arange(2000)
    shared = np.sqrt(2) * np.sin(2 * np.pi * t / 50)
    y = shared[:, None] + np.random.default_rng(0).standard_normal((2000, 4))
    assert metrics.error_split(y, np.zeros(2000)) == pytest.approx((1.0, 1.0), rel=0.05)


def test_harmonics_recover_the_amplitudes_of_a_sum_of_sines():
    t = np.arange(200)
    x = 0.5 + 2.0 * np.sin(2 * np.pi * t / 50 + 0.3) + 0.4 * np.cos(2 * np.pi * 3 * t / 50)
    offset, amplitudes, rest = metrics.harmonics(x, 50.0)
    assert (offset, rest) == pytest.approx((0.5, 0.0), abs=1e-12)
    assert amplitudes == pytest.approx([2.0, 0.0, 0.4, 0.0, 0.0], abs=1e-12)
    noisy = x + 0.1 * np.cos(2 * np.pi * 7 * t / 50)               # a 7th harmonic: what the fit leaves
    assert metrics.harmonics(noisy, 50.0)[2] == pytest.approx(0.1 / np.sqrt(2), rel=1e-9)
    with pytest.raises(ValueError, match="Nyquist"):
        metrics.harmonics(x, 8.0)               # the 4th and 5th harmonics of an 8-step period alias
