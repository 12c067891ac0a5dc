"""The unmodified adapter against ArduPilot's own firmware: one ArduCopter SITL (ZENFLOCK_ARDUCOPTER), no hand-sent
messages. Connect, arm, take off to 2 m, 5 s of velocity setpoints, land, disarm, reap. Real time (speedup 1):
about a minute, most of it the EKF finding its origin (~24 s) and arming (~42 s)."""

from __future__ import annotations

import asyncio
import logging
import time

import numpy as np
import pytest

from agent.links.mavlink import MavlinkVehicle
from agent.links.swarm_frame import EARTH_RADIUS_M
from deploy.hosts.sitl import ARDUCOPTER_ENV, SitlInstance, arducopter_binary, free_instance
from transport.messages import Counters

pytestmark = [pytest.mark.processes, pytest.mark.slow]

VELOCITY_ENU_MPS = np.array([0.5, 0.0, 0.0])  # east
VELOCITY_S = 5.0
SETTLE_S = 0.5  # the distance is measured after this much of the velocity leg
SETPOINT_PERIOD_S = 0.05  # the agent's 20 Hz loop


@pytest.fixture
def sitl(tmp_path):
    binary = arducopter_binary()
    if binary is None:
        pytest.skip(f"{ARDUCOPTER_ENV} is unset: it names a locally built ArduCopter SITL binary")
    instance = SitlInstance.start(binary, tmp_path / "sitl0", instance=free_instance())
    yield instance
    instance.stop()


def test_adapter_flies_arducopter_sitl_take_off_velocity_leg_land(sitl, caplog):
    caplog.set_level(logging.INFO, logger="agent.links.mavlink")
    times: dict[str, float] = {}
    start = time.monotonic()

    async def fly() -> dict:
        vehicle = MavlinkVehicle(sitl.url, "ardupilot", Counters())
        try:
            await vehicle.connect(timeout_s=120.0)
            times["connected_s"] = time.monotonic() - start
            await vehicle.arm_and_takeoff(2.0, timeout_s=60.0)
            times["at_2m_s"] = time.monotonic() - start
            track: list[tuple[float, np.ndarray]] = []
            leg_start = time.monotonic()
            step = 0
            while (t := time.monotonic() - leg_start) < VELOCITY_S:
                vehicle.send_velocity(VELOCITY_ENU_MPS, 0.0, step=step, time_s=t)
                vehicle.poll()
                track.append((t, vehicle.latest_state().position_m.copy()))
                step += 1
                await asyncio.sleep(SETPOINT_PERIOD_S)
            reading = await vehicle.land_and_disarm(timeout_s=60.0)
            times["landed_s"] = time.monotonic() - start
            return {"track": track, "landed": reading.landed, "armed": vehicle.armed, "errors": list(vehicle.errors),
                    "rejected": vehicle.counters.rejected, "fallback": vehicle.streams.fallback,
                    "accepted": vehicle.streams.accepted}
        finally:
            vehicle.close()

    flown = asyncio.run(fly())
    assert sitl.process.poll() is None, sitl.log_tail()
    track = flown["track"]
    after = [(t, p) for t, p in track if t >= SETTLE_S]
    moved_m = float(np.linalg.norm(after[-1][1][:2] - after[0][1][:2]))
    commanded_m = float(np.linalg.norm(VELOCITY_ENU_MPS[:2])) * (after[-1][0] - after[0][0])
    print(f"SITL: {times}, moved {moved_m:.2f} m of {commanded_m:.2f} m commanded ({moved_m / commanded_m:.3f})")
    assert moved_m == pytest.approx(commanded_m, rel=0.15), (moved_m, commanded_m)
    assert flown["landed"] and not flown["armed"] and flown["errors"] == []
    assert flown["rejected"] == 0 and not flown["fallback"] and flown["accepted"] >= 7  # SET_MESSAGE_INTERVAL works
    assert sitl.stop() is not None and sitl.process.poll() is not None  # reaped


def test_two_sitl_copters_side_by_side_are_placed_in_one_swarm_frame(tmp_path):
    """`-I N --sysid N+1 --home ...` as a swarm run starts them; HOME_POSITION puts both local frames in one."""
    binary = arducopter_binary()
    if binary is None:
        pytest.skip(f"{ARDUCOPTER_ENV} is unset: it names a locally built ArduCopter SITL binary")
    origin = (-35.363262, 149.165237, 584.0)
    offsets_enu = [np.array([0.0, 0.0, 0.0]), np.array([4.0, 10.0, 0.0])]  # the second 10 m north, 4 m east
    first = free_instance()
    instances = []
    try:
        for k, offset in enumerate(offsets_enu):
            lat = origin[0] + np.degrees(offset[1] / EARTH_RADIUS_M)
            lon = origin[1] + np.degrees(offset[0] / (EARTH_RADIUS_M * np.cos(np.radians(origin[0]))))
            instances.append(SitlInstance.start(binary, tmp_path / f"sitl{k}", instance=free_instance(first + k),
                                                system_id=k + 1, home=(lat, lon, origin[2], 0.0)))

        async def connect_all():
            vehicles = [MavlinkVehicle(s.url, "ardupilot", Counters(), swarm_origin=origin) for s in instances]
            try:
                readings = await asyncio.gather(*(v.connect(timeout_s=120.0) for v in vehicles))
                return [r.position_m.copy() for r in readings], [v.system_id for v in vehicles]
            finally:
                for v in vehicles:
                    v.close()

        positions, system_ids = asyncio.run(connect_all())
    finally:
        for s in instances:
            s.stop()
    print(f"SITL pair in the swarm frame: {[p.round(2).tolist() for p in positions]}")
    assert system_ids == [1, 2]
    for position, offset in zip(positions, offsets_enu):
        assert position[:2] == pytest.approx(offset[:2], abs=0.5), positions  # EKF on the ground: within 0.5 m
