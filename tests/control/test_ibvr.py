"""Tests for control.ibvr (IBVR seed eq. 1-13)."""

import numpy as np
import pytest

from control.ibvr import (
    IbvrParams,
    SphereCamera,
    apparent_area_px2,
    area_rigidity_matrix,
    distance_from_area_m,
    ibvr_potential,
    ibvr_potential_gradient,
    ibvr_velocity,
    relative_position_from_image,
)
from control.rigidity import distance_rigidity_matrix

CAMERA = SphereCamera(radius_m=0.15, focal_px=600.0)


def test_area_distance_model_round_trips_and_exact_form_converges_far_away():
    d = np.array([0.5, 1.0, 2.0, 10.0])
    np.testing.assert_allclose(distance_from_area_m(apparent_area_px2(d, CAMERA), CAMERA), d)
    np.testing.assert_allclose(distance_from_area_m(apparent_area_px2(d, CAMERA, exact=True), CAMERA, exact=True), d)
    ratio = apparent_area_px2(d, CAMERA, exact=True) / apparent_area_px2(d, CAMERA)
    np.testing.assert_allclose(ratio, 1.0 / (1.0 - (0.15 / d) ** 2))
    # The exact area is the pinhole image of the tangent cone: pi f^2 tan^2(asin(r/d)).
    np.testing.assert_allclose(apparent_area_px2(d, CAMERA, exact=True), np.pi * 600.0**2 * np.tan(np.arcsin(0.15 / d)) ** 2)
    with pytest.raises(ValueError, match="exceed the sphere radius"):
        apparent_area_px2(0.1, CAMERA)


def test_relative_position_from_pixel_and_area_is_eq_5():
    target = np.array([0.4, -0.3, 2.5])  # camera frame, z forward
    pixel = CAMERA.focal_px * target[:2] / target[2]
    area = CAMERA.true_area_m2 * CAMERA.focal_px**2 / target[2] ** 2  # eq. 4 with the depth as d_k
    np.testing.assert_allclose(relative_position_from_image(pixel, area, CAMERA), target)


def test_area_rigidity_matrix_is_the_jacobian_and_has_distance_rank():
    rng = np.random.default_rng(0)
    positions = rng.standard_normal((4, 3)) * 2.0
    edges = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    matrix = area_rigidity_matrix(positions, edges, CAMERA)

    def areas(q):
        q = q.reshape(4, 3)
        return np.array([apparent_area_px2(np.linalg.norm(q[j] - q[i]), CAMERA) for i, j in edges])

    numeric = np.column_stack([(areas(positions.ravel() + e) - areas(positions.ravel() - e)) / 2e-6 for e in np.eye(12) * 1e-6])
    np.testing.assert_allclose(matrix, numeric, rtol=1e-6, atol=1e-6 * np.abs(matrix).max())
    assert np.linalg.matrix_rank(matrix) == np.linalg.matrix_rank(distance_rigidity_matrix(positions, edges, 3)) == 6


def test_velocity_is_gradient_direction_and_moves_toward_a_far_neighbour():
    params = IbvrParams(gain=1e-7, camera=CAMERA)
    me = np.zeros(3)
    neighbours = np.array([[3.0, 0.0, 0.0], [0.0, 1.5, 0.5]])
    desired = apparent_area_px2(np.array([2.0, 2.0]), CAMERA)
    offsets = neighbours - me
    areas = apparent_area_px2(np.linalg.norm(offsets, axis=1), CAMERA)
    velocity = ibvr_velocity(offsets, areas, desired, params)
    per_edge = [ibvr_velocity(offsets[k : k + 1], areas[k : k + 1], desired[k : k + 1], params) for k in range(2)]
    for k in range(2):
        gradient = ibvr_potential_gradient(me, neighbours[k : k + 1], desired[k : k + 1], params)
        np.testing.assert_allclose(per_edge[k], -gradient / (2 * np.linalg.norm(offsets[k])), rtol=1e-10)
    assert per_edge[0][0] > 0.0  # 3 m > 2 m: approach
    assert per_edge[1] @ offsets[1] < 0.0  # 1.6 m < 2 m: back off
    np.testing.assert_allclose(velocity, per_edge[0] + per_edge[1])
    assert ibvr_potential(areas, desired) > 0.0 == ibvr_potential(desired, desired)


def test_single_agent_regulates_to_two_metres():
    params = IbvrParams(gain=1.5e-7, camera=CAMERA, dimension=2)
    static = np.array([0.0, 0.0, 0.0])
    position = np.array([4.0, 1.0, 0.0])
    desired = apparent_area_px2(np.array([2.0]), CAMERA)
    for _ in range(3000):
        offset = (static - position)[None]
        area = apparent_area_px2(np.linalg.norm(offset, axis=1), CAMERA)
        position = position + 0.02 * ibvr_velocity(offset, area, desired, params)
    assert abs(np.linalg.norm(position - static) - 2.0) < 1e-3


def test_params_are_validated():
    with pytest.raises(ValueError, match="radius_m must be > 0"):
        SphereCamera(radius_m=0.0)
    with pytest.raises(ValueError, match="gain must be > 0"):
        IbvrParams(gain=-1.0)
