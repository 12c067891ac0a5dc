"""The world's ROS robots against Debian's own tools and a real rosmaster: a Twist that `rostopic pub` sends on
cmd_vel drives the simulated base (body frame; a unicycle drops the sideways part), `rostopic echo` reads its
odometry in its odom frame, a cmd_vel that stops coming stops the robot, a malformed Twist is counted and dropped."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from control.ground_drive import GroundLimits
from sim.local_frames import LocalFrames
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec
from tests.ros_tools import requires_ros, ros_tool, rostopic_pub

pytestmark = [pytest.mark.processes, requires_ros]


class _Serving:
    """The world's loop on a thread: newest cmd_vel in, 50 ms of physics, odometry out (the test reads after stop)."""

    def __init__(self, robots, world) -> None:
        self.robots, self.world = robots, world
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.robots.apply(time.monotonic())
            self.world.step(0.05)
            self.robots.publish_odometry(self.world.time_s)
            time.sleep(0.03)  # about a control period

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=10)


def _until(predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.05)  # poll interval of this bounded wait
    return predicate()


def _value(text: str, key: str) -> float:
    return float(text.split(f"{key}:", 1)[1].split()[0])


def test_cmd_vel_drives_the_bases_and_odometry_is_in_each_odom_frame(ros_master):
    from sim.ros_robots import RosRobots
    spec = WorldSpec((VehicleSpec(0, "omni", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 1.0), initial_yaw_rad=math.pi / 2),
                      VehicleSpec(1, "unicycle", (3.0, 0.0, 0.0), (0.0, 1.0, 0.0, 1.0))))
    world = PhysicsWorld(spec, ground_limits=GroundLimits(max_speed_mps=0.5))
    # robot 1's odom frame: at its spawn point, turned +90 deg from the world's
    frames = LocalFrames(yaws_rad=np.array([0.0, math.pi / 2]), origins_m=np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]))
    robots = RosRobots(world, ("/w0", "/w1"), ros_master, frames)
    try:
        twist = "{linear: {x: 0.2, y: 0.1}, angular: {z: 0.0}}"
        with rostopic_pub("/w0/cmd_vel", "geometry_msgs/Twist", twist, ros_master), \
                rostopic_pub("/w1/cmd_vel", "geometry_msgs/Twist", twist, ros_master), _Serving(robots, world):
            assert _until(lambda: not robots.holding.any() and world.time_s > 1.0, 90.0), robots.counters
            echo = ros_tool(["rostopic", "echo", "-n", "1", "/w1/odom"], ros_master, 90.0)
        v = world.velocities_mps()
        np.testing.assert_allclose(v[0, :2], (-0.1, 0.2), atol=1e-3)  # the omni base faces +y: body (0.2, 0.1)
        np.testing.assert_allclose(v[1, :2], (0.2, 0.0), atol=1e-3)   # the unicycle: no sideways part
        assert echo.returncode == 0, echo.stderr[-500:]
        assert 'frame_id: "w1/odom"' in echo.stdout and 'child_frame_id: "w1/base_link"' in echo.stdout
        pose = echo.stdout.split("pose:", 1)[1]
        assert _value(pose, "x") == pytest.approx(0.0, abs=1e-6)   # moving along world +x = odom -y
        assert _value(pose, "y") < -0.05
        orientation = pose.split("orientation:", 1)[1]
        assert _value(orientation, "z") == pytest.approx(-math.sqrt(0.5), abs=1e-4)  # world yaw 0 = odom -90 deg
        twist_part = echo.stdout.split("twist:", 1)[1].split("linear:", 1)[1]
        assert _value(twist_part, "x") == pytest.approx(0.2, abs=1e-3)  # in the child (body) frame

        with _Serving(robots, world):  # nobody sends cmd_vel any more: each robot's timeout stops it
            assert _until(lambda: robots.holding.all(), 10.0)
        world.step(0.2)
        assert np.linalg.norm(world.velocities_mps()[:, :2]) < 1e-3
        assert robots.counters["cmd_vel_timeouts"] == 2

        bad = "{linear: {x: .nan}, angular: {z: 0.0}}"
        with rostopic_pub("/w0/cmd_vel", "geometry_msgs/Twist", bad, ros_master), _Serving(robots, world):
            assert _until(lambda: robots.counters["rejected"] >= 3, 60.0), robots.counters
        assert robots.holding[0]  # a malformed Twist never drove it
    finally:
        robots.close()
