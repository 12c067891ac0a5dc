"""Thesis eq. 4.19-4.21 and §4.4.1: velocity controller, joint reference, watchdog, cascade parameters."""

import math

import numpy as np
import pytest

from control.carry_velocity import (CarryParams, InputWatchdog, arm_position_step, joint_reference,
                                    limit_arm_targets)

GRASP = ((0.0, 0.14, 0.0), (-0.12, -0.07, 0.0), (0.12, -0.07, 0.0))


def test_arm_position_step_integrates_the_desired():
    x = np.array([0.3, 0.0, 0.4])
    np.testing.assert_allclose(arm_position_step(x, [0.1, -0.2, 0.0], 0.01), [0.301, -0.002, 0.4])
    np.testing.assert_allclose(arm_position_step(x, np.zeros(3), 0.01), x)  # zero velocity holds


def test_joint_reference_uses_the_pseudo_inverse():
    q, x, x_star = np.array([0.1, 0.2, 0.3]), np.array([0.3, 0.0, 0.4]), np.array([0.31, 0.0, 0.39])
    np.testing.assert_allclose(joint_reference(q, x, x_star, np.eye(3)), q + x_star - x)
    jac = np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]])
    q_d = joint_reference(q, x, x_star, jac)
    np.testing.assert_allclose(jac @ (q_d - q), x_star - x, atol=1e-12)


def test_watchdog_trips_before_half_a_second():
    dog = InputWatchdog()
    assert dog.fresh(10.0, [9.65, 9.9, 10.0])
    assert not dog.fresh(10.0, [9.55, 9.9, 10.0])  # 0.45 s old: tripped, so the robot is still within 0.5 s
    with pytest.raises(ValueError, match="timeout_s"):
        InputWatchdog(0.0)


def test_carry_params_validation():
    p = CarryParams(grasp_points_m=GRASP)
    assert p.distance_m == pytest.approx(0.9 / math.sqrt(3))
    with pytest.raises(ValueError, match="grasp_points_m"):
        CarryParams(grasp_points_m=((0, 0, 0),))
    with pytest.raises(ValueError, match="multiple of inner_period_s"):
        CarryParams(grasp_points_m=GRASP, outer_period_s=0.105)
    with pytest.raises(ValueError, match="side_m"):
        CarryParams(grasp_points_m=GRASP, side_m=-1.0)


def test_limit_arm_targets_bounds_the_offset():
    measured = np.zeros((2, 3))
    targets = np.array([[0.03, 0.04, 0.0], [0.001, 0.0, 0.0]])
    out = limit_arm_targets(targets, measured, 0.01)
    np.testing.assert_allclose(out[0], [0.006, 0.008, 0.0])
    np.testing.assert_allclose(out[1], targets[1])
