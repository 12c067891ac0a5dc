"""Tests for control.so3 against scipy's Rotation."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from control.so3 import (
    bearing,
    distance_gradient,
    exp_map,
    exp_so2,
    exp_so3,
    geodesic_distance,
    hat,
    log_map,
    log_so2,
    log_so3,
    perturb_rotations,
    project_to_so3,
    random_rotations,
    rotation_z,
    vee,
    wrap_angle,
)


def test_hat_is_cross_product_and_vee_inverts_it():
    rng = np.random.default_rng(0)
    w, v = rng.standard_normal(3), rng.standard_normal(3)
    np.testing.assert_allclose(hat(w) @ v, np.cross(w, v))
    np.testing.assert_allclose(vee(hat(w)), w)


def test_exp_and_log_match_scipy():
    rng = np.random.default_rng(1)
    vectors = rng.standard_normal((50, 3)) * 1.2
    vectors = np.concatenate([vectors, [[1e-10, 0, 0], [0, 0, 0], [0, 0, np.pi - 1e-6]]])
    np.testing.assert_allclose(exp_so3(vectors), Rotation.from_rotvec(vectors).as_matrix(), atol=1e-12)
    rotations = Rotation.random(50, random_state=2)
    np.testing.assert_allclose(exp_so3(log_so3(rotations.as_matrix())), rotations.as_matrix(), atol=1e-12)


def test_geodesic_distance_is_eq_28_and_log_map_is_eq_30():
    rng = np.random.default_rng(3)
    a, b = random_rotations(20, rng), random_rotations(20, rng)
    trace = np.trace(np.swapaxes(a, 1, 2) @ b, axis1=1, axis2=2)
    np.testing.assert_allclose(geodesic_distance(a, b), np.arccos(np.clip((trace - 1) / 2, -1, 1)), atol=1e-7)
    reference = (Rotation.from_matrix(a).inv() * Rotation.from_matrix(b)).magnitude()
    np.testing.assert_allclose(geodesic_distance(a, b), reference, atol=1e-12)
    w = log_map(a, b)
    np.testing.assert_allclose(exp_map(a, w), b, atol=1e-12)
    relative = np.swapaxes(a, 1, 2) @ b
    theta = geodesic_distance(a, b)
    eq30 = (theta / (2 * np.sin(theta)))[:, None, None] * (relative - np.swapaxes(relative, 1, 2))
    np.testing.assert_allclose(hat(w), eq30, atol=1e-9)


def test_distance_gradient_eq_31_matches_finite_differences():
    rng = np.random.default_rng(4)
    a, b = random_rotations(1, rng)[0], random_rotations(1, rng)[0]
    gradient = distance_gradient(a, b)
    numeric = np.array([
        (geodesic_distance(a @ exp_so3(1e-6 * e), b) - geodesic_distance(a @ exp_so3(-1e-6 * e), b)) / 2e-6
        for e in np.eye(3)
    ])
    np.testing.assert_allclose(gradient, numeric, rtol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(gradient), 1.0)


def test_projection_returns_nearest_rotation():
    rng = np.random.default_rng(5)
    rotation = random_rotations(1, rng)[0]
    noisy = rotation + 1e-3 * rng.standard_normal((3, 3))
    projected = project_to_so3(noisy)
    np.testing.assert_allclose(projected.T @ projected, np.eye(3), atol=1e-12)
    assert np.linalg.det(projected) == pytest.approx(1.0)
    assert np.linalg.norm(projected - rotation) < 3e-3
    reflection = np.diag([1.0, 1.0, -1.0])
    assert np.linalg.det(project_to_so3(reflection)) == pytest.approx(1.0)


def test_so2_and_yaw():
    np.testing.assert_allclose(rotation_z(0.3), Rotation.from_euler("z", 0.3).as_matrix(), atol=1e-15)
    assert log_so2(exp_so2(2.0)) == pytest.approx(2.0)
    assert log_so2(rotation_z(-3.0)) == pytest.approx(-3.0)
    np.testing.assert_allclose(wrap_angle([np.pi, -np.pi, 3 * np.pi / 2]), [np.pi, np.pi, -np.pi / 2])


def test_bearing_is_eq_3_and_perturbation_has_requested_rms():
    rotation = rotation_z(np.pi / 2)
    np.testing.assert_allclose(bearing(np.zeros(3), np.array([2.0, 0, 0]), rotation), [0, 1, 0], atol=1e-15)
    with pytest.raises(ValueError, match="coincident"):
        bearing(np.zeros(3), np.zeros(3))
    rng = np.random.default_rng(6)
    noisy = perturb_rotations(np.tile(np.eye(3), (20000, 1, 1)), 0.05, rng)
    angles = geodesic_distance(np.eye(3), noisy)
    np.testing.assert_allclose(np.sqrt(np.mean(angles**2)), 0.05, rtol=0.03)
