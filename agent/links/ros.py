"""The ROS 1 link: a robot's Vehicle on a ROS mobile base, geometry_msgs/Twist on <ns>/cmd_vel (body frame), its
nav_msgs/Odometry on <ns>/odom (the robot's own odom frame: a local frame, as [estimation] frame = "local" means).

rospy is imported only here, in agent/links/ros_node.py and agent/links/ros_camera.py on the robot's side, and in
sim/ros_robots.py for the world's simulated ROS robots. A law's velocity is in the odom frame; an omni base takes it
in its body frame (R^T u, the yaw rate as angular.z), a unicycle as (v, omega) by the look-ahead rule
(control.ground_drive.unicycle_twist). Link-loss failsafe as over MAVLink: odom older than LINK_TIMEOUT_S is a lost
link (the agent holds), and holding is a zero Twist. rospy delivers odom on its own thread; `poll()` takes it in on
the agent's loop. Malformed odometry (non-finite, not a unit quaternion) is counted as rejected and dropped.
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from collections import deque

import numpy as np
import rospy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry

from agent.links.attitude_history import AttitudeHistory
from agent.links.readings import VehicleReading
from agent.links.receive_checks import check_unit_quaternion, rotation_from_wxyz
from agent.links.ros_node import ros_node
from control.ground_drive import GroundLimits, body_from_world_xy, limit_twist, unicycle_twist
from transport.messages import Counters, RejectedMessage

LINK_TIMEOUT_S = 0.5  # no odom for this long (wall time) = link lost: the agent holds (a zero Twist)
MAX_ABS_ODOM = 1e6    # an odom value beyond this (m, m/s) is refused as malformed
INBOX = 32            # odom messages kept between two polls (the newest ones)


def odom_reading(msg) -> tuple[float, tuple, np.ndarray, tuple, np.ndarray]:
    """An Odometry as (stamp s, position, R_odom_body, velocity in the odom frame, body rates); RejectedMessage naming
    the field when it is malformed. Its twist is in the child (body) frame, as nav_msgs/Odometry defines it."""
    pose, twist = msg.pose.pose, msg.twist.twist
    p = (pose.position.x, pose.position.y, pose.position.z)
    q = (pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z)
    v = (twist.linear.x, twist.linear.y, twist.linear.z)
    w = (twist.angular.x, twist.angular.y, twist.angular.z)
    for field, values in (("pose.position", p), ("pose.orientation", q), ("twist.linear", v), ("twist.angular", w)):
        if not all(math.isfinite(c) and abs(c) <= MAX_ABS_ODOM for c in values):
            raise RejectedMessage(f"Odometry.{field}: not finite or out of range: {values}")
    check_unit_quaternion(q, "Odometry.pose.orientation")
    rotation = rotation_from_wxyz(q, "Odometry.pose.orientation")
    stamp_s = msg.header.stamp.to_sec()
    velocity = tuple((rotation @ np.asarray(v, dtype=float)).tolist())
    return stamp_s, p, rotation, velocity, np.asarray(w, dtype=float)


class RosVehicle:
    """Vehicle over ROS 1 (cmd_vel out, odom in) for the agent of `ctx`: namespace, master and base kind from its
    config (AgentConfig.ros_namespace, ros_master_uri, ground_kind)."""

    def __init__(self, ctx) -> None:
        cfg = ctx.config
        if cfg.ground_kind not in ("omni", "unicycle"):
            raise ValueError(f"the ros link drives ground bases (omni or unicycle): got vehicle {cfg.ground_kind!r}")
        self.index, self.counters = cfg.agent_id, ctx.counters
        self.namespace = cfg.ros_namespace.rstrip("/") or f"/robot_{cfg.agent_id}"
        self.kind = cfg.ground_kind
        self.limits = GroundLimits(max_speed_mps=cfg.max_speed_mps, max_yaw_rate_rps=cfg.ground_max_yaw_rate_rps,
                                   lookahead_m=cfg.ground_lookahead_m)
        self.status_reason = f"waiting for {self.namespace}/odom"
        ros_node(f"zenflock_agent_{cfg.agent_id}", cfg.ros_master_uri)
        self._lock = threading.Lock()
        self._arrived: deque = deque(maxlen=INBOX)
        self.attitudes = AttitudeHistory()
        self._reading: VehicleReading | None = None
        self._last_rx_monotonic_s = -math.inf
        self._holding = True
        self.twists_sent = 0
        self._cmd = rospy.Publisher(f"{self.namespace}/cmd_vel", Twist, queue_size=4)
        self._odom = rospy.Subscriber(f"{self.namespace}/odom", Odometry, self._on_odom, queue_size=INBOX)

    def _on_odom(self, msg) -> None:  # rospy's thread: only hand it over
        with self._lock:
            self._arrived.append((time.monotonic(), msg))

    async def connect(self, timeout_s: float) -> None:
        """Wait (polling) until the first odom has come, at most `timeout_s`; a TimeoutError naming the topic."""
        deadline = time.monotonic() + timeout_s
        while self._reading is None:
            self.poll()
            if self._reading is not None:
                break
            if time.monotonic() > deadline:
                raise TimeoutError(f"no odometry on {self.namespace}/odom within {timeout_s:.0f} s")
            await asyncio.sleep(0.02)  # poll interval of this bounded wait
        self.status_reason = ""

    def poll(self) -> None:
        with self._lock:
            arrived, self._arrived = list(self._arrived), deque(maxlen=INBOX)
        for received_s, msg in arrived:
            try:
                stamp_s, position, rotation, velocity, rates = odom_reading(msg)
            except (RejectedMessage, AttributeError, TypeError, ValueError):
                self.counters.rejected += 1
                continue
            self.attitudes.add(stamp_s, rotation, rates)
            self._last_rx_monotonic_s = received_s
            self._reading = VehicleReading(-1, stamp_s, position, velocity, rotation, True, False, self._holding,
                                           attitude_time_s=stamp_s)

    def latest_state(self) -> VehicleReading | None:
        return self._reading

    def attitude_at(self, vehicle_time_s: float) -> np.ndarray | None:
        """The attitude at an odom stamp (ROS time, s), from the odometry around it (SenseMsg.vehicle_time_s)."""
        return self.attitudes.at(vehicle_time_s)

    def link_ok(self, now_monotonic_s: float) -> bool:
        return now_monotonic_s - self._last_rx_monotonic_s < LINK_TIMEOUT_S

    def _yaw_rad(self) -> float:
        r = self._reading.rotation_world_body if self._reading is not None else np.eye(3)
        return math.atan2(r[1, 0], r[0, 0])

    def _publish(self, forward: float, lateral: float, yaw_rate: float) -> None:
        forward, lateral, yaw_rate = limit_twist(forward, lateral, yaw_rate, self.limits)
        twist = Twist()
        twist.linear.x, twist.linear.y, twist.angular.z = forward, lateral, yaw_rate
        self._cmd.publish(twist)
        self.twists_sent += 1
        self.counters.sent += 1

    def send_velocity(self, velocity_world_mps: np.ndarray, yaw_rate_rps: float, *, step: int, time_s: float) -> None:
        """The law's velocity (odom frame) as this base's cmd_vel: omni R^T u with the yaw rate, unicycle (v, omega)."""
        self._holding = False
        yaw = self._yaw_rad()
        if self.kind == "unicycle":
            v, omega = unicycle_twist(velocity_world_mps, yaw, self.limits.lookahead_m)
            self._publish(v, 0.0, omega)
        else:
            forward, lateral = body_from_world_xy(velocity_world_mps, yaw)
            self._publish(forward, lateral, float(yaw_rate_rps))

    def hold(self, *, step: int, time_s: float) -> None:
        """A ground base holds by standing still: a zero Twist (sent every tick, as a robot's cmd_vel timeout wants)."""
        self._holding = True
        self._publish(0.0, 0.0, 0.0)

    def arm(self) -> None:
        """A ROS base has no arming: nothing to do."""

    def takeoff(self, altitude_m: float) -> None:
        """A ground base stays on the ground."""

    def land(self) -> None:
        """A ground base 'lands' by stopping."""
        self.hold(step=-1, time_s=0.0)

    def close(self) -> None:
        try:
            self.hold(step=-1, time_s=0.0)  # leave the robot standing still
        except rospy.ROSException:
            pass
        self._odom.unregister()
        self._cmd.unregister()


def open_vehicle(ctx) -> RosVehicle:
    return RosVehicle(ctx)
