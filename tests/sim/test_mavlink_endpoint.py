"""MavlinkEndpoint over real UDP on loopback, driven by a raw pymavlink client: frames, rules, timeouts, junk."""

import math
import os
import socket

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from sim.mavlink_endpoint import (ARDU_GUIDED, PX4_AUTO_LOITER, PX4_OFFBOARD, MavlinkEndpoint,  # noqa: E402
                                  euler_ned_frd_rad)
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec  # noqa: E402

mavlink = mavutil.mavlink
RED = (1.0, 0.0, 0.0, 1.0)
VELOCITY_ONLY = 0x0DC7


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Rig:
    """A world with one quadrotor, its endpoint (udpout) and a raw client listening (udpin)."""

    def __init__(self, autopilot: str, position_m=(0.0, 0.0, 0.0), **endpoint_options) -> None:
        self.world = PhysicsWorld(WorldSpec(vehicles=(VehicleSpec(0, "quadrotor", position_m, RED),)))
        port = free_udp_port()
        self.client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        options = {"ready_delay_s": 0.0, "estimate_delay_s": 0.0, **endpoint_options}  # booted, unless a test asks
        self.endpoint = MavlinkEndpoint(self.world, 0, f"udpout:127.0.0.1:{port}", autopilot, **options)
        self.received: list = []
        self.run(0.1)
        if endpoint_options.get("streams_on_request", True):
            self.ask(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 25.0)  # as a ground station does
            self.ask(mavlink.MAVLINK_MSG_ID_ATTITUDE, 25.0)

    def ask(self, message_id: int, rate_hz: float) -> int | None:
        """SET_MESSAGE_INTERVAL; the result of its COMMAND_ACK."""
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1.0e6 / rate_hz)

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / 0.02)):
            self.world.step(0.02)
            self.endpoint.poll(self.world.time_s)
            while (msg := self.client.recv_msg()) is not None:
                self.received.append(msg)

    def last(self, kind: str):
        return next(m for m in reversed(self.received) if m.get_type() == kind)

    def command(self, command: int, *params: float, target: int = 1) -> int | None:
        """Send a COMMAND_LONG and return the result of its COMMAND_ACK (None if no ACK came)."""
        params = (list(params) + [0.0] * 7)[:7]
        self.received.clear()
        self.client.mav.command_long_send(target, 1, command, 0, *params)
        self.run(0.06)
        acks = [m for m in self.received if m.get_type() == "COMMAND_ACK" and m.command == command]
        return acks[-1].result if acks else None

    def set_mode(self, main: float, sub: float = 0.0) -> int | None:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def velocity_ned(self, vx: float, vy: float, vz: float) -> None:
        self.client.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY,
                                                           0, 0, 0, vx, vy, vz, 0, 0, 0, 0, 0)

    def stream(self, seconds: float, v=(0.0, 0.0, 0.0)) -> None:
        for _ in range(round(seconds / 0.1)):
            self.velocity_ned(*v)
            self.run(0.1)

    def close(self) -> None:
        self.endpoint.close()
        self.client.close()
        self.world.close()


@pytest.fixture
def rig_factory():
    rigs = []

    def make(autopilot: str, position_m=(0.0, 0.0, 0.0), **endpoint_options) -> Rig:
        rigs.append(Rig(autopilot, position_m, **endpoint_options))
        return rigs[-1]

    yield make
    for rig in rigs:
        rig.close()


def test_euler_conversion_enu_flu_to_ned_frd():
    yaw_enu = math.radians(30.0)
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    roll, pitch, yaw = euler_ned_frd_rad(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert yaw == pytest.approx(math.pi / 2 - yaw_enu)
    # Left side up in FLU (rotation about +x by +10 deg) is right side down: a positive FRD roll.
    a = math.radians(10.0)
    rotation_x = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]])
    roll, pitch, yaw = euler_ned_frd_rad(rotation_x)
    assert roll == pytest.approx(math.radians(10.0))
    assert yaw == pytest.approx(math.pi / 2)


def test_telemetry_is_mavlink2_ned_with_heartbeat_mode_and_armed_flag(rig_factory):
    rig = rig_factory("ardupilot", position_m=(1.0, 2.0, 3.0))  # airborne: armed, LOITER
    rig.received.clear()
    rig.run(1.0)
    kinds = [m.get_type() for m in rig.received]
    assert 20 <= kinds.count("LOCAL_POSITION_NED") <= 50 and kinds.count("ATTITUDE") == kinds.count("LOCAL_POSITION_NED")
    assert 1 <= kinds.count("HEARTBEAT") <= 2
    heartbeat = rig.last("HEARTBEAT")
    assert heartbeat.get_srcSystem() == 1 and heartbeat.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and heartbeat.custom_mode == 5
    assert all(m.get_msgbuf()[0] == 0xFD for m in rig.received)  # MAVLink 2 framing
    position = rig.last("LOCAL_POSITION_NED")
    assert (position.x, position.y, position.z) == pytest.approx((2.0, 1.0, -3.0), abs=0.02)
    assert rig.last("ATTITUDE").yaw == pytest.approx(math.pi / 2, abs=0.01)  # ENU yaw 0 = facing east


@pytest.mark.slow
def test_ardupilot_rules_acks_and_velocity_in_ned(rig_factory):
    rig = rig_factory("ardupilot")
    assert rig.command(31999) == mavlink.MAV_RESULT_UNSUPPORTED  # unknown command
    assert rig.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0) == mavlink.MAV_RESULT_DENIED  # disarmed
    assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert rig.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0) == mavlink.MAV_RESULT_DENIED  # STABILIZE
    assert rig.set_mode(ARDU_GUIDED) == mavlink.MAV_RESULT_ACCEPTED
    assert rig.set_mode(99) == mavlink.MAV_RESULT_UNSUPPORTED
    assert rig.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0) == mavlink.MAV_RESULT_ACCEPTED
    rig.run(4.0)
    assert rig.world.vehicle_state(0).position_m[2] == pytest.approx(2.0, abs=0.1)
    rig.stream(2.0, v=(1.0, 0.0, 0.0))  # north in NED = +y in ENU
    velocity = rig.world.vehicle_state(0).velocity_world_mps
    assert velocity == pytest.approx([0.0, 1.0, 0.0], abs=0.1)
    assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mavlink.MAV_RESULT_DENIED  # in flight, no force
    # The setpoint timeout: still moving 2.5 s after the last setpoint, stopped after 3 s.
    rig.run(2.5)
    assert np.linalg.norm(rig.world.vehicle_state(0).velocity_world_mps) > 0.8
    rig.run(2.5)
    assert np.linalg.norm(rig.world.vehicle_state(0).velocity_world_mps) < 0.2
    assert rig.endpoint.counters["setpoint_timeouts"] == 1


def test_px4_takes_offboard_after_one_recent_setpoint_and_leaves_it_after_com_of_loss_t(rig_factory):
    rig = rig_factory("px4", position_m=(0.0, 0.0, 2.0))
    assert rig.set_mode(6) == mavlink.MAV_RESULT_DENIED  # nothing streamed
    rig.velocity_ned(0.0, 0.0, 0.0)  # one setpoint is enough, as on PX4 (MAVSDK's offboard.start())
    assert rig.set_mode(6) == mavlink.MAV_RESULT_ACCEPTED
    assert rig.endpoint.mode == PX4_OFFBOARD
    rig.stream(1.0, v=(0.0, 0.0, -0.5))  # up
    assert rig.world.vehicle_state(0).velocity_world_mps[2] == pytest.approx(0.5, abs=0.1)
    rig.run(0.8)  # within COM_OF_LOSS_T (1 s): still offboard
    assert rig.endpoint.mode == PX4_OFFBOARD
    rig.run(0.4)  # no setpoints for > 1 s: offboard lost, the vehicle holds
    assert rig.endpoint.mode == PX4_AUTO_LOITER
    rig.run(1.0)
    assert rig.last("HEARTBEAT").custom_mode == PX4_AUTO_LOITER
    assert abs(rig.world.vehicle_state(0).velocity_world_mps[2]) < 0.15
    rig.run(0.5)
    assert rig.set_mode(6) == mavlink.MAV_RESULT_DENIED  # the last setpoint is too old now
    assert rig.endpoint.counters["offboard_refused"] == 2


def test_malformed_unknown_and_foreign_packets_are_counted_and_ignored(rig_factory):
    rig = rig_factory("ardupilot", position_m=(0.0, 0.0, 2.0))
    host, port = rig.endpoint.local_address
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        # A well-formed MAVLink 2 frame with an id nobody defines.
        assert 0xFFFFFF not in mavlink.mavlink_map
        junk.sendto(bytes([0xFD, 1, 0, 0, 0, 200, 1]) + (0xFFFFFF).to_bytes(3, "little") + b"\x00\x12\x34",
                    (host, port))
        junk.sendto(bytes(range(0xFD)), (host, port))  # garbage without start markers
        frame = bytearray(rig.client.mav.command_long_encode(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(rig.client.mav))
        frame[-1] ^= 0xFF  # a disarm with a broken checksum
        junk.sendto(bytes(frame), (host, port))
        rig.run(0.1)
    finally:
        junk.close()
    # A disarm for system 9 must not disarm system 1, and is not acknowledged.
    assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196, target=9) is None
    counters = rig.endpoint.counters
    assert counters["bad_data"] >= 2 and counters["unknown"] == 1 and counters["other_system"] == 1
    assert rig.world.vehicle_state(0).armed
    # Non-finite setpoints are rejected rather than reaching the physics.
    rig.client.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY,
                                                      0, 0, 0, math.nan, 0, 0, 0, 0, 0, 0, 0)
    rig.run(0.1)
    assert counters["rejected"] == 1
    assert rig.command(31999) == mavlink.MAV_RESULT_UNSUPPORTED  # still answering
