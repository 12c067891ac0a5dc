"""Vehicle builders and the quadrotor mixer and guidance."""

import math

import numpy as np
import pytest

from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec
from sim.quadrotor_autopilot import (
    FlightMode,
    Guidance,
    allocation_matrix,
    mix_motor_thrusts_n,
    wrap_angle_rad,
)
from sim.vehicles import (
    PointParams,
    PointVehicleBuilder,
    QuadrotorParams,
    camera_name,
    camera_position_body_m,
    camera_yaw_in_body_rad,
)


def test_quadrotor_model_mass_motors_and_gears():
    world = PhysicsWorld(WorldSpec(vehicles=(VehicleSpec(0, "quadrotor", (0.0, 0.0, 2.0), (1, 0, 0, 1)),)))
    model = world.model
    body = world.body_ids[0]
    assert model.body_subtreemass[body] == pytest.approx(1.3)
    assert model.nu == 4
    params = QuadrotorParams()
    arm_lengths_m = np.linalg.norm(params.motor_positions_body_m(), axis=1)
    assert np.all((arm_lengths_m >= 0.12) & (arm_lengths_m <= 0.2))
    np.testing.assert_allclose(model.actuator_ctrlrange, [[0.0, params.max_thrust_per_motor_n]] * 4)
    np.testing.assert_allclose(model.actuator_gear[:, 2], 1.0)
    np.testing.assert_allclose(
        model.actuator_gear[:, 5], params.motor_reaction_signs() * params.yaw_torque_per_thrust_m
    )
    world.close()


def test_params_reject_bad_values():
    with pytest.raises(ValueError, match="mass_kg"):
        PointParams(mass_kg=0.0)
    with pytest.raises(ValueError, match="cannot lift"):
        QuadrotorParams(max_thrust_per_motor_n=1.0)


def test_mixer_reproduces_a_feasible_wrench_and_clips_an_infeasible_one():
    airframe = QuadrotorParams()
    allocation = allocation_matrix(airframe)
    inverse = np.linalg.inv(allocation)
    wrench = np.array([[airframe.mass_kg * 9.81, 0.05, -0.03, 0.02]])
    thrusts_n = mix_motor_thrusts_n(wrench, inverse, airframe.max_thrust_per_motor_n)
    np.testing.assert_allclose(thrusts_n @ allocation.T, wrench, atol=1e-12)
    huge = np.array([[40.0, 5.0, 0.0, 3.0], [0.0, 0.0, 0.0, -1.0]])
    clipped_n = mix_motor_thrusts_n(huge, inverse, airframe.max_thrust_per_motor_n)
    assert np.all(clipped_n >= 0.0) and np.all(clipped_n <= airframe.max_thrust_per_motor_n)
    # The roll torque keeps its sign when the yaw demand has to give way.
    assert (clipped_n[0] @ allocation.T)[1] > 0.0


def test_guidance_limits_and_takeoff_transition():
    guidance = Guidance(2)
    guidance.command_velocity(0, np.array([30.0, 40.0, 10.0]), yaw_rate_rps=9.0)
    guidance.takeoff(1, np.zeros(3), 0.0, altitude_m=2.0)
    positions_m = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.98]])
    velocity_mps, yaw_rate_rps = guidance.setpoints(positions_m, np.zeros(2))
    params = guidance.params
    assert np.hypot(*velocity_mps[0, :2]) == pytest.approx(params.max_horizontal_speed_mps)
    assert velocity_mps[0, 2] == pytest.approx(params.max_climb_speed_mps)
    assert yaw_rate_rps[0] == pytest.approx(params.max_yaw_rate_rps)
    assert guidance.mode[1] == FlightMode.HOLD


def test_wrap_angle():
    angles_rad = np.array([3 * math.pi / 2, -3 * math.pi / 2, 0.1])
    np.testing.assert_allclose(wrap_angle_rad(angles_rad), [-math.pi / 2, math.pi / 2, 0.1])


def test_point_vehicles_do_not_collide_or_feel_gravity():
    vehicles = tuple(VehicleSpec(i, "point", (0.0, 0.0, 1.0), (1, 1, 1, 1)) for i in range(2))
    world = PhysicsWorld(WorldSpec(vehicles=vehicles))
    world.step(1.0)
    assert world.data.ncon == 0
    np.testing.assert_allclose(world.positions_m()[:, 2], 1.0, atol=1e-9)
    world.close()


def test_cameras_sit_on_the_rim_with_their_own_body_behind_them():
    half_size_m = (0.08, 0.05, 0.02)
    assert camera_position_body_m(0.0, half_size_m, 0.09) == pytest.approx((0.09, 0.0, 0.0))
    corners_m = np.array([[sx * 0.08, sy * 0.05] for sx in (-1, 1) for sy in (-1, 1)])
    for k in range(6):
        yaw_rad = camera_yaw_in_body_rad(k, 6)
        assert yaw_rad == pytest.approx(math.radians(60.0 * k))
        position_m = np.array(camera_position_body_m(yaw_rad, half_size_m, 0.09))
        direction = np.array([math.cos(yaw_rad), math.sin(yaw_rad)])
        # Along its own viewing direction: no component across it.
        assert direction[0] * position_m[1] - direction[1] * position_m[0] == pytest.approx(0.0, abs=1e-12)
        # Every corner of the box lies 1 cm (the forward camera's clearance) or more behind the image plane.
        assert np.max((corners_m - position_m[:2]) @ direction) == pytest.approx(-0.01)
    assert [camera_name("v", k) for k in range(3)] == ["v_cam", "v_cam1", "v_cam2"]


def test_builder_rejects_a_bad_camera_count():
    with pytest.raises(ValueError, match="camera_count"):
        PointVehicleBuilder("v", (0.0, 0.0, 1.0), (1, 0, 0, 1), 0.1, 90.0, camera_count=9)
