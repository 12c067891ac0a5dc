"""MavlinkVehicle against the simulated PX4 made to behave as PX4 SITL does (issue 33): LOCAL_POSITION_NED from boot,
valid or not; arming refused TEMPORARILY_REJECTED until its checks pass, which SYS_STATUS's PREARM_CHECK health bit
says; take-off to an altitude above HOME_POSITION, not above the local origin. Time is sim time."""

from __future__ import annotations

import asyncio
import os

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from agent.links.mavlink import MavlinkVehicle  # noqa: E402
from agent.links.mavlink_streams import PositionEstimate, is_prearm_text  # noqa: E402
from sim.mavlink_endpoint import MavlinkEndpoint  # noqa: E402
from tests.agent.links.test_mavlink import Flight  # noqa: E402

mavlink = mavutil.mavlink


@pytest.fixture
def px4_flight():
    made: list[Flight] = []

    def make(estimate_delay_s: float = 4.0, home_shift_in_flight=None, **vehicle_options) -> Flight:
        flight = Flight("px4", **vehicle_options)
        flight.endpoint.close()  # the same port, a PX4 whose position estimate (and so its arming checks) takes time
        flight.endpoint = MavlinkEndpoint(flight.world, 0, f"udpout:127.0.0.1:{flight.endpoint_port}", "px4",
                                          estimate_delay_s=estimate_delay_s, home_shift_in_flight=home_shift_in_flight)
        made.append(flight)
        return flight

    yield make
    for flight in made:
        flight.close()


async def take_off_at_boot(flight: Flight, reasons: list[str]):
    vehicle = flight.vehicle

    async def watch():
        while True:
            reasons.append(vehicle.status_reason)
            await asyncio.sleep(0)

    watcher = asyncio.create_task(watch())
    try:
        return await vehicle.arm_and_takeoff(2.0, timeout_s=30.0)
    finally:
        watcher.cancel()


@pytest.mark.slow
def test_px4_is_armed_on_the_first_attempt_after_its_arming_checks_and_says_what_it_waits_for(px4_flight):
    flight = px4_flight()
    reasons: list[str] = []
    reading = asyncio.run(flight.fly(take_off_at_boot(flight, reasons)))
    assert reading.armed and reading.position_m[2] == pytest.approx(2.0, abs=0.1)
    assert flight.endpoint.counters["arm_refused"] == 0 and flight.vehicle.stats["arm_retries"] == 0
    waited = {r for r in reasons if r}
    assert "waiting for the autopilot's arming checks (SYS_STATUS prearm check not passed; unhealthy: gps, "\
           "xy_position_control)" in waited, waited
    assert flight.vehicle.errors == []


@pytest.mark.slow
def test_control_trusting_local_position_alone_arms_px4_too_early_and_is_refused(px4_flight):
    """The adapter before issue 33: LOCAL_POSITION_NED (which PX4 streams from boot) was its "estimate ready"."""
    flight = px4_flight()
    flight.vehicle.estimate = PositionEstimate(needs_prearm_check=False)
    reasons: list[str] = []
    reading = asyncio.run(flight.fly(take_off_at_boot(flight, reasons)))
    assert flight.endpoint.counters["arm_refused"] >= 1  # TEMPORARILY_REJECTED, as PX4 SITL answered (issue 33)
    assert flight.vehicle.stats["arm_retries"] >= 1 and reading.armed  # retried until PX4 was ready


class LiveHomeVehicle(MavlinkVehicle):
    """The adapter before this fix: the take-off height measured above the home's altitude of each moment."""

    def _above_home(self, altitude_m: float) -> float:
        home_up = float(self._home_local_enu[2]) if self._home_local_enu is not None else 0.0
        return altitude_m + home_up + float(self._local_origin()[2])


async def take_off_and_hover(flight: Flight, seconds: float):
    reading = await flight.vehicle.arm_and_takeoff(2.0, timeout_s=10.0)
    end = flight.now_s + seconds
    while flight.now_s < end:
        await asyncio.sleep(0)
    return reading


@pytest.mark.slow
def test_a_take_off_climbs_above_the_home_px4_set_when_it_armed_though_px4_moves_its_altitude_in_flight(px4_flight):
    """PX4 moved its home's altitude by up to 1.3 m in flight on SIH (px4sitl3: take-off "not reached" in 60 s)."""
    flight = px4_flight(home_shift_in_flight=(1.0, 0.5))  # 0.5 m up, 1 s after arming: mid-climb
    asyncio.run(flight.fly(take_off_and_hover(flight, 3.0)))
    assert flight.truth().position_m[2] == pytest.approx(2.0, abs=0.1)  # the home is on the ground at z = 0
    assert flight.vehicle._home_local_enu[2] == pytest.approx(0.5)  # and PX4 did move it


@pytest.mark.slow
def test_control_a_take_off_measured_above_the_moving_home_is_never_reached(px4_flight):
    flight = px4_flight(home_shift_in_flight=(1.0, 0.5))
    flight.vehicle.close()
    flight.vehicle = LiveHomeVehicle(f"udpin:127.0.0.1:{flight.vehicle_port}", "px4", flight.counters,
                                     clock=lambda: flight.world.time_s)
    with pytest.raises(TimeoutError, match="take-off to 2.0 m"):
        asyncio.run(flight.fly(take_off_and_hover(flight, 3.0)))


def test_px4_refusal_texts_are_prearm_texts():
    assert is_prearm_text("Preflight Fail: No valid position estimate")
    assert is_prearm_text("Arming denied: Resolve system health failures first")
    assert is_prearm_text("PreArm: Need Position Estimate") and not is_prearm_text("Takeoff detected")
