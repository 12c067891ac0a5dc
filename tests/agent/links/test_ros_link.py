"""The ROS link against Debian's own ROS 1 tools and a real rosmaster: odometry that `rostopic pub` sends becomes the
agent's state (odom frame, body twist turned to the frame), the law's velocity goes out as the Twist that
`rostopic echo` reads (omni: body frame; unicycle: the look-ahead rule), stale odometry is a lost link, and malformed
odometry is counted and dropped."""

from __future__ import annotations

import asyncio
import math
import threading
import time

import numpy as np
import pytest

from agent.config import AgentConfig
from tests.ros_tools import requires_ros, ros_tool, rostopic_pub

pytestmark = [pytest.mark.processes, requires_ros]

YAW_90 = "{pose: {pose: {position: {x: 1.0, y: 2.0}, orientation: {z: 0.7071068, w: 0.7071068}}}, " \
         "twist: {twist: {linear: {x: 0.5}}}}"


class _Ctx:
    def __init__(self, config, counters):
        self.config, self.counters = config, counters


def _vehicle(master: str, kind: str, namespace: str):
    from agent.links.ros import RosVehicle
    from transport.messages import Counters
    config = AgentConfig(agent_id=0, swarm="t", count=1, neighbours=(), desired_positions_m=((0.0, 0.0, 0.0),),
                         vehicle_link="ros", ros_namespace=namespace, ros_master_uri=master, ground_kind=kind,
                         max_speed_mps=0.5, ground_lookahead_m=0.2)
    return RosVehicle(_Ctx(config, Counters()))


def _twist_seen(vehicle, velocity, master: str, topic: str) -> str:
    """What `rostopic echo -n 1` prints of `topic` while the link sends `velocity` every 50 ms."""
    done = threading.Event()

    def send() -> None:
        while not done.is_set():
            vehicle.poll()
            vehicle.send_velocity(np.array(velocity), 0.0, step=-1, time_s=0.0)
            time.sleep(0.05)  # a control period

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    try:
        return ros_tool(["rostopic", "echo", "-n", "1", topic], master, 90.0).stdout
    finally:
        done.set()
        sender.join(timeout=5)


def _field(text: str, block: str, axis: str) -> float:
    section = text.split(f"{block}:", 1)[1]
    return float(section.split(f"{axis}:", 1)[1].split()[0])


def test_odometry_in_and_body_frame_twist_out(ros_master):
    vehicle = _vehicle(ros_master, "omni", "/omni_a")
    with rostopic_pub("/omni_a/odom", "nav_msgs/Odometry", YAW_90, ros_master):
        asyncio.run(vehicle.connect(60.0))
        state = vehicle.latest_state()
        assert state.position_m == pytest.approx((1.0, 2.0, 0.0))
        yaw = math.atan2(state.rotation_world_body[1, 0], state.rotation_world_body[0, 0])
        assert yaw == pytest.approx(math.pi / 2, abs=1e-6)
        np.testing.assert_allclose(state.velocity_world_mps, (0.0, 0.5, 0.0), atol=1e-6)  # body +x is world +y
        assert vehicle.link_ok(time.monotonic()) and vehicle.status_reason == ""
        # facing +y, world +x is the base's right: cmd_vel linear.y = -0.3
        seen = _twist_seen(vehicle, (0.3, 0.0, 0.0), ros_master, "/omni_a/cmd_vel")
        assert _field(seen, "linear", "x") == pytest.approx(0.0, abs=1e-6)
        assert _field(seen, "linear", "y") == pytest.approx(-0.3, abs=1e-6)
    deadline = time.monotonic() + 5.0  # the publisher is gone: within LINK_TIMEOUT_S the link is lost
    while vehicle.link_ok(time.monotonic()) and time.monotonic() < deadline:
        vehicle.poll()
        time.sleep(0.05)
    assert not vehicle.link_ok(time.monotonic())
    vehicle.close()


def test_unicycle_twist_by_the_lookahead_rule_and_a_speed_limit(ros_master):
    vehicle = _vehicle(ros_master, "unicycle", "/uni_a")
    with rostopic_pub("/uni_a/odom", "nav_msgs/Odometry", YAW_90, ros_master):
        asyncio.run(vehicle.connect(60.0))
        # facing +y, u = (0.1, 0.1): v = h.u = 0.1, omega = h_perp.u / l = (-1, 0).u / 0.2 = -0.5
        seen = _twist_seen(vehicle, (0.1, 0.1, 0.0), ros_master, "/uni_a/cmd_vel")
        assert _field(seen, "linear", "x") == pytest.approx(0.1, abs=1e-6)
        assert _field(seen, "linear", "y") == pytest.approx(0.0, abs=1e-9)
        assert _field(seen, "angular", "z") == pytest.approx(-0.5, abs=1e-6)
        seen = _twist_seen(vehicle, (0.0, 3.0, 0.0), ros_master, "/uni_a/cmd_vel")
        assert _field(seen, "linear", "x") == pytest.approx(0.5, abs=1e-6)  # max_speed_mps
    vehicle.close()


def test_malformed_odometry_is_counted_and_dropped(ros_master):
    vehicle = _vehicle(ros_master, "omni", "/omni_b")
    bad = "{pose: {pose: {orientation: {z: 3.0, w: 0.0}}}}"  # not a unit quaternion
    with rostopic_pub("/omni_b/odom", "nav_msgs/Odometry", bad, ros_master):
        deadline = time.monotonic() + 60.0
        while vehicle.counters.rejected < 3 and time.monotonic() < deadline:
            vehicle.poll()
            time.sleep(0.05)
    assert vehicle.counters.rejected >= 3
    assert vehicle.latest_state() is None and not vehicle.link_ok(time.monotonic())
    vehicle.close()
