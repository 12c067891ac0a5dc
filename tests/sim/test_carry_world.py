"""The MuJoCo carrying world: build, omni drive (eq. 3.1-3.3), grasp and lift under gravity, drop, push."""

import math

import numpy as np
import pytest

from sim.omni_base import OmniBaseParams, omni_drive
from sim.carry_world import CarryWorld, CarryWorldParams


@pytest.fixture(scope="module")
def at_vertices():
    return CarryWorld(CarryWorldParams(start_offset_m=0.0, start_yaw_offset_rad=0.0))


def test_initial_state_and_geometry():
    world = CarryWorld()
    truth = world.truth()
    p = world.params
    radial = np.linalg.norm(truth.base_poses[:, :2] - np.asarray(p.object_xy_m), axis=1)
    np.testing.assert_allclose(radial, p.distance_m + p.start_offset_m, atol=1e-9)
    np.testing.assert_allclose(truth.object_position_m, [0.0, 0.0, p.object_rest_z_m], atol=1e-9)
    assert truth.object_rpy_rad[2] == pytest.approx(math.pi / 2)
    assert not truth.grippers_closed and not truth.dropped
    np.testing.assert_allclose(truth.arm_ee_in_base_m, np.tile(p.arm_home_in_base(), (3, 1)))
    with pytest.raises(ValueError, match="grasp_radius_m"):
        CarryWorldParams(grasp_radius_m=0.5)


def test_omni_drive_limits_wheels_and_rotates_to_world():
    params = OmniBaseParams(wheel_speed_max_mps=0.2)
    wheels, v_world = omni_drive(np.array([0.1, 0.0, 0.0]), math.pi / 2, params)
    np.testing.assert_allclose(v_world, [0.0, 0.1, 0.0], atol=1e-12)
    wheels, v_world = omni_drive(np.array([1.0, 0.0, 0.0]), 0.0, params)
    assert np.max(np.abs(wheels)) == pytest.approx(0.2)
    np.testing.assert_allclose(v_world, [0.2, 0.0, 0.0], atol=1e-12)  # scaled, direction kept


def test_bases_follow_body_velocity_commands():
    world = CarryWorld()
    world.set_base_velocity(np.tile([0.05, 0.0, 0.1], (3, 1)))
    for _ in range(50):  # 0.5 s; the drive refreshes its body -> world rotation once per step() call
        world.step(5)
    truth = world.truth()
    for i in range(3):
        heading = truth.base_poses[i, 2]
        np.testing.assert_allclose(truth.base_velocity_world[i], [0.05 * math.cos(heading),
                                                                  0.05 * math.sin(heading), 0.1], atol=2e-3)


def test_grasp_and_lift_against_gravity(at_vertices):
    world = at_vertices
    world.reset()
    world.close_grippers(True)
    home = world.params.arm_home_in_base()
    world.set_arm_targets(np.tile(home + [0.0, 0.0, 0.05], (3, 1)))
    world.step(500)
    truth = world.truth()
    assert truth.grippers_closed and not truth.dropped
    assert truth.object_position_m[2] == pytest.approx(world.params.object_rest_z_m + 0.05, abs=0.005)
    assert np.all(truth.grip_force_n > 1.0) and np.all(truth.grip_force_n < world.params.grip_force_max_n)


def test_overloaded_gripper_drops_the_object():
    world = CarryWorld(CarryWorldParams(start_offset_m=0.0, start_yaw_offset_rad=0.0, grip_force_max_n=3.0))
    world.close_grippers(True)
    world.set_arm_targets(np.tile(world.params.arm_home_in_base() + [0.0, 0.0, 0.05], (3, 1)))
    world.step(300)
    truth = world.truth()
    assert truth.dropped and not truth.grippers_closed
    assert truth.object_position_m[2] < world.params.object_rest_z_m + 0.01


def test_operator_push_pulls_the_object(at_vertices):
    world = at_vertices
    world.reset()
    world.close_grippers(True)
    world.step(50)
    world.push(0.05, 0.0, hold_s=0.5)
    world.step(5)
    assert world.truth().operator_contact
    force = world.truth().operator_force_n  # the hand's spring: along the push, at most hand_force_max_n
    assert force[0] > 1.0 and abs(force[1]) < 1e-3 * force[0] and force[2] == 0.0
    assert np.linalg.norm(force) <= world.params.hand_force_max_n + 1e-9
    from sim.carry_world_process import CarryWorldInputs, carry_state
    assert carry_state(55, world.truth(), CarryWorldInputs(), None).operator_force_n == force.tolist()  # on the wire
    x0 = world.truth().object_position_m[0]
    world.step(100)
    assert world.truth().object_position_m[0] > x0 + 1e-3  # pulled against the (stiff) arm servos
    world.step(200)
    assert not world.truth().operator_contact
    assert world.truth().operator_force_n.tolist() == [0.0, 0.0, 0.0]
