"""Gradient tests of every pairwise cost against central finite differences (relative error < 1e-6)."""

import numpy as np
import pytest

from control.pairwise_costs import (
    BearingFormationCost,
    BearingLocalizationCost,
    DistanceFormationCost,
    RotationCost,
)
from control.reshaping import CosineReshaping, Reshaping
from control.so3 import exp_so3, perturb_rotations, random_rotations

STEP = 1e-6
RESHAPINGS = [Reshaping("quadratic"), Reshaping("tron", 2.0), Reshaping("huber", 0.3), Reshaping("cauchy", 0.5)]


def _relative_error(analytic, numeric):
    return np.linalg.norm(analytic - numeric) / max(np.linalg.norm(numeric), 1e-12)


def _numeric_euclidean(cost, x_i, x_j, y):
    """Central differences of phi_ij for one edge in x_i, x_j and y (each a numpy array, y possibly None)."""
    def value(a, b, c):
        return cost.terms(a[None], b[None], None if c is None else np.array([c])).value[0]

    grads = []
    for which in range(2):
        grad = np.zeros(3)
        for axis in range(3):
            step = np.eye(3)[axis] * STEP
            args_plus = [x_i + step, x_j] if which == 0 else [x_i, x_j + step]
            args_minus = [x_i - step, x_j] if which == 0 else [x_i, x_j - step]
            grad[axis] = (value(*args_plus, y) - value(*args_minus, y)) / (2 * STEP)
        grads.append(grad)
    grad_y = None if y is None else (value(x_i, x_j, y + STEP) - value(x_i, x_j, y - STEP)) / (2 * STEP)
    return grads[0], grads[1], grad_y


@pytest.mark.parametrize("reshaping", RESHAPINGS, ids=lambda r: r.kind)
@pytest.mark.parametrize("ranged", [False, True])
def test_bearing_localization_gradients(reshaping, ranged):
    rng = np.random.default_rng(0)
    for _ in range(5):
        rotation = random_rotations(1, rng)
        measured = rng.standard_normal((1, 3))
        measured /= np.linalg.norm(measured)
        distance = np.array([1.7]) if ranged else None
        cost = BearingLocalizationCost(rotation, measured, reshaping, distance, Reshaping("huber", 0.4))
        x_i, x_j, y = rng.standard_normal(3), rng.standard_normal(3), 1.0 + rng.random()
        terms = cost.terms(x_i[None], x_j[None], np.array([y]))
        numeric_i, numeric_j, numeric_y = _numeric_euclidean(cost, x_i, x_j, y)
        assert _relative_error(terms.grad_i[0], numeric_i) < 1e-6
        assert _relative_error(terms.grad_j[0], numeric_j) < 1e-6
        assert abs(terms.grad_y[0] - numeric_y) / abs(numeric_y) < 1e-6


@pytest.mark.parametrize("cosine", [CosineReshaping(), CosineReshaping("power", 1.5)], ids=["linear", "power"])
@pytest.mark.parametrize("with_distance", [False, True])
def test_bearing_formation_gradients(cosine, with_distance):
    rng = np.random.default_rng(1)
    for _ in range(5):
        desired = rng.standard_normal((1, 3))
        desired /= np.linalg.norm(desired)
        distances = np.array([1.3]) if with_distance else None
        cost = BearingFormationCost(desired, cosine, distances, Reshaping("cauchy", 0.7))
        x_i, x_j = rng.standard_normal(3), rng.standard_normal(3)
        terms = cost.terms(x_i[None], x_j[None])
        numeric_i, numeric_j, _ = _numeric_euclidean(cost, x_i, x_j, None)
        assert _relative_error(terms.grad_i[0], numeric_i) < 1e-6
        assert _relative_error(terms.grad_j[0], numeric_j) < 1e-6


@pytest.mark.parametrize("reshaping", RESHAPINGS, ids=lambda r: r.kind)
def test_distance_formation_gradients(reshaping):
    rng = np.random.default_rng(2)
    for _ in range(5):
        cost = DistanceFormationCost(np.array([0.8]), reshaping)
        x_i, x_j = rng.standard_normal(3), rng.standard_normal(3)
        terms = cost.terms(x_i[None], x_j[None])
        numeric_i, numeric_j, _ = _numeric_euclidean(cost, x_i, x_j, None)
        assert _relative_error(terms.grad_i[0], numeric_i) < 1e-6
        assert _relative_error(terms.grad_j[0], numeric_j) < 1e-6


@pytest.mark.parametrize("reshaping", RESHAPINGS, ids=lambda r: r.kind)
def test_rotation_gradients_on_so3(reshaping):
    rng = np.random.default_rng(3)
    for _ in range(5):
        r_i, r_j = random_rotations(2, rng)
        measured = perturb_rotations((r_i @ r_j.T)[None], 0.8, rng)
        cost = RotationCost(measured, reshaping)
        terms = cost.terms(r_i[None], r_j[None])

        def value(a, b):
            return cost.terms(a[None], b[None]).value[0]

        numeric_i = np.array([(value(r_i @ exp_so3(STEP * e), r_j) - value(r_i @ exp_so3(-STEP * e), r_j)) / (2 * STEP) for e in np.eye(3)])
        numeric_j = np.array([(value(r_i, r_j @ exp_so3(STEP * e)) - value(r_i, r_j @ exp_so3(-STEP * e))) / (2 * STEP) for e in np.eye(3)])
        assert _relative_error(terms.grad_i[0], numeric_i) < 1e-6
        assert _relative_error(terms.grad_j[0], numeric_j) < 1e-6


def test_costs_vanish_at_the_desired_configuration():
    x_i, x_j = np.zeros((1, 3)), np.array([[2.0, 0.0, 0.0]])
    direction = np.array([[1.0, 0.0, 0.0]])
    formation = BearingFormationCost(direction, desired_distances=np.array([2.0])).terms(x_i, x_j)
    assert formation.value[0] == pytest.approx(0.0) and np.allclose(formation.grad_i, 0.0)
    localization = BearingLocalizationCost(np.eye(3)[None], direction).terms(x_i, x_j, np.array([2.0]))
    assert localization.value[0] == pytest.approx(0.0) and localization.grad_y[0] == pytest.approx(0.0)
    rotation = RotationCost(np.eye(3)[None]).terms(np.eye(3)[None], np.eye(3)[None])
    assert rotation.value[0] == 0.0 and np.all(rotation.grad_i == 0.0)
