"""The world's measurements of MAVLink-flown vehicles and of the [target]: camera frames stamped on each autopilot's
clock, as senses are; the target measured relative to each robot (body-frame bearing and range), which a robot that
places it with its true pose turns back into exactly the world-frame measurement."""

import os
import socket

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from sim.target import Target, TargetSpec
from sim.world_config import WorldConfig
from sim.world_process import World
from transport.messages import CameraMsg, SenseMsg, decode


class _Inbox:
    def drain(self) -> list:
        return []


class _Publisher:
    def __init__(self, key: str, sent: dict) -> None:
        self.key, self.sent = key, sent

    def put(self, payload: bytes) -> None:
        self.sent.setdefault(self.key, []).append(payload)


class _Transport:
    """What the world asks of a transport, keeping every put by key."""

    def __init__(self) -> None:
        self.sent: dict[str, list[bytes]] = {}

    def subscribe(self, key, **_):
        return _Inbox()

    poll = watch_liveliness = subscribe

    def publisher(self, key: str) -> _Publisher:
        return _Publisher(key, self.sent)


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _world(sensing: str, endpoints: bool) -> tuple[World, _Transport]:
    positions = ((0.0, 0.0, 2.0), (3.0, 0.0, 2.0), (0.0, 3.0, 2.0))
    config = WorldConfig(swarm="stamps", vehicle="quadrotor", initial_positions_m=positions,
                         neighbours=((1, 2), (0, 2), (0, 1)), sensing=sensing, camera_every_steps=1, lockstep=False,
                         target=TargetSpec(path="circle", center_m=(1.0, 1.0), radius_m=1.0, every_steps=1),
                         mavlink_endpoints=tuple(f"udpout:127.0.0.1:{_udp_port()}" for _ in positions) if endpoints
                         else ())
    transport = _Transport()
    return World(config, transport), transport


@pytest.mark.parametrize("endpoints", [True, False])
def test_each_frame_carries_its_autopilot_s_clock_and_the_target_iteration(endpoints):
    world, transport = _world("vision", endpoints)
    try:
        world._started = True
        world.physics.step(0.3)  # the autopilots' clocks run on from their boot
        world._publish()
        frames = [decode(p, CameraMsg) for i in range(3) for p in transport.sent[f"zf/stamps/vehicle/{i}/camera"]]
        assert [f.agent for f in frames] == [0, 1, 2]
        assert all(f.target_k == world.target.iteration == 0 for f in frames)
        if endpoints:  # as an autopilot-triggered capture is stamped: its time since boot, the senses' clock
            now_s = world._autopilots_now_s()
            assert [f.vehicle_time_s for f in frames] == pytest.approx([e.clock_s(now_s) for e in world.endpoints])
            assert all(f.vehicle_time_s >= 0.3 for f in frames)
        else:
            assert all(f.vehicle_time_s == -1.0 for f in frames)  # a simulated vehicle over Zenoh: step pairing
    finally:
        world.close()


def test_the_geometric_target_is_a_body_frame_bearing_and_range_that_puts_back_the_world_measurement():
    world, transport = _world("geometric", False)
    try:
        world._started = True
        world.physics.set_velocity_command(1, np.array([1.0, 0.5, 0.0]), 0.8)  # tilted and turned
        world.physics.step(0.4)
        twin = Target(world.target.spec, world.config.control_period_s, world.config.seed)  # the same seeded draws
        world._publish()
        senses = [decode(transport.sent[f"zf/stamps/vehicle/{i}/sense"][-1], SenseMsg) for i in range(3)]
        twin.advance_to(0)
        expected = twin.measure(world.physics.positions_m())
        positions, rotations = world.physics.positions_m(), world.physics.rotations_world_body()
        assert abs(np.degrees(np.arccos(rotations[1][2, 2]))) > 0.5  # vehicle 1 is tilted: the body frame matters
        for i, sense in enumerate(senses):
            assert sense.target_k == 0 and len(sense.target_bearing_body) == 3
            placed = positions[i] + rotations[i] @ (sense.target_range_m * np.asarray(sense.target_bearing_body))
            assert placed[:2] == pytest.approx(expected[i], abs=1e-9)
            # control: the same bearing read as if it were in the world frame misses by the vehicle's turn
            if i == 1:
                unrotated = positions[i] + sense.target_range_m * np.asarray(sense.target_bearing_body)
                assert np.linalg.norm(unrotated[:2] - expected[i]) > 0.05
    finally:
        world.close()
