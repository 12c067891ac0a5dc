"""Omni and unicycle ground bases in MuJoCo: world-velocity setpoints (a law's) and body twists (a cmd_vel), the
unicycle's no-sideways constraint at every physics step, the base's limits, hold and take-off on the ground."""

import math

import numpy as np
import pytest

from control.ground_drive import GroundLimits
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec

LIMITS = GroundLimits(max_speed_mps=0.5, max_yaw_rate_rps=1.5, lookahead_m=0.2)


def _world(kind: str, yaw: float = 0.0) -> PhysicsWorld:
    spec = WorldSpec((VehicleSpec(0, kind, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 1.0), initial_yaw_rad=yaw),))
    return PhysicsWorld(spec, ground_limits=LIMITS)


def _yaw(world) -> float:
    r = world.rotations_world_body()[0]
    return math.atan2(r[1, 0], r[0, 0])


def _lateral_speeds(world, seconds: float) -> list[float]:
    """|body-frame sideways speed| after each control period of 20 ms."""
    out = []
    for _ in range(int(seconds / 0.02)):
        world.step(0.02)
        r, v = world.rotations_world_body()[0], world.velocities_mps()[0]
        out.append(abs((r.T @ v)[1]))
    return out


def test_omni_base_follows_a_world_velocity_within_its_speed_limit():
    world = _world("omni", yaw=1.0)
    world.set_velocity_command(0, np.array([0.3, -0.2, 0.7]), 0.4)  # vz is dropped: a ground base
    world.step(1.0)
    np.testing.assert_allclose(world.velocities_mps()[0], [0.3, -0.2, 0.0], atol=1e-3)
    assert _yaw(world) == pytest.approx(1.4, abs=0.01)
    world.set_velocity_command(0, np.array([3.0, 4.0, 0.0]), 9.0)
    world.step(0.5)
    np.testing.assert_allclose(world.velocities_mps()[0], [0.3, 0.4, 0.0], atol=1e-3)  # 0.5 m/s, direction kept
    assert world.vehicle_state(0).angular_velocity_body_rps[2] == pytest.approx(1.5, abs=1e-3)
    assert world.positions_m()[0, 2] == pytest.approx(0.0, abs=1e-6)


def test_unicycle_never_moves_sideways_and_turns_towards_the_laws_velocity():
    world = _world("unicycle", yaw=math.pi / 2)  # facing +y, asked to go +x
    world.set_velocity_command(0, np.array([0.3, 0.0, 0.0]), 0.0)
    assert max(_lateral_speeds(world, 4.0)) < 1e-3
    assert abs(_yaw(world)) < 0.05
    assert world.velocities_mps()[0, 0] == pytest.approx(0.3, abs=0.01)
    # the control experiment: a point vehicle under the same command moves sideways at once
    point = _world("point", yaw=math.pi / 2)
    point.set_velocity_command(0, np.array([0.3, 0.0, 0.0]), 0.0)
    assert max(_lateral_speeds(point, 0.2)) > 0.25


def test_body_twists_drive_both_kinds_and_a_unicycle_drops_the_sideways_part():
    for kind, expected in (("omni", (0.2, 0.1)), ("unicycle", (0.2, 0.0))):
        world = _world(kind, yaw=math.pi / 2)
        world.set_body_twist(0, 0.2, 0.1, 0.0)
        world.step(0.5)
        r, v = world.rotations_world_body()[0], world.velocities_mps()[0]
        np.testing.assert_allclose((r.T @ v)[:2], expected, atol=1e-3)
    with pytest.raises(ValueError, match="not a ground base"):
        _world("point").set_body_twist(0, 0.1, 0.0, 0.0)


def test_hold_and_land_stop_a_ground_base_and_takeoff_leaves_it_on_the_ground():
    world = _world("unicycle")
    world.set_body_twist(0, 0.4, 0.0, 0.5)
    world.step(0.5)
    world.hold(0)
    world.step(0.1)
    assert np.linalg.norm(world.velocities_mps()[0]) < 1e-3
    world.takeoff(0, 2.0)
    world.set_body_twist(0, 0.4, 0.0, 0.0)
    world.land(0)
    world.step(0.5)
    assert np.linalg.norm(world.velocities_mps()[0]) < 1e-3 and world.positions_m()[0, 2] == pytest.approx(0.0)


@pytest.mark.slow
def test_ground_bases_beside_points_and_quadrotors_in_one_batch():
    spec = WorldSpec(tuple(VehicleSpec(i, kind, (2.0 * i, 0.0, 1.0 if kind == "quadrotor" else 0.0),
                                       (1.0, 0.0, 0.0, 1.0))
                           for i, kind in enumerate(("point", "omni", "quadrotor", "unicycle"))))
    world = PhysicsWorld(spec, ground_limits=LIMITS)
    world.set_velocity_commands(np.arange(4), np.tile([0.2, 0.1, 0.0], (4, 1)), np.zeros(4))
    world.step(2.0)
    v = world.velocities_mps()
    np.testing.assert_allclose(v[[0, 1, 2], :2], np.tile([0.2, 0.1], (3, 1)), atol=0.02)
    assert abs(math.atan2(v[3, 1], v[3, 0]) - math.atan2(0.1, 0.2)) < 0.1  # the unicycle turned to the velocity
