"""Tests for control.reshaping."""

import numpy as np
import pytest

from control.reshaping import CosineReshaping, Reshaping


@pytest.mark.parametrize("reshaping", [Reshaping("quadratic"), Reshaping("tron", 3.0), Reshaping("huber", 0.5), Reshaping("cauchy", 0.5)], ids=lambda r: r.kind)
def test_derivative_matches_finite_differences_and_is_monotone(reshaping):
    x = np.linspace(0.01, 3.0, 40)
    numeric = (reshaping.value(x + 1e-6) - reshaping.value(x - 1e-6)) / 2e-6
    np.testing.assert_allclose(reshaping.derivative(x), numeric, rtol=1e-6)
    assert np.all(reshaping.derivative(x) > 0.0) and reshaping.value(0.0) == 0.0
    assert np.isfinite(reshaping.derivative_over_x(0.0))


def test_tron_reshaping_is_eq_15_and_bounded():
    f = Reshaping("tron", 2.0)
    assert f.value(0.5) == pytest.approx(1 - 2 * np.exp(-1))
    assert f.value(100.0) <= 1.0 and f.value(3.0) < 1.0
    np.testing.assert_allclose(f.value(1e-4), 0.5 * 4 * 1e-8, rtol=1e-3)  # quadratic near 0: b^2 x^2 / 2


def test_robust_reshapings_grow_slower_than_quadratic():
    assert Reshaping("huber", 0.5).value(10.0) < 0.2 * Reshaping().value(10.0)
    assert Reshaping("cauchy", 0.5).value(10.0) < 0.1 * Reshaping().value(10.0)


def test_cosine_reshapings_satisfy_condition_21():
    c = np.linspace(-1.0, 1.0, 101)
    for reshaping in (CosineReshaping(), CosineReshaping("power", 2.0)):
        assert np.all(reshaping.condition_21(c) <= 1e-12)
        assert np.all(np.diff(reshaping.value(c)) <= 0.0)
    with pytest.raises(ValueError, match="power must be >= 1"):
        CosineReshaping("power", 0.5)
    with pytest.raises(ValueError, match="reshaping parameter must be > 0"):
        Reshaping("huber", -1.0)
    with pytest.raises(ValueError, match="kind must be one of"):
        Reshaping("l1")
