"""PhysicsWorld acceptance: point and quadrotor vehicles track commands, take off, land; specs are checked."""

import math
import time

import numpy as np
import pytest

from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec

RED = (1.0, 0.0, 0.0, 1.0)


def _world(*vehicles: tuple[str, tuple[float, float, float]], physics_hz: float = 500.0) -> PhysicsWorld:
    specs = tuple(VehicleSpec(i, kind, position, RED) for i, (kind, position) in enumerate(vehicles))
    return PhysicsWorld(WorldSpec(vehicles=specs, physics_hz=physics_hz))


def _yaw_rad(world: PhysicsWorld, index: int) -> float:
    rotation = world.rotations_world_body()[index]
    return math.atan2(rotation[1, 0], rotation[0, 0])


# ---- specs -------------------------------------------------------------------------------------
def test_physics_rate_below_200_hz_is_rejected():
    with pytest.raises(ValueError, match="physics_hz must be >= 200"):
        WorldSpec(vehicles=(), physics_hz=199.0)


def test_bad_vehicle_specs_are_rejected():
    with pytest.raises(ValueError, match="kind"):
        VehicleSpec(0, "blimp", (0.0, 0.0, 1.0), RED)
    with pytest.raises(ValueError, match="marker_radius_m"):
        VehicleSpec(0, "point", (0.0, 0.0, 1.0), RED, marker_radius_m=0.0)
    with pytest.raises(ValueError, match="indices"):
        WorldSpec(vehicles=(VehicleSpec(1, "point", (0.0, 0.0, 1.0), RED),))


def test_camera_count_and_initial_yaw_are_checked():
    for count in (0, 9):
        with pytest.raises(ValueError, match="cameras_per_vehicle must be in 1..8"):
            WorldSpec(vehicles=(), cameras_per_vehicle=count)
    with pytest.raises(ValueError, match="initial_yaw_rad"):
        VehicleSpec(0, "point", (0.0, 0.0, 1.0), RED, initial_yaw_rad=math.nan)


def test_camera_names_per_vehicle():
    specs = tuple(VehicleSpec(i, kind, (2.0 * i, 0.0, 1.0), RED) for i, kind in enumerate(("quadrotor", "point")))
    world = PhysicsWorld(WorldSpec(vehicles=specs, cameras_per_vehicle=3))
    assert world.camera_names_by_vehicle == (
        ("vehicle0_cam", "vehicle0_cam1", "vehicle0_cam2"), ("vehicle1_cam", "vehicle1_cam1", "vehicle1_cam2"))
    assert world.camera_names == ("vehicle0_cam", "vehicle1_cam")
    world.close()


@pytest.mark.parametrize("height_m", [0.0, 1.5])
def test_initial_yaw_is_spawned_and_held_by_both_kinds(height_m):
    yaws_rad = (1.2, -2.5, 2.9, -0.8)
    kinds = ("point", "quadrotor", "point", "quadrotor")
    specs = tuple(VehicleSpec(i, kind, (3.0 * i, 0.0, height_m), RED, initial_yaw_rad=yaw)
                  for i, (kind, yaw) in enumerate(zip(kinds, yaws_rad)))
    world = PhysicsWorld(WorldSpec(vehicles=specs))
    for i, yaw in enumerate(yaws_rad):
        assert _yaw_rad(world, i) == pytest.approx(yaw, abs=1e-9)
    world.step(2.0)
    for i, yaw in enumerate(yaws_rad):
        assert _yaw_rad(world, i) == pytest.approx(yaw, abs=0.01), f"vehicle {i} ({kinds[i]}) lost its yaw"
    if height_m > 0.0:
        np.testing.assert_allclose(world.positions_m()[:, 2], height_m, atol=0.05)
        world.takeoff(1, height_m + 0.5)  # a new mode keeps the yaw too
    else:
        world.takeoff(1, 1.0)
    world.step(2.0)
    assert _yaw_rad(world, 1) == pytest.approx(yaws_rad[1], abs=0.02)
    world.close()


def test_bind_gives_each_kinds_addresses_in_index_order():
    world = _world(("point", (0.0, 0.0, 1.0)), ("quadrotor", (2.0, 0.0, 2.0)), ("point", (0.0, 3.0, 0.5)))
    points, quadrotors = world.bind("point"), world.bind("quadrotor")
    assert points.indices.tolist() == [0, 2] and quadrotors.indices.tolist() == [1]
    world.set_velocity_command(0, np.array([0.5, -0.2, 0.1]))
    world.step(0.2)
    slides_m = world.data.qpos[points.qpos_addresses[:, :3]]
    np.testing.assert_allclose(points.origin_m + slides_m, world.positions_m()[[0, 2]], atol=1e-12)
    np.testing.assert_array_equal(points.joint_positions(world.data.qpos), world.data.qpos[points.qpos_addresses])
    np.testing.assert_array_equal(world.data.xpos[quadrotors.body_ids], world.positions_m()[[1]])
    np.testing.assert_array_equal(world.data.qvel[quadrotors.linear_dof_addresses], world.velocities_mps()[[1]])
    assert points.qpos_block is not None and points.ctrl_block is not None  # points come first in the MJCF
    assert quadrotors.motor_ids.shape == (1, 4) and points.actuator_ids.shape == (2, 4)
    with pytest.raises(ValueError, match="read-only"):
        points.qpos_addresses[0, 0] = 0  # the world's own addresses
    with pytest.raises(ValueError, match="kind must be 'point' or 'quadrotor': got 'blimp'"):
        world.bind("blimp")
    world.close()


def test_bad_commands_are_rejected():
    world = _world(("point", (0.0, 0.0, 1.0)))
    with pytest.raises(ValueError, match="vehicle index"):
        world.hold(3)
    with pytest.raises(ValueError, match="velocity_world_mps"):
        world.set_velocity_command(0, np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match="duration_s"):
        world.step(-1.0)
    with pytest.raises(ValueError, match="altitude_m"):
        world.takeoff(0, -2.0)


# ---- point vehicles ------------------------------------------------------------------------------
def test_point_tracks_velocity_then_holds():
    world = _world(("point", (0.0, 0.0, 1.0)), ("point", (5.0, 0.0, 3.0)))
    world.set_velocity_command(0, np.array([1.0, 0.0, 0.0]))
    world.step(2.0)
    assert world.step_count == 1000 and world.time_s == pytest.approx(2.0)
    position_m = world.positions_m()[0]
    assert position_m[0] == pytest.approx(2.0, rel=0.02)
    np.testing.assert_allclose(position_m[1:], [0.0, 1.0], atol=1e-6)
    world.hold(0)
    world.step(0.01)
    held_m = world.positions_m()[0].copy()
    world.step(2.0)
    np.testing.assert_allclose(world.positions_m()[0], held_m, atol=0.01)
    np.testing.assert_allclose(world.positions_m()[1], [5.0, 0.0, 3.0], atol=1e-9)  # the other one held still


def test_point_velocity_settles_within_a_few_physics_steps():
    world = _world(("point", (0.0, 0.0, 1.0)), physics_hz=200.0)
    world.set_velocity_command(0, np.array([0.0, -2.0, 0.5]))
    world.step(3 / 200.0)
    np.testing.assert_allclose(world.velocities_mps()[0], [0.0, -2.0, 0.5], rtol=0.02)


def test_point_yaw_rate_turns_and_state_is_consistent():
    world = _world(("point", (0.0, 0.0, 1.0)))
    world.set_velocity_command(0, np.zeros(3), yaw_rate_rps=0.5)
    world.step(1.0)
    assert _yaw_rad(world, 0) == pytest.approx(0.5, abs=0.01)
    state = world.vehicle_state(0)
    assert state.angular_velocity_body_rps[2] == pytest.approx(0.5, rel=0.01)
    w, x, y, z = state.quaternion_wxyz
    assert 2.0 * math.atan2(z, w) == pytest.approx(0.5, abs=0.01)
    np.testing.assert_allclose(state.specific_force_body_mps2, [0.0, 0.0, 9.80665], atol=1e-6)
    assert state.armed and not state.landed


def test_point_takeoff_and_land():
    world = _world(("point", (1.0, 2.0, 1.0)))
    world.land(0)
    world.step(3.0)
    state = world.vehicle_state(0)
    assert state.landed and not state.armed and state.position_m[2] < 0.05
    world.takeoff(0, 1.5)
    world.step(3.0)
    state = world.vehicle_state(0)
    assert state.armed and not state.landed
    np.testing.assert_allclose(state.position_m, [1.0, 2.0, 1.5], atol=0.05)


# ---- quadrotors -------------------------------------------------------------------------------
@pytest.mark.slow
def test_quadrotor_spawned_airborne_hovers():
    world = _world(("quadrotor", (1.0, -1.0, 2.0)))
    state = world.vehicle_state(0)
    assert state.armed and not state.landed
    worst_m = 0.0
    for _ in range(50):
        world.step(0.1)
        worst_m = max(worst_m, float(np.linalg.norm(world.positions_m()[0] - [1.0, -1.0, 2.0])))
    assert worst_m < 0.05
    np.testing.assert_allclose(world.vehicle_state(0).specific_force_body_mps2, [0.0, 0.0, 9.80665], atol=0.05)


def test_quadrotor_tracks_a_velocity_setpoint():
    world = _world(("quadrotor", (0.0, 0.0, 2.0)))
    world.set_velocity_command(0, np.array([1.0, 0.0, 0.0]))
    tilts_deg = []
    for _ in range(20):
        world.step(0.1)
        tilts_deg.append(math.degrees(math.acos(world.rotations_world_body()[0][2, 2])))
    assert max(tilts_deg) <= 30.5
    errors_mps = []
    for _ in range(10):
        world.step(0.1)
        errors_mps.append(np.linalg.norm(world.velocities_mps()[0] - [1.0, 0.0, 0.0]))
    assert max(errors_mps) < 0.05
    assert abs(world.positions_m()[0][2] - 2.0) < 0.05


@pytest.mark.slow
def test_quadrotor_yaw_rate_command_turns_it():
    world = _world(("quadrotor", (0.0, 0.0, 2.0)))
    world.set_velocity_command(0, np.zeros(3), yaw_rate_rps=0.5)
    world.step(2.0)
    assert _yaw_rad(world, 0) == pytest.approx(1.0, abs=0.15)
    assert world.vehicle_state(0).angular_velocity_body_rps[2] == pytest.approx(0.5, abs=0.05)
    world.hold(0)
    world.step(2.0)
    assert abs(world.vehicle_state(0).angular_velocity_body_rps[2]) < 0.02
    assert np.linalg.norm(world.positions_m()[0] - [0.0, 0.0, 2.0]) < 0.1


@pytest.mark.slow
def test_quadrotor_takes_off_from_the_ground_and_lands_disarmed():
    world = _world(("quadrotor", (3.0, 0.0, 0.0)))
    state = world.vehicle_state(0)
    assert state.landed and not state.armed
    world.set_velocity_command(0, np.array([0.0, 0.0, 1.0]))  # ignored while disarmed
    world.step(1.0)
    assert world.vehicle_state(0).landed and world.positions_m()[0][2] < 0.2
    world.takeoff(0, 2.0)
    world.step(4.0)
    worst_m = 0.0
    for _ in range(20):
        world.step(0.1)
        worst_m = max(worst_m, float(np.linalg.norm(world.positions_m()[0] - [3.0, 0.0, 2.0])))
    assert worst_m < 0.1
    state = world.vehicle_state(0)
    assert state.armed and not state.landed
    world.land(0)
    world.step(7.0)
    state = world.vehicle_state(0)
    assert state.landed and not state.armed
    assert state.position_m[2] < 0.2 and np.linalg.norm(state.velocity_world_mps) < 0.01
    assert np.all(world.data.ctrl == 0.0)


def test_lockstep_runs_are_bit_for_bit_reproducible():
    runs = []
    for _ in range(2):
        world = _world(("quadrotor", (0.0, 0.0, 2.0)), ("point", (1.0, 0.0, 1.0)))
        world.set_velocity_command(0, np.array([0.5, -0.2, 0.1]), yaw_rate_rps=0.3)
        world.set_velocity_command(1, np.array([0.1, 0.2, 0.0]))
        world.step(1.0)
        runs.append(np.concatenate((world.positions_m().ravel(), world.rotations_world_body().ravel())))
        world.close()
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("kind,count", [("point", 100), ("quadrotor", 7)])
def test_throughput_is_printed_for_the_steps_really_taken(kind, count, capsys):
    vehicles = tuple((kind, (float(i % 10), float(i // 10), 2.0)) for i in range(count))
    world = _world(*vehicles)
    world.step(0.02)
    start_s = time.perf_counter()
    world.step(1.0)
    elapsed_s = time.perf_counter() - start_s
    # the figure is for 500 physics steps: MuJoCo's clock moved by exactly 510 of its timesteps (10 + 500)
    assert world.step_count == 510
    assert math.isclose(world.time_s, 510 * world.model.opt.timestep, rel_tol=0, abs_tol=1e-9)
    assert elapsed_s > 0.0
    with capsys.disabled():
        print(f"\n{count} {kind} vehicles at 500 Hz: {500 / elapsed_s:.0f} physics steps/s ({1.0 / elapsed_s:.1f}x real time)")


@pytest.mark.parametrize("physics_hz", [200.0, 1000.0])
@pytest.mark.slow
def test_quadrotor_respects_the_tilt_and_speed_limits_at_any_physics_rate(physics_hz):
    world = _world(("quadrotor", (0.0, 0.0, 2.0)), physics_hz=physics_hz)
    world.set_velocity_command(0, np.array([8.0, 3.0, 0.0]), yaw_rate_rps=1.0)
    tilts_deg, heights_m = [], []
    for _ in range(30):
        world.step(0.1)
        tilts_deg.append(math.degrees(math.acos(world.rotations_world_body()[0][2, 2])))
        heights_m.append(world.positions_m()[0][2])
    assert 20.0 < max(tilts_deg) <= 30.5
    assert max(abs(h - 2.0) for h in heights_m) < 0.05
    assert np.linalg.norm(world.velocities_mps()[0][:2]) == pytest.approx(5.0, abs=0.05)


@pytest.mark.slow
def test_quadrotor_disarmed_in_flight_falls_and_reports_landed():
    world = _world(("quadrotor", (0.0, 0.0, 1.0)))
    world.disarm(0)
    world.step(2.0)
    state = world.vehicle_state(0)
    assert state.landed and not state.armed and state.position_m[2] < 0.2
    world.takeoff(0, 1.0)
    world.step(4.0)
    assert world.positions_m()[0][2] == pytest.approx(1.0, abs=0.05)


def test_vehicle_states_match_vehicle_state_of_each_vehicle():
    world = _world(("point", (0.0, 0.0, 0.0)), ("quadrotor", (2.0, 0.0, 0.0)), ("point", (0.0, 3.0, 0.0)))
    world.arm(1)
    world.takeoff(1, 1.0)
    world.set_velocity_command(0, np.array([0.5, -0.2, 0.0]), 0.3)
    world.step(0.3)
    states = world.vehicle_states()
    for i in range(3):
        one = world.vehicle_state(i)
        np.testing.assert_allclose(states.positions_m[i], one.position_m, atol=1e-12)
        np.testing.assert_allclose(states.velocities_world_mps[i], one.velocity_world_mps, atol=1e-12)
        np.testing.assert_allclose(states.quaternions_wxyz[i], one.quaternion_wxyz, atol=1e-12)
        np.testing.assert_allclose(states.angular_velocities_body_rps[i], one.angular_velocity_body_rps, atol=1e-12)
        np.testing.assert_allclose(states.specific_forces_body_mps2[i], one.specific_force_body_mps2, atol=1e-9)
        assert (states.armed[i], states.landed[i]) == (one.armed, one.landed)
