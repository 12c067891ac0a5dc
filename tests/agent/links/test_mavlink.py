"""MavlinkVehicle against the sim's MavlinkEndpoint over real UDP on loopback: flights, PX4 OFFBOARD refusals,
link loss and recovery, refused commands, junk packets. Time is sim time (the adapter's clock is the physics)."""

from __future__ import annotations

import asyncio
import math
import os
import socket

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from agent.links.mavlink import MavlinkCommandError, MavlinkVehicle  # noqa: E402
from sim.mavlink_endpoint import PX4_AUTO_LOITER, PX4_OFFBOARD, MavlinkEndpoint  # noqa: E402
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec  # noqa: E402
from transport.messages import CommandMsg, Counters, decode, encode  # noqa: E402

mavlink = mavutil.mavlink
RED = (1.0, 0.0, 0.0, 1.0)
STEP_S = 0.02
AUTOPILOTS = ("ardupilot", "px4")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Flight:
    """One quadrotor, its endpoint pushing to `endpoint_port`, and the adapter listening on `vehicle_port`.

    The two ports are the same unless something (MAVProxy) relays between them."""

    def __init__(self, autopilot: str, position_m=(0.0, 0.0, 0.0), *, endpoint_port: int | None = None,
                 vehicle_port: int | None = None, **vehicle_options) -> None:
        self.world = PhysicsWorld(WorldSpec(vehicles=(VehicleSpec(0, "quadrotor", position_m, RED),)))
        self.endpoint_port = endpoint_port or free_udp_port()
        self.vehicle_port = vehicle_port or self.endpoint_port
        self.counters = Counters()
        self.vehicle = MavlinkVehicle(f"udpin:127.0.0.1:{self.vehicle_port}", autopilot, self.counters,
                                      clock=lambda: self.world.time_s, **vehicle_options)
        self.endpoint = MavlinkEndpoint(self.world, 0, f"udpout:127.0.0.1:{self.endpoint_port}", autopilot)

    @property
    def now_s(self) -> float:
        return self.world.time_s

    def truth(self):
        return self.world.vehicle_state(0)

    def step(self) -> None:
        self.world.step(STEP_S)
        self.endpoint.poll(self.world.time_s)
        self.vehicle.poll()

    def run(self, seconds: float, until=None) -> float:
        """Step for up to `seconds` of sim time (stop early when `until()` holds); the sim time spent."""
        start = self.now_s
        for _ in range(round(seconds / STEP_S)):
            self.step()
            if until is not None and until():
                break
        return self.now_s - start

    async def fly(self, coroutine, pace_s: float = 0.0):
        """Await an adapter helper while a task steps the world (and polls both ends) every `pace_s` wall seconds."""
        async def world_loop():
            while True:
                self.step()
                await asyncio.sleep(pace_s)

        task = asyncio.create_task(world_loop())
        try:
            return await coroutine
        finally:
            task.cancel()

    def close(self) -> None:
        self.vehicle.close()
        self.endpoint.close()
        self.world.close()


@pytest.fixture
def flights():
    made: list[Flight] = []

    def make(*args, **kwargs) -> Flight:
        made.append(Flight(*args, **kwargs))
        return made[-1]

    yield make
    for flight in made:
        flight.close()


async def takeoff_hover_land(flight: Flight, altitude_m: float = 2.0, hover_s: float = 3.0,
                             pace_s: float = 0.0, connect_timeout_s: float = 10.0) -> dict:
    """Connect, take off, hover, land and disarm; what was measured (timeouts in sim seconds)."""
    vehicle = flight.vehicle
    await flight.fly(vehicle.connect(timeout_s=connect_timeout_s), pace_s)
    start_xy = flight.truth().position_m[:2].copy()
    reading = await flight.fly(vehicle.arm_and_takeoff(altitude_m, timeout_s=30.0), pace_s)
    assert reading.armed and not reading.landed
    target = np.array([start_xy[0], start_xy[1], altitude_m])
    errors: list[float] = []

    async def hover():
        end = flight.now_s + hover_s
        while flight.now_s < end:
            errors.append(float(np.linalg.norm(flight.truth().position_m - target)))
            await asyncio.sleep(pace_s)

    await flight.fly(hover(), pace_s)
    truth, reading = flight.truth(), vehicle.latest_state()
    measured = {
        "hover_max_error_m": max(errors),
        "reading_position_error_m": float(np.linalg.norm(reading.position_m - truth.position_m)),
        "reading_rotation_error": float(np.abs(reading.rotation_world_body - truth.rotation_world_body).max()),
        "reading_step": reading.step, "reading_time_lag_s": flight.now_s - reading.time_s,
    }
    reading = await flight.fly(vehicle.land_and_disarm(timeout_s=30.0), pace_s)
    measured.update(landed=reading.landed, armed=reading.armed, final_z_m=float(flight.truth().position_m[2]),
                    truth_armed=flight.truth().armed)
    return measured


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
@pytest.mark.slow
def test_arm_take_off_to_2m_hover_within_10cm_and_land(flights, autopilot):
    flight = flights(autopilot)
    measured = asyncio.run(takeoff_hover_land(flight))
    assert measured["hover_max_error_m"] < 0.1, measured
    assert measured["reading_position_error_m"] < 0.05 and measured["reading_rotation_error"] < 0.02, measured
    assert measured["reading_step"] == -1 and 0.0 <= measured["reading_time_lag_s"] < 0.1, measured
    assert measured["landed"] and not measured["armed"] and not measured["truth_armed"], measured
    assert measured["final_z_m"] < 0.2, measured
    assert flight.vehicle.errors == []


@pytest.mark.slow
def test_px4_takes_offboard_after_one_setpoint_as_px4_does(flights):
    """PX4 wants a setpoint within COM_OF_LOSS_T, not a second of them (issue 16: MAVSDK's offboard.start())."""
    flight = flights("px4", offboard_prestream_s=0.0)  # one setpoint, then DO_SET_MODE at once
    measured = asyncio.run(takeoff_hover_land(flight, hover_s=1.0))
    assert flight.endpoint.counters["offboard_refused"] == 0 and flight.vehicle.stats["denied_retries"] == 0
    assert measured["hover_max_error_m"] < 0.1 and measured["landed"], measured


@pytest.mark.slow
def test_velocity_setpoints_are_enu_and_restreamed_at_25_hz_and_copied_once_each(flights):
    copies = []  # what the link publishes on vehicle/<i>/mavlink_cmd for the run's record
    flight = flights("ardupilot", position_m=(0.0, 0.0, 2.0), agent_id=4, copy_commands=copies.append)
    vehicle = flight.vehicle
    flight.run(1.0, until=lambda: vehicle.latest_state() is not None)
    sent_s = flight.now_s
    vehicle.send_velocity(np.array([0.5, -0.25, 0.0]), 0.0, step=0, time_s=sent_s)  # once only
    flight.run(2.0)
    assert flight.endpoint.mode == 4  # the adapter engaged GUIDED by itself
    setpoints = flight.endpoint.counters["setpoints"]
    flight.run(4.0)  # longer than ArduPilot's 3 s setpoint timeout: the stream keeps it alive
    assert (flight.endpoint.counters["setpoints"] - setpoints) / 4.0 >= 20.0
    assert flight.truth().velocity_world_mps == pytest.approx([0.5, -0.25, 0.0], abs=0.05)
    assert vehicle.latest_state().velocity_world_mps == pytest.approx([0.5, -0.25, 0.0], abs=0.05)
    vehicle.hold(step=1, time_s=flight.now_s)
    flight.run(2.0)
    held = flight.truth().position_m.copy()
    flight.run(2.0)
    assert np.linalg.norm(flight.truth().position_m - held) < 0.05 and vehicle.latest_state().holding
    # one copy per setpoint given (not per 25 Hz re-send), in ENU, stamped with the agent's step and time
    assert [(c.mode, c.agent, c.step) for c in copies] == [("velocity", 4, 0), ("hold", 4, 1)]
    assert copies[0].velocity_world_mps == pytest.approx((0.5, -0.25, 0.0)) and copies[0].time_s == sent_s
    assert copies[1].altitude_m == pytest.approx(2.0, abs=0.1)
    assert all(decode(encode(c), CommandMsg) == c for c in copies)  # valid messages of the cmd schema


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
@pytest.mark.slow
def test_cut_link_is_detected_within_2s_and_the_adapter_reconnects(flights, autopilot):
    flight = flights(autopilot, position_m=(0.0, 0.0, 2.0))
    vehicle, endpoint = flight.vehicle, flight.endpoint
    flight.run(3.0, until=lambda: vehicle.link_ok(flight.now_s) and vehicle.latest_state() is not None)
    vehicle.send_velocity(np.zeros(3), 0.0, step=0, time_s=flight.now_s)
    flight.run(3.0, until=lambda: endpoint.mode in (4, PX4_OFFBOARD))
    assert endpoint.mode in (4, PX4_OFFBOARD)
    endpoint.link_up = False
    detected_s = flight.run(3.0, until=lambda: not vehicle.link_ok(flight.now_s))
    assert not vehicle.link_ok(flight.now_s) and detected_s <= 2.0 + STEP_S
    flight.run(1.0)
    if autopilot == "px4":
        assert endpoint.mode == PX4_AUTO_LOITER  # the autopilot's own failsafe: offboard lost, hold
    endpoint.link_up = True
    restored_s = flight.run(3.0, until=lambda: vehicle.link_ok(flight.now_s))
    assert vehicle.link_ok(flight.now_s) and restored_s <= 1.0 + STEP_S
    flight.run(4.0, until=lambda: endpoint.mode in (4, PX4_OFFBOARD))
    assert endpoint.mode in (4, PX4_OFFBOARD)  # re-engaged (PX4: the stream never stopped, OFFBOARD at once)
    vehicle.send_velocity(np.array([0.0, 0.0, 0.5]), 0.0, step=1, time_s=flight.now_s)
    flight.run(1.5)
    assert flight.truth().velocity_world_mps[2] == pytest.approx(0.5, abs=0.1)
    assert vehicle.stats["link_restored"] == 1 and vehicle.errors == []


@pytest.mark.slow
def test_refused_and_unanswered_commands_raise_clear_errors(flights):
    flight = flights("ardupilot")  # on the ground, disarmed
    with pytest.raises(MavlinkCommandError, match="MAV_CMD_NAV_LAND refused: DENIED"):
        asyncio.run(flight.fly(flight.vehicle.land_and_disarm(timeout_s=5.0)))
    airborne = flights("ardupilot", position_m=(0.0, 0.0, 2.0))
    airborne.run(0.5)
    airborne.vehicle.disarm()  # in flight without force: refused
    airborne.run(0.5)
    assert str(airborne.vehicle.errors[-1]) == "MAV_CMD_COMPONENT_ARM_DISARM refused: DENIED"
    assert airborne.truth().armed
    airborne.endpoint.link_up = False
    airborne.vehicle.arm()
    airborne.run(4.0)
    assert str(airborne.vehicle.errors[-1]) == "MAV_CMD_DO_SET_MODE: no COMMAND_ACK after 3 attempts"


def test_console_text_on_a_shared_serial_port_is_not_a_decode_error_but_garbage_is(flights):
    """ArduPilot SITL's SERIAL0 prints its boot text ("Init ArduCopter V4.7.0 ...") on the port it speaks MAVLink on:
    text before any frame is told apart from bytes that are neither text nor MAVLink."""
    flight = flights("ardupilot", position_m=(1.0, 2.0, 3.0))
    flight.run(0.5)
    before = flight.counters.decode_errors
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk:
        junk.sendto(b"\n\nInit ArduCopter V4.7.0-dev (90700977)\n\nFree RAM: 524288\n", ("127.0.0.1", flight.vehicle_port))
        flight.run(0.3)
        assert flight.counters.decode_errors == before and flight.vehicle.stats["console_text"] >= 1
        junk.sendto(bytes([0x01, 0x02, 0x80, 0xFF, 0x00, 0x13]), ("127.0.0.1", flight.vehicle_port))
        flight.run(0.3)
    assert flight.counters.decode_errors > before


def test_adapter_counts_and_ignores_malformed_unknown_and_foreign_packets(flights):
    flight = flights("ardupilot", position_m=(1.0, 2.0, 3.0))
    flight.run(0.5)
    stranger = mavutil.mavlink.MAVLink(None, srcSystem=77, srcComponent=1)
    impostor = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [
        bytes(range(0xFD)),  # garbage
        bytes([0xFD, 1, 0, 0, 0, 1, 1]) + (0xFFFFFF).to_bytes(3, "little") + b"\x00\x12\x34",  # unknown id
        stranger.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 128, 0, 4).pack(stranger),
        stranger.local_position_ned_encode(0, 100.0, 100.0, -100.0, 0, 0, 0).pack(stranger),
        impostor.local_position_ned_encode(10**6, math.nan, 0.0, 0.0, 0, 0, 0).pack(impostor),  # "ours", not finite
    ]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk:
        for frame in frames:
            junk.sendto(bytes(frame), ("127.0.0.1", flight.vehicle_port))
        flight.run(0.5)
    stats = flight.vehicle.stats
    assert flight.counters.decode_errors >= 1 and stats["unknown"] == 1 and stats["other_system"] == 2
    # a dialect we do not know and another system on the link are normal traffic; only a bad value from ours is refused
    assert flight.counters.rejected == 1 and stats["non_finite"] == 1
    assert flight.vehicle.system_id == 1
    assert flight.vehicle.latest_state().position_m == pytest.approx([1.0, 2.0, 3.0], abs=0.05)
    assert flight.vehicle.link_ok(flight.now_s)


def test_connect_times_out_without_an_autopilot():
    vehicle = MavlinkVehicle(f"udpin:127.0.0.1:{free_udp_port()}", "px4", Counters())
    try:
        assert not vehicle.link_ok(0.0) and vehicle.latest_state() is None
        with pytest.raises(TimeoutError, match="no MAVLink heartbeat"):
            asyncio.run(vehicle.connect(timeout_s=0.3))
    finally:
        vehicle.close()
    with pytest.raises(ValueError, match="autopilot must be one of"):
        MavlinkVehicle("udpin:127.0.0.1:1", "inav", Counters())


def test_telemetry_before_the_first_heartbeat_is_not_counted_as_rejected(flights):
    """The endpoint pushes before the adapter listens (a swarm run: the world starts first), so its first HEARTBEAT
    is lost and LOCAL_POSITION_NED/ATTITUDE arrive first: they were counted as `rejected` (29-60 a clean run)."""
    world = PhysicsWorld(WorldSpec(vehicles=(VehicleSpec(0, "quadrotor", (0.0, 0.0, 2.0), RED),)))
    port = free_udp_port()
    # streaming unasked, as ArduPilot does with its SRn_* rates set (and MAVProxy's --streamrate asks for)
    endpoint = MavlinkEndpoint(world, 0, f"udpout:127.0.0.1:{port}", "ardupilot", streams_on_request=False)
    counters = Counters()
    try:
        for _ in range(5):  # the first HEARTBEAT goes out to nobody
            world.step(STEP_S)
            endpoint.poll(world.time_s)
        vehicle = MavlinkVehicle(f"udpin:127.0.0.1:{port}", "ardupilot", counters, clock=lambda: world.time_s)
        for _ in range(100):
            world.step(STEP_S)
            endpoint.poll(world.time_s)
            vehicle.poll()
        assert vehicle.latest_state() is not None and vehicle.system_id == 1
        assert vehicle.stats["before_heartbeat"] >= 1 and counters.rejected == 0
        vehicle.close()
    finally:
        endpoint.close()
        world.close()
