"""MAVLink 2 signing against ArduPilot's own firmware (one ArduCopter SITL, ZENFLOCK_ARDUCOPTER): before the swarm's
key, an unsigned ground station on another of the autopilot's ports changes its mode (the control); once the adapter
has handed over the key with SETUP_SIGNING, the same ground station can neither change the mode nor disarm it, and
gets no answer, while the signed adapter takes off, flies and lands. SITL's TCP ports serve one client each, so the
ground station is on SERIAL2 (TCP 5763 + 10 N) and the adapter on SERIAL1 (5762 + 10 N); SERIAL0 is off, as a signed
swarm run starts it (ArduPilot takes unsigned packets on SERIAL0 whatever its key)."""

from __future__ import annotations

import asyncio
import os
import secrets
import time

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from agent.links.mavlink import MavlinkVehicle  # noqa: E402
from deploy.hosts.sitl import ARDUCOPTER_ENV, SitlInstance, arducopter_binary, free_instance, serial0_port  # noqa: E402
from transport.messages import Counters  # noqa: E402

pytestmark = [pytest.mark.processes, pytest.mark.slow]
mavlink = mavutil.mavlink
LOITER, LAND, GUIDED = 5, 9, 4


@pytest.fixture
def sitl(tmp_path):
    binary = arducopter_binary()
    if binary is None:
        pytest.skip(f"{ARDUCOPTER_ENV} is unset: it names a locally built ArduCopter SITL binary")
    instance = SitlInstance.start(binary, tmp_path / "sitl0", instance=free_instance(), serials=("none", "tcp:2"))
    yield instance
    instance.stop()


class GroundStation:
    """An unsigned pymavlink ground station on SITL's SERIAL2."""

    def __init__(self, instance: int) -> None:
        self.conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{serial0_port(instance) + 3}", source_system=250,
                                               source_component=190)

    def heartbeat(self, timeout_s: float):
        return self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=timeout_s)

    def command(self, command: int, params: tuple, wait_s: float = 3.0) -> int | None:
        """Send a COMMAND_LONG (unsigned) to system 1; its COMMAND_ACK result, or None for no answer."""
        self.conn.mav.command_long_send(1, 1, command, 0, *params)
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
            if msg is not None and msg.command == command:
                return int(msg.result)
        return None


def test_signed_arducopter_refuses_an_unsigned_ground_station_and_flies_the_signed_swarm(sitl):
    gcs = GroundStation(sitl.instance)
    try:
        assert gcs.heartbeat(60.0) is not None, sitl.log_tail()
        # the control: unsigned, before the key, the ground station changes the mode
        assert gcs.command(mavlink.MAV_CMD_DO_SET_MODE, (1, LOITER, 0, 0, 0, 0, 0)) == mavlink.MAV_RESULT_ACCEPTED
        flown = asyncio.run(_fly_signed(sitl, gcs))
    finally:
        gcs.conn.close()
    print(f"signed ArduCopter SITL: {flown}")
    assert flown["confirmed"] and flown["errors"] == []
    assert flown["refused"] == {"mode": None, "disarm": None}  # dropped: no answer at all
    assert flown["mode_after"] == GUIDED and flown["armed_after"]
    assert flown["landed"] and not flown["armed"]


async def _fly_signed(sitl: SitlInstance, gcs: GroundStation) -> dict:
    url = f"tcp:127.0.0.1:{serial0_port(sitl.instance) + 2}"
    vehicle = MavlinkVehicle(url, "ardupilot", Counters(), signing_key=secrets.token_bytes(32))
    try:
        await vehicle.connect(timeout_s=120.0)
        confirmed = vehicle.signing.confirmed
        await vehicle.arm_and_takeoff(2.0, timeout_s=60.0)
        refused = {}
        for name, command, params in (("mode", mavlink.MAV_CMD_DO_SET_MODE, (1, LAND, 0, 0, 0, 0, 0)),
                                      ("disarm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0, 21196, 0, 0, 0, 0, 0))):
            refused[name] = await asyncio.to_thread(gcs.command, command, params)
        for _ in range(200):  # 2 s of the adapter's view: still GUIDED, still armed
            vehicle.hold(step=0, time_s=0.0)
            vehicle.poll()
            await asyncio.sleep(0.01)
        mode_after, armed_after = vehicle.mode, vehicle.armed
        reading = await vehicle.land_and_disarm(timeout_s=60.0)
        return {"confirmed": confirmed, "refused": refused, "mode_after": mode_after, "armed_after": armed_after,
                "landed": reading.landed, "armed": vehicle.armed, "errors": list(vehicle.errors),
                "signature_refused": vehicle.stats["signature_refused"]}
    finally:
        vehicle.close()
