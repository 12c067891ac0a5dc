"""MAVLink 2 signing on the adapter's link against the simulated ArduPilot (issue 33): the adapter hands over the
swarm's key with SETUP_SIGNING and flies signed; an unsigned ground station on the same UDP socket can then neither
change the mode nor arm; without signing (the control) it can. PX4 has no signing: refused with one line."""

from __future__ import annotations

import asyncio
import os
import secrets

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from agent.links.mavlink import MavlinkVehicle  # noqa: E402
from agent.links.mavlink_signing import read_signing_key, signing_timestamp  # noqa: E402
from sim.mavlink_endpoint import ARDU_GUIDED, ARDU_LAND  # noqa: E402
from tests.agent.links.test_mavlink import Flight  # noqa: E402
from transport.messages import Counters  # noqa: E402

mavlink = mavutil.mavlink


@pytest.fixture
def flights():
    made: list[Flight] = []

    def make(**vehicle_options) -> Flight:
        made.append(Flight("ardupilot", **vehicle_options))
        return made[-1]

    yield make
    for flight in made:
        flight.close()


def intruder_commands(flight: Flight) -> dict:
    """An unsigned ground station on the endpoint's socket asks for LAND, then to disarm and re-arm: what happened."""
    host, port = flight.endpoint.local_address
    gcs = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=250, source_component=190)
    try:
        acks = []
        for command, params in ((mavlink.MAV_CMD_DO_SET_MODE, (1, ARDU_LAND, 0, 0, 0, 0, 0)),
                                (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0, 21196, 0, 0, 0, 0, 0))):
            gcs.mav.command_long_send(1, 1, command, 0, *params)
            flight.run(0.5)
            while (msg := gcs.recv_msg()) is not None:
                if msg.get_type() == "COMMAND_ACK" and msg.target_system == 250:
                    acks.append((int(msg.command), int(msg.result)))
        return {"mode": flight.endpoint.mode, "armed": flight.truth().armed, "acks": acks}
    finally:
        gcs.close()


@pytest.mark.slow
def test_signed_link_flies_and_an_unsigned_ground_station_cannot_change_mode_or_disarm(flights):
    flight = flights(signing_key=secrets.token_bytes(32))
    vehicle = flight.vehicle
    asyncio.run(flight.fly(vehicle.connect(timeout_s=10.0)))
    assert vehicle.signing.confirmed and flight.endpoint.signing.key == vehicle.signing.key
    reading = asyncio.run(flight.fly(vehicle.arm_and_takeoff(2.0, timeout_s=30.0)))
    assert reading.position_m[2] == pytest.approx(2.0, abs=0.1) and vehicle.errors == []
    seen = intruder_commands(flight)
    assert seen == {"mode": ARDU_GUIDED, "armed": True, "acks": []}, seen  # dropped without an answer
    assert flight.endpoint.counters["unsigned_refused"] >= 2
    reading = asyncio.run(flight.fly(vehicle.land_and_disarm(timeout_s=30.0)))  # the swarm still flies it
    assert reading.landed and not vehicle.armed and vehicle.errors == []


@pytest.mark.slow
def test_control_without_signing_the_same_ground_station_takes_the_vehicle(flights):
    flight = flights()
    vehicle = flight.vehicle
    asyncio.run(flight.fly(vehicle.connect(timeout_s=10.0)))
    asyncio.run(flight.fly(vehicle.arm_and_takeoff(2.0, timeout_s=30.0)))
    seen = intruder_commands(flight)
    assert seen["mode"] == ARDU_LAND and (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED) in seen["acks"]


@pytest.mark.slow
def test_a_wrong_key_is_refused_too(flights):
    flight = flights(signing_key=secrets.token_bytes(32))
    asyncio.run(flight.fly(flight.vehicle.connect(timeout_s=10.0)))
    host, port = flight.endpoint.local_address
    other = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=251, source_component=190)
    try:
        other.setup_signing(secrets.token_bytes(32), sign_outgoing=True, initial_timestamp=signing_timestamp())
        other.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, ARDU_LAND, 0, 0, 0, 0, 0)
        flight.run(0.5)
    finally:
        other.close()
    assert flight.endpoint.mode != ARDU_LAND and flight.endpoint.counters["unsigned_refused"] >= 1


def test_px4_refuses_a_signing_key_with_the_reason():
    with pytest.raises(ValueError, match="px4 firmware does not check signatures"):
        MavlinkVehicle("udpin:127.0.0.1:0", "px4", Counters(), signing_key=bytes(32))


def test_key_files_are_64_hex_digits(tmp_path):
    good = tmp_path / "k"
    good.write_text("ab" * 32 + "\n")
    assert read_signing_key(good) == bytes([0xAB]) * 32
    bad = tmp_path / "bad"
    bad.write_text("abc")
    with pytest.raises(ValueError, match="64 hex digits"):
        read_signing_key(bad)
