"""Thesis eq. 2.16-2.17, 3.1-3.3, 4.1-4.7, 4.17-4.18, 4.20: geometry, kinematics round trips, RK4, grasp matrix."""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from control import carry_geometry as cg


def test_gma_wraps_to_minimum_angle():
    assert cg.gma(0.3) == pytest.approx(0.3)
    assert cg.gma(math.pi + 0.1) == pytest.approx(-math.pi + 0.1)
    assert cg.gma(-math.pi - 0.1) == pytest.approx(math.pi - 0.1)
    assert cg.gma(7 * math.pi) == pytest.approx(math.pi)
    assert cg.gma(-math.pi) == pytest.approx(math.pi)
    np.testing.assert_allclose(cg.gma(np.array([2 * math.pi, -2.5 * math.pi])), [0.0, -0.5 * math.pi], atol=1e-12)


def test_omni_wheel_kinematics_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        v_body = rng.normal(size=3)
        wheels = cg.omni_wheel_speeds(v_body, 0.18)
        np.testing.assert_allclose(cg.omni_body_velocity(wheels, 0.18), v_body, atol=1e-12)
    # pure rotation: every wheel rim moves at L * omega (eq. 3.2)
    np.testing.assert_allclose(cg.omni_wheel_speeds([0.0, 0.0, 2.0], 0.2), [0.4, 0.4, 0.4])
    # eq. 3.3 and its inverse
    v = np.array([0.1, 0.0, 0.3])
    np.testing.assert_allclose(cg.body_to_world_velocity(v, math.pi / 2), [0.0, 0.1, 0.3], atol=1e-12)
    np.testing.assert_allclose(cg.world_to_body_velocity(cg.body_to_world_velocity(v, 0.7), 0.7), v, atol=1e-12)


def test_rk4_linear_matches_step_and_exponential():
    a = np.array([[0.0, 1.0], [-2.0, -0.3]])
    b = np.array([[0.0], [1.0]])
    dt = 0.1
    ad, bd = cg.rk4_linear(a, b, dt)
    x, u = np.array([1.0, -0.5]), np.array([0.2])
    np.testing.assert_allclose(ad @ x + bd @ u, cg.rk4_step(lambda xs, us: a @ xs + b @ us, x, u, dt), atol=1e-12)
    np.testing.assert_allclose(ad, expm(a * dt), atol=1e-6)  # fourth order: error O(dt^5)
    # A = 0, B = I (the thesis' integrators): x(k+1) = x(k) + dt u
    ad0, bd0 = cg.rk4_linear(np.zeros((3, 3)), np.eye(3), 0.1)
    np.testing.assert_allclose(ad0, np.eye(3))
    np.testing.assert_allclose(bd0, 0.1 * np.eye(3))


@pytest.mark.parametrize("theta", [math.pi / 2, 0.0, 3.1, -3.1, 2.0])
def test_formation_pose_inverts_fixed_geometry(theta):
    p = np.array([0.4, -1.2])
    bases = cg.base_position_targets(p, theta, 0.52)
    np.testing.assert_allclose(np.linalg.norm(bases - p, axis=1), 0.52)
    np.testing.assert_allclose(np.linalg.norm(bases - np.roll(bases, 1, axis=0), axis=1), 0.52 * math.sqrt(3))
    centre, theta_hat = cg.formation_pose(bases)
    np.testing.assert_allclose(centre, p, atol=1e-12)
    assert cg.gma(theta_hat - theta) == pytest.approx(0.0, abs=1e-12)


def test_vertex_offsets_eq_4_4():
    a = cg.vertex_offsets(1.0)
    np.testing.assert_allclose(a[0], [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(a[1], [math.cos(math.pi / 2 + 2 * math.pi / 3), math.sin(math.pi / 2 + 2 * math.pi / 3)])
    assert cg.circumradius_m(0.9) == pytest.approx(0.9 / math.sqrt(3))
    with pytest.raises(ValueError, match="side_m"):
        cg.circumradius_m(0.0)


def test_base_headings_point_at_object_without_long_turns():
    obj = np.array([0.0, 0.0])
    bases = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    # base 0 points at +x (0), base 1 at pi, base 2 at -pi/2; current headings near the +-pi seam
    theta = np.array([0.1, -3.0, -1.4])
    target = cg.base_heading_targets(obj, bases, theta)
    np.testing.assert_allclose(cg.gma(target - np.array([0.0, math.pi, -math.pi / 2])), 0.0, atol=1e-12)
    assert np.all(np.abs(target - theta) <= math.pi)
    assert target[1] == pytest.approx(-math.pi)  # eq. 4.7: theta + gma(...) stays next to -3.0
    poses = cg.base_pose_targets(obj, math.pi / 2, np.zeros(3), 0.5)
    for i in range(3):
        heading = np.array([math.cos(poses[i, 2]), math.sin(poses[i, 2])])
        np.testing.assert_allclose(heading, (obj - poses[i, :2]) / 0.5, atol=1e-12)


def test_grasp_matrix_arm_velocities():
    g = cg.grasp_matrix(np.array([[0.0, 0.14, 0.0], [-0.12, -0.07, 0.0], [0.12, -0.07, 0.0]]))
    # translation only: every arm moves with the object (eq. 4.17)
    v = cg.arm_velocities_world([0.1, -0.2, 0.05], [0.0, 0.0, 0.0], g)
    np.testing.assert_allclose(v, np.tile([0.1, -0.2, 0.05], (3, 1)))
    # yaw only: tangential, |v_i| = omega |G_i|
    v = cg.arm_velocities_world([0.0, 0.0, 0.0], [0.0, 0.0, 0.5], g)
    np.testing.assert_allclose(np.sum(v * g, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 0.5 * np.linalg.norm(g, axis=1))
    # eq. 4.18: into each base frame
    vb = cg.arm_velocities_base(np.tile([1.0, 0.0, 0.0], (3, 1)), np.array([0.0, math.pi / 2, math.pi]))
    np.testing.assert_allclose(vb, [[1, 0, 0], [0, -1, 0], [-1, 0, 0]], atol=1e-12)
    with pytest.raises(ValueError, match="grasp points"):
        cg.grasp_matrix(np.zeros((3, 2)))


def test_gripper_yaw_targets_eq_4_20():
    out = cg.gripper_yaw_targets(0.5, np.array([0.5, 0.2, 0.5 - 3.5]))
    np.testing.assert_allclose(out, [cg.gma(math.pi), 0.3, cg.gma(3.5)], atol=1e-12)
