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

    def make(estimate_delay_s: float = 4.0, **vehicle_options) -> Flight:
        flight = Flight("px4", **vehicle_options)
        flight.endpoint.close()  # the same port, a PX4 whose position estimate (and so its arming checks) takes time
        flight.endpoint = MavlinkEndpoint(flight.world, 0, f"udpout:127.0.0.1:{flight.endpoint_port}", "px4",
                                          estimate_delay_s=estimate_delay_s)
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


def test_px4_refusal_texts_are_prearm_texts():
    assert is_prearm_text("Preflight Fail: No valid position estimate")
    assert is_prearm_text("Arming denied: Resolve system health failures first")
    assert is_prearm_text("PreArm: Need Position Estimate") and not is_prearm_text("Takeoff detected")
