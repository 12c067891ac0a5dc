"""Tests for control.formation_metrics."""

import numpy as np

from control.formation_metrics import (
    bearing_errors_deg,
    distance_errors_m,
    formation_scale_m,
    min_pairwise_distance_m,
)

DESIRED = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
EDGES = [(0, 1), (0, 2), (1, 2)]


def test_similar_formation_has_zero_bearing_error_and_scaled_distance_error():
    actual = 2.0 * DESIRED + np.array([5.0, -1.0, 3.0])
    np.testing.assert_allclose(bearing_errors_deg(actual, DESIRED, EDGES), 0.0, atol=1e-12)
    np.testing.assert_allclose(distance_errors_m(actual, DESIRED, EDGES, allow_scale=True), 0.0, atol=1e-12)
    np.testing.assert_allclose(distance_errors_m(actual, DESIRED, EDGES, allow_scale=False), [1, 1, np.sqrt(2)])


def test_rotated_formation_has_bearing_error_equal_to_rotation():
    angle = np.radians(10.0)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    np.testing.assert_allclose(bearing_errors_deg(DESIRED @ rotation.T, DESIRED, EDGES), 10.0)
    assert bearing_errors_deg(DESIRED[[1, 0, 2]], DESIRED, [(0, 1)])[0] == 180.0


def test_small_angle_accuracy_and_min_distance_and_scale():
    tiny = DESIRED.copy()
    tiny[1, 1] = 1e-9
    np.testing.assert_allclose(bearing_errors_deg(tiny, DESIRED, [(0, 1)]), np.degrees(1e-9), rtol=1e-6)
    assert min_pairwise_distance_m(DESIRED) == 1.0
    assert min_pairwise_distance_m(DESIRED[:1]) == float("inf")
    np.testing.assert_allclose(formation_scale_m(np.array([[1.0, 0, 0], [-1.0, 0, 0]])), 1.0)


def test_leading_time_axis_matches_per_frame_calls():
    rng = np.random.default_rng(0)
    trajectory = rng.standard_normal((5, 3, 3))
    np.testing.assert_allclose(bearing_errors_deg(trajectory, DESIRED, EDGES), [bearing_errors_deg(p, DESIRED, EDGES) for p in trajectory])
    for allow_scale in (False, True):
        np.testing.assert_allclose(
            distance_errors_m(trajectory, DESIRED, EDGES, allow_scale),
            [distance_errors_m(p, DESIRED, EDGES, allow_scale) for p in trajectory],
        )
    np.testing.assert_allclose(formation_scale_m(trajectory), [formation_scale_m(p) for p in trajectory])
