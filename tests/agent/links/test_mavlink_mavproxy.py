"""MavlinkVehicle -> a real MAVProxy process -> the sim's MavlinkEndpoint: take off to 2 m, hover, land (both profiles).

MAVProxy is a test-only tool: `pip install --no-deps mavproxy pyserial` (keeps its vtk dependency out)."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys

import pytest

from tests.agent.links.test_mavlink import AUTOPILOTS, Flight, free_udp_port, takeoff_hover_land

pytest.importorskip("MAVProxy", reason="MAVProxy is not installed: pip install --no-deps mavproxy pyserial")

pytestmark = pytest.mark.processes

PACE_S = 0.008  # wall seconds per 20 ms physics step: at most ~2.5x real time, so MAVProxy's own loop keeps up
CONNECT_TIMEOUT_S = 80.0  # sim seconds (~30 s wall): MAVProxy's start-up on a loaded machine


def start_mavproxy(master_port: int, out_port: int, workdir) -> subprocess.Popen:
    """MAVProxy listening for the endpoint on master_port, forwarding to the adapter on out_port (loopback only)."""
    command = [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{master_port}",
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
