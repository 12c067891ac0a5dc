"""MavlinkVehicle -> a real MAVProxy process -> the sim's MavlinkEndpoint: take off to 2 m, hover, land (both profiles).

MAVProxy is a test-only tool: `pip install --no-deps mavproxy pyserial` (keeps its vtk dependency out)."""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from agent.links.mavlink import MavlinkVehicle, mavlink, mavutil
from sim.mavlink_endpoint import MavlinkEndpoint
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec
from tests.agent.links.test_mavlink import AUTOPILOTS, RED, Flight, free_udp_port, takeoff_hover_land
from transport.messages import Counters

pytest.importorskip("MAVProxy", reason="MAVProxy is not installed: pip install --no-deps mavproxy pyserial")

pytestmark = pytest.mark.processes

PACE_S = 0.008  # wall seconds per 20 ms physics step: at most ~2.5x real time, so MAVProxy's own loop keeps up
CONNECT_TIMEOUT_S = 80.0  # sim seconds (~30 s wall): MAVProxy's start-up on a loaded machine


def start_mavproxy(master_port: int | str, out_port: int, workdir) -> subprocess.Popen:
    """MAVProxy listening for the endpoint on master_port (or at a master URL), forwarding to out_port (loopback)."""
    master = master_port if isinstance(master_port, str) else f"udpin:127.0.0.1:{master_port}"
    command = [sys.executable, "-m", "MAVProxy.mavproxy", f"--master={master}",
               f"--out=udpout:127.0.0.1:{out_port}", "--daemon", "--non-interactive", "--no-state",
               "--default-modules=", "--streamrate=-1"]
    log = open(workdir / "mavproxy.log", "w")
    try:
        return subprocess.Popen(command, cwd=workdir, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
    finally:
        log.close()


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=5.0)


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_through_mavproxy_take_off_to_2m_hover_within_10cm_and_land(tmp_path, autopilot):
    master_port, out_port = free_udp_port(), free_udp_port()
    mavproxy = start_mavproxy(master_port, out_port, tmp_path)
    flight = Flight(autopilot, endpoint_port=master_port, vehicle_port=out_port)
    try:
        measured = asyncio.run(takeoff_hover_land(flight, pace_s=PACE_S, connect_timeout_s=CONNECT_TIMEOUT_S))
        assert mavproxy.poll() is None, (tmp_path / "mavproxy.log").read_text()
    finally:
        flight.close()
        stop(mavproxy)
    log = (tmp_path / "mavproxy.log").read_text()
    assert "NAV_LAND: ACCEPTED" in log and "COMPONENT_ARM_DISARM: ACCEPTED" in log  # the traffic went through it
    assert measured["hover_max_error_m"] < 0.1, measured
    assert measured["reading_position_error_m"] < 0.05, measured
    assert measured["landed"] and not measured["armed"] and measured["final_z_m"] < 0.2, measured
    assert flight.vehicle.errors == []
    assert flight.counters.rejected == 0  # a router's own traffic (its heartbeats, when it sends them) is not refused
    assert flight.vehicle.streams.accepted >= 1  # the stream requests went through MAVProxy to the autopilot


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_mavproxy_watches_beside_the_adapter_on_a_tcp_autopilot_and_changes_a_rate(tmp_path):
    """The endpoint as SITL's SERIAL0 (a TCP server); the adapter and MAVProxy both connect. Through MAVProxy's output
    a ground-station script sees the adapter's requested streams, asks for AUTOPILOT_VERSION and changes a rate."""
    world = PhysicsWorld(WorldSpec(vehicles=(VehicleSpec(0, "quadrotor", (0.0, 0.0, 2.0), RED),)))
    port, out_port = free_tcp_port(), free_udp_port()
    endpoint = MavlinkEndpoint(world, 0, f"tcpin:127.0.0.1:{port}", "ardupilot")
    vehicle = MavlinkVehicle(f"tcp:127.0.0.1:{port}", "ardupilot", Counters(), clock=lambda: world.time_s)
    mavproxy = start_mavproxy(f"tcp:127.0.0.1:{port}", out_port, tmp_path)
    station = mavutil.mavlink_connection(f"udpin:127.0.0.1:{out_port}", source_system=201, source_component=190)
    seen: list[tuple[float, str]] = []
    try:
        def run_until(done, wall_s: float) -> None:
            deadline = time.monotonic() + wall_s
            while not done() and time.monotonic() < deadline:
                world.step(0.02)
                endpoint.poll(world.time_s)
                vehicle.poll()
                while (msg := station.recv_msg()) is not None:
                    seen.append((world.time_s, msg.get_type()))
                time.sleep(0.004)  # sim at most ~4x real time: MAVProxy's loop keeps up

        kinds = lambda: {kind for _, kind in seen}  # noqa: E731
        run_until(lambda: {"SYS_STATUS", "GLOBAL_POSITION_INT", "HOME_POSITION"} <= kinds(), 45.0)
        assert {"SYS_STATUS", "GLOBAL_POSITION_INT", "HOME_POSITION", "LOCAL_POSITION_NED"} <= kinds(), kinds()
        station.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                      mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        run_until(lambda: "AUTOPILOT_VERSION" in kinds(), 15.0)
        assert "AUTOPILOT_VERSION" in kinds()

        def sys_status_hz(since_s: float) -> float:
            times = [t for t, kind in seen if kind == "SYS_STATUS" and t >= since_s]
            return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 2 else 0.0

        start_s = world.time_s
        run_until(lambda: world.time_s > start_s + 3.0, 15.0)
        before_hz = sys_status_hz(start_s)
        station.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                      mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1e5, 0, 0, 0, 0, 0)
        changed_s = world.time_s
        run_until(lambda: sys_status_hz(changed_s + 1.0) > 8.0 and world.time_s > changed_s + 3.0, 15.0)
        assert before_hz == pytest.approx(1.0, abs=0.3) and sys_status_hz(changed_s + 1.0) == pytest.approx(10, abs=2)
        assert vehicle.latest_state() is not None and vehicle.counters.rejected == 0
        assert mavproxy.poll() is None, (tmp_path / "mavproxy.log").read_text()
    finally:
        station.close()
        vehicle.close()
        stop(mavproxy)
        endpoint.close()
        world.close()
