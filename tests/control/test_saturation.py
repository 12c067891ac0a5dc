"""Tests for control.saturation."""

import numpy as np
import pytest

from control.saturation import saturate_speed, saturate_speeds


def test_scales_down_only_above_limit():
    np.testing.assert_allclose(saturate_speed(np.array([3.0, 4.0, 0.0]), 1.0), [0.6, 0.8, 0.0])
    np.testing.assert_allclose(saturate_speed(np.array([0.3, 0.4, 0.0]), 1.0), [0.3, 0.4, 0.0])


def test_non_finite_gives_zeros():
    np.testing.assert_array_equal(saturate_speed(np.array([np.nan, 1.0, 0.0]), 1.0), np.zeros(3))
    np.testing.assert_array_equal(saturate_speed(np.array([np.inf, 1.0, 0.0]), 1.0), np.zeros(3))


def test_rows_match_single_version_and_limit_is_validated():
    rows = np.array([[3.0, 4.0, 0.0], [0.1, 0.0, 0.0], [np.nan, 0.0, 0.0], [0.0, 0.0, 0.0]])
    expected = np.array([saturate_speed(row, 2.0) for row in rows])
    np.testing.assert_allclose(saturate_speeds(rows, 2.0), expected)
    with pytest.raises(ValueError, match="max_speed_mps must be > 0: got -1.0"):
        saturate_speed(np.zeros(3), -1.0)
