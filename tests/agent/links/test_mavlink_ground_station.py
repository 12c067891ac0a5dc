"""MavlinkVehicle as a ground station against a firmware-like endpoint (issue 16): it asks for its streams, waits for
the position estimate with the reason in its status, re-asserts GUIDED after the boot-time reset, hears prearm
refusals, falls back to REQUEST_DATA_STREAM, and asks again after a reboot. Time is sim time."""

from __future__ import annotations

import asyncio
import os

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from agent.links.mavlink import MavlinkVehicle  # noqa: E402
from agent.links.mavlink_streams import STREAM_RATES_HZ  # noqa: E402
from sim.mavlink_endpoint import ARDU_GUIDED, MavlinkEndpoint  # noqa: E402
from sim.mavlink_telemetry import GeodeticOrigin  # noqa: E402
from tests.agent.links.test_mavlink import Flight  # noqa: E402

mavlink = mavutil.mavlink


@pytest.fixture
def flight_of():
    made: list[Flight] = []

    def make(autopilot="ardupilot", position_m=(0.0, 0.0, 0.0), **endpoint_options) -> Flight:
        flight = Flight(autopilot, position_m)
        if endpoint_options:  # the same port, a differently configured autopilot
            flight.endpoint.close()
            flight.endpoint = MavlinkEndpoint(flight.world, 0, f"udpout:127.0.0.1:{flight.endpoint_port}", autopilot,
                                              **endpoint_options)
        made.append(flight)
        return flight

    yield make
    for flight in made:
        flight.close()


def test_takeoff_asked_at_boot_waits_for_the_estimate_and_reasserts_guided_after_the_reset(flight_of):
    flight = flight_of(ready_delay_s=1.5, estimate_delay_s=4.0)
    vehicle, endpoint = flight.vehicle, flight.endpoint
    reasons: list[str] = []

    async def fly():
        vehicle.takeoff(2.0)  # before anything is known: GUIDED is set at once, then reset at "ArduPilot Ready"
        while not vehicle.ready():
            reasons.append(vehicle.status_reason)
            await asyncio.sleep(0)
        return await vehicle.arm_and_takeoff(2.0, timeout_s=20.0)

    reading = asyncio.run(flight.fly(fly()))
    assert reading.position_m[2] == pytest.approx(2.0, abs=0.1) and endpoint.mode == ARDU_GUIDED
    assert endpoint.counters["boot_mode_resets"] == 1 and vehicle.stats["mode_reasserted"] >= 1
    assert any(r.startswith("waiting for a position estimate") for r in reasons), set(reasons)
    assert vehicle.status_reason == "" and vehicle.errors == []
    # the streams it asked for, at its rates, one SET_MESSAGE_INTERVAL each
    assert vehicle.streams.accepted == len(STREAM_RATES_HZ) and not vehicle.streams.fallback
    assert endpoint.schedule.period_s[mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == pytest.approx(0.04)
    assert vehicle.home is not None and vehicle.global_position is not None


def test_a_prearm_refusal_heard_on_the_link_is_in_the_status_reason(flight_of):
    flight = flight_of(estimate_delay_s=30.0)
    flight.run(1.0)
    other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{flight.endpoint.local_address[1]}", source_system=200)
    try:
        other.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        flight.run(0.5)  # a second ground station tried to arm: the autopilot's STATUSTEXT reaches every peer
    finally:
        other.close()
    reason = flight.vehicle.status_reason
    assert reason.startswith("waiting for a position estimate") and reason.endswith("Arm: Need Position Estimate")
    with pytest.raises(TimeoutError, match="Arm: Need Position Estimate"):
        asyncio.run(flight.fly(flight.vehicle.connect(timeout_s=1.0)))


def test_an_autopilot_without_set_message_interval_gets_request_data_stream(flight_of, monkeypatch):
    flight = flight_of(position_m=(0.0, 0.0, 2.0))
    endpoint = flight.endpoint
    # an older firmware: SET_MESSAGE_INTERVAL unsupported, REQUEST_DATA_STREAM still works
    monkeypatch.setattr(endpoint.schedule, "set_interval", lambda message_id, interval_us: mavlink.MAV_RESULT_UNSUPPORTED)
    asyncio.run(flight.fly(flight.vehicle.connect(timeout_s=5.0)))
    assert flight.vehicle.streams.fallback and endpoint.counters["stream_requests"] >= 4


def test_after_a_reboot_it_asks_again_and_waits_for_the_new_estimate(flight_of):
    flight = flight_of(position_m=(0.0, 0.0, 2.0))
    vehicle = flight.vehicle
    asyncio.run(flight.fly(vehicle.connect(timeout_s=5.0)))
    flight.run(3.0)  # its clock is past 3 s: the restarted one counts from 0
    flight.endpoint.close()  # the autopilot restarts: the same system, a new boot, nothing asked for yet
    flight.endpoint = MavlinkEndpoint(flight.world, 0, f"udpout:127.0.0.1:{flight.endpoint_port}", "ardupilot",
                                      estimate_delay_s=1.0)
    flight.run(0.5)
    assert vehicle.link_ok(flight.now_s)  # too quick for a link loss: the silence of ATTITUDE tells
    flight.run(4.0, until=lambda: vehicle.stats["reboots"] == 1)
    assert vehicle.stats["reboots"] == 1 and vehicle.streams.requests == 2
    asyncio.run(flight.fly(vehicle.connect(timeout_s=5.0)))
    assert vehicle.latest_state().position_m[2] == pytest.approx(2.0, abs=0.1) and vehicle.estimate.ready
    assert flight.counters.rejected == 0


def test_home_position_places_an_autopilot_in_the_swarm_frame_and_it_flies_there(flight_of):
    """This autopilot's local origin is 10 m north, 5 m east and 1.5 m above the swarm origin: the adapter reports
    and commands positions in the swarm frame, the wire stays local."""
    swarm = GeodeticOrigin()
    north_m, east_m, up_m = 10.0, 5.0, 1.5
    lat, lon, _ = swarm.to_global(north_m, east_m, 0.0)
    flight = flight_of(origin=GeodeticOrigin(lat, lon, swarm.altitude_m + up_m), estimate_delay_s=0.5)
    flight.vehicle.close()
    flight.vehicle = MavlinkVehicle(f"udpin:127.0.0.1:{flight.vehicle_port}", "ardupilot", flight.counters,
                                    clock=lambda: flight.world.time_s,
                                    swarm_origin=(swarm.latitude_deg, swarm.longitude_deg, swarm.altitude_m))
    vehicle = flight.vehicle
    reading = asyncio.run(flight.fly(vehicle.connect(timeout_s=5.0)))
    offset = np.array([east_m, north_m, up_m])
    assert reading.position_m == pytest.approx(flight.truth().position_m + offset, abs=0.02)
    reading = asyncio.run(flight.fly(vehicle.arm_and_takeoff(2.0, timeout_s=20.0)))  # 2 m above its own home
    assert flight.truth().position_m[2] == pytest.approx(2.0, abs=0.1)
    assert reading.position_m[2] == pytest.approx(2.0 + up_m, abs=0.1)
    vehicle.hold(step=0, time_s=flight.now_s)
    held = flight.truth().position_m.copy()
    flight.run(2.0)
    # held where it is, not at the swarm origin 11 m away (the takeoff is done within 0.1 m of 2 m: the climb's
    # last centimetres may still come)
    assert np.linalg.norm(flight.truth().position_m - held) < 0.15


def test_in_a_local_frame_an_autopilot_reports_around_its_home_and_says_where_that_is(flight_of):
    """estimation.frame = local with external vehicles: the same autopilot 10 m north, 5 m east, 1.5 m up reports
    positions in its own frame (home the origin: what its odometry says), and the home's place in the swarm frame
    beside them, for the motion-capture stand-in; it still takes off above its own home and holds where it is."""
    swarm = GeodeticOrigin()
    north_m, east_m, up_m = 10.0, 5.0, 1.5
    lat, lon, _ = swarm.to_global(north_m, east_m, 0.0)
    flight = flight_of(origin=GeodeticOrigin(lat, lon, swarm.altitude_m + up_m), estimate_delay_s=0.5)
    flight.vehicle.close()
    flight.vehicle = MavlinkVehicle(f"udpin:127.0.0.1:{flight.vehicle_port}", "ardupilot", flight.counters,
                                    clock=lambda: flight.world.time_s, local_frame=True,
                                    swarm_origin=(swarm.latitude_deg, swarm.longitude_deg, swarm.altitude_m))
    vehicle = flight.vehicle
    reading = asyncio.run(flight.fly(vehicle.connect(timeout_s=5.0)))
    assert reading.position_m == pytest.approx(flight.truth().position_m, abs=0.02)  # its own frame
    assert reading.frame_origin_m == pytest.approx((east_m, north_m, up_m), abs=0.02)  # its home, in the swarm's
    reading = asyncio.run(flight.fly(vehicle.arm_and_takeoff(2.0, timeout_s=20.0)))
    assert flight.truth().position_m[2] == pytest.approx(2.0, abs=0.1)
    assert reading.position_m[2] == pytest.approx(2.0, abs=0.1)
    vehicle.hold(step=0, time_s=flight.now_s)
    held = flight.truth().position_m.copy()
    flight.run(2.0)
    assert np.linalg.norm(flight.truth().position_m - held) < 0.15


class FrameFollowsEveryHome(MavlinkVehicle):
    """The adapter before: its own frame's origin moved to every HOME_POSITION, in flight too."""

    def _frame_follows_home(self) -> bool:
        return True


def _px4_in_its_own_frame(flight_of, vehicle_class=MavlinkVehicle):
    """A PX4 reporting in its own frame that moves its home 0.5 m up 1 s after arming (as PX4 SITL does): after the
    take-off and the shift, the reading's height and the vehicle's (home on the ground at z = 0)."""
    swarm = GeodeticOrigin()
    flight = flight_of("px4", origin=swarm, estimate_delay_s=0.5, home_shift_in_flight=(1.0, 0.5))
    flight.vehicle.close()
    flight.vehicle = vehicle_class(f"udpin:127.0.0.1:{flight.vehicle_port}", "px4", flight.counters,
                                   clock=lambda: flight.world.time_s, local_frame=True,
                                   swarm_origin=(swarm.latitude_deg, swarm.longitude_deg, swarm.altitude_m))
    asyncio.run(flight.fly(flight.vehicle.connect(timeout_s=5.0)))
    # a bound in sim time, which runs ahead of the loopback messages on a busy machine (10 s failed beside a hog)
    asyncio.run(flight.fly(flight.vehicle.arm_and_takeoff(2.0, timeout_s=60.0)))
    flight.run(3.0)  # the home has moved by now
    return flight.vehicle.latest_state().position_m[2], flight.truth().position_m[2]


@pytest.mark.slow
def test_in_its_own_frame_px4s_heights_stay_above_the_home_it_armed_at_though_px4_moves_it(flight_of):
    reported, truth = _px4_in_its_own_frame(flight_of)
    assert truth == pytest.approx(2.0, abs=0.1) and reported == pytest.approx(truth, abs=0.1)


@pytest.mark.slow
def test_control_a_frame_that_follows_px4s_moving_home_reports_every_height_half_a_metre_off(flight_of):
    reported, truth = _px4_in_its_own_frame(flight_of, FrameFollowsEveryHome)
    assert reported == pytest.approx(truth - 0.5, abs=0.1)
