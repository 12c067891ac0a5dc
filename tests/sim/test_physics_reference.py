"""PhysicsWorld's optimised stepping and batched commands against the plain per-step, per-vehicle reference."""

import math

import mujoco
import numpy as np
import pytest

from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec
from sim.quadrotor_autopilot import FlightMode, Guidance, wrap_angle_rad

RED = (1.0, 0.0, 0.0, 1.0)
_IDLE, _VELOCITY, _HOLD, _TAKEOFF, _LAND = (int(mode) for mode in FlightMode)


# ---- the plain versions the optimised code replaced -----------------------------------------------
def _reference_setpoints(guidance: Guidance, position_m: np.ndarray, yaw_rad: np.ndarray):
    """Guidance.setpoints as it was: every mode's work for every vehicle at every call."""
    params = guidance.params
    mode = guidance.mode
    velocity_mps = guidance.velocity_command_world_mps.copy()
    yaw_rate_rps = guidance.yaw_rate_command_rps.copy()
    tracking = mode >= _HOLD
    if tracking.any():
        with np.errstate(invalid="ignore"):
            position_velocity_mps = params.position_gain_per_s * (guidance.target_position_m - position_m)
        yaw_velocity_rps = params.yaw_gain_per_s * wrap_angle_rad(guidance.target_yaw_rad - yaw_rad)
        velocity_mps[tracking] = position_velocity_mps[tracking]
        yaw_rate_rps[tracking] = yaw_velocity_rps[tracking]
        taking_off = mode == _TAKEOFF
        if taking_off.any():
            reached = taking_off & (
                np.abs(guidance.target_position_m[:, 2] - position_m[:, 2]) < params.takeoff_tolerance_m
            )
            mode[reached] = _HOLD
    idle = mode == _IDLE
    velocity_mps[idle] = 0.0
    yaw_rate_rps[idle] = 0.0
    horizontal_mps = np.hypot(velocity_mps[:, 0], velocity_mps[:, 1])
    too_fast = horizontal_mps > params.max_horizontal_speed_mps
    if too_fast.any():
        velocity_mps[too_fast, :2] *= (params.max_horizontal_speed_mps / horizontal_mps[too_fast])[:, None]
    lowest_mps = np.where(mode == _LAND, -params.land_speed_mps, -params.max_descent_speed_mps)
    highest_mps = np.where(mode == _TAKEOFF, params.takeoff_climb_speed_mps, params.max_climb_speed_mps)
    velocity_mps[:, 2] = np.minimum(np.maximum(velocity_mps[:, 2], lowest_mps), highest_mps)
    yaw_rate_rps = np.minimum(np.maximum(yaw_rate_rps, -params.max_yaw_rate_rps), params.max_yaw_rate_rps)
    return velocity_mps, yaw_rate_rps


def _reference_apply_controls(world: PhysicsWorld) -> None:
    """PhysicsWorld's controls as they were: gather, full point autopilot, scatter, at every physics step."""
    data, points, quadrotors = world.data, world.bind("point"), world.bind("quadrotor")
    if len(points.indices):
        autopilot = world.point_autopilot
        joint_positions = data.qpos[points.qpos_addresses]
        position_m = points.origin_m + joint_positions[:, :3]
        velocity_mps, yaw_rate_rps = _reference_setpoints(autopilot.guidance, position_m, joint_positions[:, 3])
        landing = autopilot.guidance.mode == _LAND
        if landing.any():
            down = landing & (position_m[:, 2] <= autopilot.rest_height_m)
            autopilot.guidance.mode[down] = _IDLE
            autopilot.landed[down] = True
            autopilot.armed[down] = False
        data.ctrl[points.actuator_ids] = np.concatenate((velocity_mps, yaw_rate_rps[:, None]), axis=1)
    if len(quadrotors.indices):
        data.ctrl[quadrotors.motor_ids] = world.quadrotor_autopilot.motor_thrusts_n(
            data.xpos[quadrotors.body_ids],
            data.qvel[quadrotors.linear_dof_addresses],
            data.xmat[quadrotors.body_ids].reshape(-1, 3, 3),
            data.qvel[quadrotors.angular_dof_addresses],
        )


def _reference_step(world: PhysicsWorld, duration_s: float) -> None:
    """PhysicsWorld.step as it was: the plain controls at every physics step, then kinematics for truth."""
    model, data = world.model, world.data
    for _ in range(round(duration_s * world.spec.physics_hz)):
        mujoco.mj_step1(model, data)
        _reference_apply_controls(world)
        mujoco.mj_step2(model, data)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)


def _reference_world(spec: WorldSpec) -> PhysicsWorld:
    world = PhysicsWorld(spec)
    guidance = world.quadrotor_autopilot.guidance
    guidance.setpoints = lambda position_m, yaw_rad: _reference_setpoints(guidance, position_m, yaw_rad)
    world.step = lambda duration_s: _reference_step(world, duration_s)
    return world


def _state(world: PhysicsWorld) -> list[np.ndarray]:
    point, quad = world.point_autopilot, world.quadrotor_autopilot
    return [
        world.data.qpos.copy(), world.data.qvel.copy(), world.data.ctrl.copy(), world.data.xpos.copy(),
        point.guidance.mode.copy(), point.armed.copy(), point.landed.copy(),
        quad.guidance.mode.copy(), quad.armed.copy(), quad.landed.copy(),
    ]


def _mixed_spec() -> WorldSpec:
    """Point vehicles on the ground and in the air, interleaved with quadrotors (on the ground and in the air)."""
    kinds = ["point", "quadrotor", "point", "point", "quadrotor", "point", "point", "point", "quadrotor", "point"]
    heights_m = [0.0, 0.0, 1.0, 0.02, 1.5, 2.0, 0.5, 1.0, 1.0, 0.0]
    vehicles = tuple(
        VehicleSpec(i, kind, (1.5 * i, 0.5 * (i % 3), height_m), RED, initial_yaw_rad=0.3 * i)
        for i, (kind, height_m) in enumerate(zip(kinds, heights_m))
    )
    return WorldSpec(vehicles=vehicles, physics_hz=200.0)


# Commands at given control steps: every mode, take-offs and landings that finish mid-call, fast and steep
# velocity commands (clipped), a repeated index in one batch, and a disarmed quadrotor that ignores its command.
_SCRIPT = {
    0: [("takeoff", 0, 1.0), ("takeoff", 1, 1.2), ("velocity", 2, (7.0, -4.0, 3.0), 1.0),
        ("velocity", 4, (0.5, 0.2, 0.0), 3.0), ("land", 5), ("velocity", 6, (0.1, 0.0, -3.0), -0.4),
        ("takeoff", 9, 0.3)],
    8: [("land", 9)],
    5: [("velocity", 7, (0.3, 0.3, 0.0), 0.2), ("velocity", 7, (-0.3, 0.1, 0.2), -2.5), ("hold", 2)],
    10: [("disarm", 8), ("velocity", 8, (1.0, 0.0, 0.0), 0.0), ("velocity", 3, (0.0, 0.0, 0.5), 0.0)],
    20: [("land", 0), ("hold", 6), ("land", 4)],
    25: [("velocity", 9, (0.2, 0.0, 0.0), 0.1)],
    30: [("takeoff", 5, 0.8), ("velocity", 0, (0.1, 0.1, 0.0), 0.0), ("arm", 8)],
}


def _run_script(world: PhysicsWorld, step_s: float, steps: int, batched: bool) -> list[list[np.ndarray]]:
    states = []
    for k in range(steps):
        velocity_batch = []
        for command in _SCRIPT.get(k, []):
            verb, index = command[0], command[1]
            if verb == "velocity":
                if batched:
                    velocity_batch.append((index, command[2], command[3]))
                else:
                    world.set_velocity_command(index, np.array(command[2]), command[3])
            elif verb in ("takeoff",):
                world.takeoff(index, command[2])
            else:
                getattr(world, verb)(index)
        if velocity_batch:
            world.set_velocity_commands(
                np.array([i for i, _, _ in velocity_batch]),
                np.array([v for _, v, _ in velocity_batch]),
                np.array([r for _, _, r in velocity_batch]),
            )
        world.step(step_s)
        states.append(_state(world))
    return states


@pytest.mark.parametrize("contiguous_views", [True, False])
def test_stepping_matches_the_reference_bit_for_bit(contiguous_views):
    spec = _mixed_spec()
    world, reference = PhysicsWorld(spec), _reference_world(spec)
    if not contiguous_views:  # the gather/scatter fallback for points whose joints are not one block
        points = world.bind("point")
        points.qpos_block = points.ctrl_block = None
    modes_seen = set()
    for got, expected in zip(_run_script(world, 0.05, 40, batched=False), _run_script(reference, 0.05, 40, False)):
        for got_array, expected_array in zip(got, expected):
            np.testing.assert_array_equal(got_array, expected_array)
        modes_seen.update(got[4].tolist())
    assert modes_seen == {_IDLE, _VELOCITY, _HOLD, _TAKEOFF, _LAND}
    world.close()
    reference.close()


def test_batched_velocity_commands_equal_one_by_one():
    spec = _mixed_spec()
    one_by_one, batched = PhysicsWorld(spec), PhysicsWorld(spec)
    for got, expected in zip(_run_script(batched, 0.05, 40, True), _run_script(one_by_one, 0.05, 40, False)):
        for got_array, expected_array in zip(got, expected):
            np.testing.assert_array_equal(got_array, expected_array)


def test_a_batch_sets_every_field_a_single_command_sets():
    spec = _mixed_spec()
    one_by_one, batched = PhysicsWorld(spec), PhysicsWorld(spec)
    for world in (one_by_one, batched):
        world.disarm(4)  # a disarmed quadrotor in the air ignores its command
        world.land(5)
    rng = np.random.default_rng(3)
    indices = rng.permutation(np.concatenate((np.arange(10), [3, 1, 3])))
    velocities = rng.normal(size=(len(indices), 3))
    yaw_rates = rng.normal(size=len(indices))
    for index, velocity, yaw_rate in zip(indices, velocities, yaw_rates):
        one_by_one.set_velocity_command(int(index), velocity, float(yaw_rate))
    batched.set_velocity_commands(indices, velocities, yaw_rates)
    for autopilot in ("point_autopilot", "quadrotor_autopilot"):
        expected, got = getattr(one_by_one, autopilot), getattr(batched, autopilot)
        for field in ("mode", "velocity_command_world_mps", "yaw_rate_command_rps"):
            np.testing.assert_array_equal(getattr(got.guidance, field), getattr(expected.guidance, field))
        np.testing.assert_array_equal(got.landed, expected.landed)
        np.testing.assert_array_equal(got.armed, expected.armed)
    assert batched.quadrotor_autopilot.guidance.mode[1] != _VELOCITY  # vehicle 4 is quadrotor row 1


def test_bad_batches_are_rejected_before_anything_is_applied():
    world = PhysicsWorld(_mixed_spec())
    before = _state(world)
    good_v, good_r = np.zeros((2, 3)), np.zeros(2)
    cases = [
        ((np.array([0, 10]), good_v, good_r), "vehicle indices must be in 0..9: got \\[10\\]"),
        ((np.array([-1, 2]), good_v, good_r), "got \\[-1\\]"),
        ((np.array([0.0, 1.0]), good_v, good_r), "indices must be a 1-D array of integers"),
        ((np.array([[0, 1]]), good_v, good_r), "indices must be a 1-D array of integers"),
        ((np.array([0, 1]), np.zeros((2, 2)), good_r), "velocities_world_mps must have shape \\(2, 3\\)"),
        ((np.array([0, 1]), good_v, np.zeros(3)), "yaw_rates_rps must have shape \\(2,\\)"),
        ((np.array([0, 1]), np.array([[0.0, math.nan, 0.0], [0.0, 0.0, 0.0]]), good_r), "must be finite.*\\[0\\]"),
        ((np.array([0, 1]), good_v, np.array([0.0, math.inf])), "must be finite.*vehicles \\[1\\]"),
    ]
    for arguments, message in cases:
        with pytest.raises(ValueError, match=message):
            world.set_velocity_commands(*arguments)
    world.set_velocity_commands(np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros(0))
    world.set_velocity_commands([], np.zeros((0, 3)), [])
    for got, expected in zip(_state(world), before):
        np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("modes_drawn_from", [tuple(FlightMode), (_HOLD, _TAKEOFF, _LAND), (_IDLE, _VELOCITY)])
def test_guidance_setpoints_equal_the_reference_for_all_rows_and_for_some(modes_drawn_from):
    rng = np.random.default_rng(len(modes_drawn_from))
    count = 60
    guidances = [Guidance(count) for _ in range(3)]  # the reference, all rows, some rows
    modes = rng.choice(np.array(modes_drawn_from, dtype=np.int64), count)
    fields = {
        "mode": modes,
        "velocity_command_world_mps": rng.normal(0.0, 4.0, (count, 3)),
        "yaw_rate_command_rps": rng.normal(0.0, 3.0, count),
        "target_position_m": rng.normal(0.0, 3.0, (count, 3)),
        "target_yaw_rad": rng.uniform(-4.0, 4.0, count),
    }
    fields["target_position_m"][modes == _LAND, 2] = -math.inf
    for guidance in guidances:
        for field, value in fields.items():
            getattr(guidance, field)[:] = value
    position_m = fields["target_position_m"] + rng.normal(0.0, 0.04, (count, 3))  # some take-offs finish
    position_m[:, 2] = np.where(np.isinf(position_m[:, 2]), 0.3, position_m[:, 2])
    yaw_rad = rng.uniform(-math.pi, math.pi, count)
    reference, everyone, some = guidances
    expected_velocity_mps, expected_yaw_rate_rps = _reference_setpoints(reference, position_m, yaw_rad)
    velocity_mps, yaw_rate_rps = everyone.setpoints(position_m, yaw_rad)
    np.testing.assert_array_equal(velocity_mps, expected_velocity_mps)
    np.testing.assert_array_equal(yaw_rate_rps, expected_yaw_rate_rps)
    np.testing.assert_array_equal(everyone.mode, reference.mode)
    for selection in (rng.random(count) < 0.5, modes >= _HOLD, modes < _HOLD):
        rows = np.flatnonzero(selection)
        some.mode[:] = modes
        some_velocity_mps, some_yaw_rate_rps, counts = some.setpoints_and_mode_counts(
            position_m[rows], yaw_rad[rows], rows
        )
        np.testing.assert_array_equal(some_velocity_mps, expected_velocity_mps[rows])
        np.testing.assert_array_equal(some_yaw_rate_rps, expected_yaw_rate_rps[rows])
        assert counts == np.bincount(modes[rows], minlength=len(FlightMode)).tolist()
        np.testing.assert_array_equal(some.mode[rows], reference.mode[rows])
        np.testing.assert_array_equal(np.delete(some.mode, rows), np.delete(modes, rows))
    if _TAKEOFF in modes_drawn_from:
        assert (reference.mode != modes).any()  # a take-off finished
