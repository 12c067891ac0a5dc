"""MAVSDK (PyPI `mavsdk`, its C library in the wheel, offline) as an independent ground station beside the simulated
PX4 endpoint: it sees the telemetry it asks for (GLOBAL_POSITION_INT, HOME_POSITION, AUTOPILOT_VERSION; SYS_STATUS is
checked with pymavlink and MAVProxy, MAVSDK 4 reads PX4's health elsewhere), and `offboard.start()` right after one setpoint works, as on PX4."""

from __future__ import annotations

import asyncio

import pytest

mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio", reason="MAVSDK is not installed: pip install mavsdk")
from mavsdk.asyncio.plugins.info import InfoAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

from sim.mavlink_endpoint import PX4_OFFBOARD, MavlinkEndpoint  # noqa: E402
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec  # noqa: E402
from tests.agent.links.test_mavlink import RED, STEP_S, free_udp_port  # noqa: E402

WAIT_S = 20.0  # wall seconds, each await below (a loaded 2-core machine)

# MAVSDK's timeouts are wall-clock, so the world is paced in real time (it cannot be lockstep): a run of seconds
pytestmark = pytest.mark.slow


async def first(generator, what: str):
    """The generator's first item within WAIT_S; a TimeoutError naming `what` otherwise."""
    async def take():
        async for item in generator:
            return item
    try:
        return await asyncio.wait_for(take(), WAIT_S)
    except asyncio.TimeoutError:
        raise TimeoutError(f"MAVSDK saw no {what} within {WAIT_S} s") from None


def test_mavsdk_sees_telemetry_and_starts_offboard_after_one_setpoint():
    world = PhysicsWorld(WorldSpec(vehicles=(VehicleSpec(0, "quadrotor", (0.0, 0.0, 2.0), RED),)))
    port = free_udp_port()
    endpoint = MavlinkEndpoint(world, 0, f"udpout:127.0.0.1:{port}", "px4")

    async def fly():
        async def world_loop():
            while True:
                world.step(STEP_S)
                endpoint.poll(world.time_s)
                await asyncio.sleep(STEP_S)  # about real time: MAVSDK's own timeouts are wall-clock

        task = asyncio.create_task(world_loop())
        config = mavsdk_asyncio.Configuration.create_with_component_type(mavsdk_asyncio.ComponentType.GROUND_STATION)
        try:
            async with mavsdk_asyncio.Mavsdk(config) as mavsdk:
                await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
                system = await mavsdk.first_autopilot(timeout_s=WAIT_S)
                assert system is not None, "MAVSDK found no autopilot"
                telemetry = TelemetryAsync(system)
                position = await first(telemetry.subscribe_position(), "GLOBAL_POSITION_INT")
                home = await first(telemetry.subscribe_home(), "HOME_POSITION")
                version = await asyncio.wait_for(InfoAsync(system).get_version(), WAIT_S)  # AUTOPILOT_VERSION
                offboard = OffboardAsync(system)
                await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -0.5, 0.0))  # one setpoint, then start
                await asyncio.wait_for(offboard.start(), WAIT_S)
                in_offboard = endpoint.mode == PX4_OFFBOARD
                await asyncio.sleep(1.0)
                climb_mps = float(world.vehicle_state(0).velocity_world_mps[2])
                await offboard.stop()
                return position, home, version, in_offboard, climb_mps
        finally:
            task.cancel()

    try:
        position, home, version, in_offboard, climb_mps = asyncio.run(fly())
    finally:
        endpoint.close()
        world.close()
    assert position.relative_altitude_m == pytest.approx(2.0, abs=0.1)
    assert home.latitude_deg == pytest.approx(endpoint.origin.latitude_deg, abs=1e-6)
    assert version.flight_sw_major == 4
    assert in_offboard and endpoint.counters["offboard_refused"] == 0
    assert climb_mps == pytest.approx(0.5, abs=0.1)
