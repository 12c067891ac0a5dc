"""The world's ROS robots ([world] serve = "ros"): each simulated ground base served as a ROS 1 robot, as its driver
would: geometry_msgs/Twist on <ns>/cmd_vel in (body frame), nav_msgs/Odometry on <ns>/odom out (the robot's odom
frame), and in vision mode its camera as usb_cam does, sensor_msgs/Image on <ns>/usb_cam/image_raw with
sensor_msgs/CameraInfo on <ns>/usb_cam/camera_info.

rospy delivers cmd_vel on its own thread; the world takes the newest Twist of each robot in `apply()` on its loop.
Like a base driver, a robot whose cmd_vel is older than CMD_TIMEOUT_S stops. A malformed Twist (non-finite) is
counted and dropped.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import Counter

import numpy as np
import rospy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, Image

from sim.local_frames import LocalFrames
from sim.physics import PhysicsWorld

CMD_TIMEOUT_S = 0.5  # a base driver's cmd_vel timeout (wall time): no Twist this long and the robot stops
LOOPBACK = "127.0.0.1"
MAX_ABS_TWIST = 1e3  # a Twist component beyond this is malformed
CAMERA_TOPIC = "usb_cam/image_raw"
CAMERA_INFO_TOPIC = "usb_cam/camera_info"


def start_node(name: str, master_uri: str) -> None:
    """This process's ROS node on loopback with `master_uri` (rospy's signal handlers off: the world has its own); a
    process that has its node already keeps it (rospy allows one per process)."""
    if rospy.core.is_initialized():
        return
    if not master_uri:
        raise ValueError("world.serve = ros: no master URI ([ros] master, or ROS_MASTER_URI)")
    os.environ["ROS_MASTER_URI"] = master_uri
    os.environ["ROS_IP"] = os.environ["ROS_HOSTNAME"] = LOOPBACK
    rospy.init_node(name, anonymous=False, disable_signals=True, disable_rosout=True)


class RosRobots:
    """The vehicles of `physics` (ground bases) as ROS robots under `namespaces`; odometry in `local_frames` (each
    robot's own odom frame) or, without, in the world frame."""

    def __init__(self, physics: PhysicsWorld, namespaces: tuple[str, ...], master_uri: str,
                 local_frames: LocalFrames | None = None, *, camera: bool = False) -> None:
        if len(namespaces) != physics.count:
            raise ValueError(f"namespaces: {len(namespaces)} names for {physics.count} vehicles")
        start_node("zenflock_world", master_uri)
        self.physics = physics
        self.namespaces = tuple(ns.rstrip("/") for ns in namespaces)
        self.local_frames = local_frames
        self.counters: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._twists: list[tuple[float, tuple[float, float, float]] | None] = [None] * physics.count
        self.holding = np.ones(physics.count, dtype=bool)
        self._odom = [rospy.Publisher(f"{ns}/odom", Odometry, queue_size=8) for ns in self.namespaces]
        self._cmd = [rospy.Subscriber(f"{ns}/cmd_vel", Twist, self._on_twist, callback_args=i, queue_size=8)
                     for i, ns in enumerate(self.namespaces)]
        self._images = self._infos = []
        if camera:
            self._images = [rospy.Publisher(f"{ns}/{CAMERA_TOPIC}", Image, queue_size=2) for ns in self.namespaces]
            # latched, as a driver's that is up before anyone asks: a late subscriber gets the last one at once
            self._infos = [rospy.Publisher(f"{ns}/{CAMERA_INFO_TOPIC}", CameraInfo, queue_size=2, latch=True)
                           for ns in self.namespaces]
        self._last_stamp_s = 0.0

    def _on_twist(self, msg, i: int) -> None:  # rospy's thread: check and hand over
        values = (msg.linear.x, msg.linear.y, msg.angular.z)
        if not all(math.isfinite(v) and abs(v) <= MAX_ABS_TWIST for v in values):
            with self._lock:
                self.counters["rejected"] += 1
            return
        with self._lock:
            self._twists[i] = (time.monotonic(), values)
            self.counters["twists"] += 1

    def apply(self, now_monotonic_s: float) -> int:
        """Each robot's newest Twist to its base, or a stop when its cmd_vel timed out; returns how many drove."""
        with self._lock:
            twists = list(self._twists)
        driven = 0
        for i, twist in enumerate(twists):
            if twist is not None and now_monotonic_s - twist[0] < CMD_TIMEOUT_S:
                self.physics.set_body_twist(i, *twist[1])
                self.holding[i] = False
                driven += 1
            elif not self.holding[i]:
                self.physics.hold(i)
                self.holding[i] = True
                self.counters["cmd_vel_timeouts"] += 1
        return driven

    def _stamp(self, clock_s: float) -> float:
        """The world's clock as the stamp, strictly after the previous one (odometry stamps order the attitudes)."""
        self._last_stamp_s = max(float(clock_s), self._last_stamp_s + 1e-6)
        return self._last_stamp_s

    def publish_odometry(self, clock_s: float) -> float:
        """Every robot's odometry at this instant, stamped `clock_s` on the world's clock (s since it started, as a
        simulator's /clock: Gazebo's robots stamp with sim time); returns the stamp, for the measurements of it."""
        states = self.physics.vehicle_states()
        positions, velocities, quaternions = states.positions_m, states.velocities_world_mps, states.quaternions_wxyz
        if self.local_frames is not None:
            positions, _, quaternions = self.local_frames.states_in_odometry(positions, velocities, quaternions)
        rotations = self.physics.rotations_world_body()
        body_velocities = np.einsum("nji,nj->ni", rotations, velocities)  # R^T v: the twist is in the child frame
        stamp_s = self._stamp(clock_s)
        stamp = rospy.Time.from_sec(stamp_s)
        for i, ns in enumerate(self.namespaces):
            msg = Odometry()
            msg.header.stamp = stamp
            msg.header.frame_id = f"{ns.lstrip('/')}/odom"
            msg.child_frame_id = f"{ns.lstrip('/')}/base_link"
            p, q = positions[i], quaternions[i]
            msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = map(float, p)
            o = msg.pose.pose.orientation
            o.w, o.x, o.y, o.z = map(float, q)
            v, w = body_velocities[i], states.angular_velocities_body_rps[i]
            msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.linear.z = map(float, v)
            msg.twist.twist.angular.x, msg.twist.twist.angular.y, msg.twist.twist.angular.z = map(float, w)
            self._odom[i].publish(msg)
        self.counters["odometry"] += len(self.namespaces)
        return stamp_s

    def publish_image(self, i: int, rgb: np.ndarray, intrinsics: np.ndarray, clock_s: float) -> None:
        """Vehicle i's camera frame (H, W, 3) uint8 RGB as usb_cam publishes it (rgb8), and its camera_info (K),
        stamped `clock_s` on the world's clock."""
        if not self._images:
            return
        height, width = rgb.shape[:2]
        image = Image(height=height, width=width, encoding="rgb8", is_bigendian=0, step=3 * width,
                      data=np.ascontiguousarray(rgb, dtype=np.uint8).tobytes())
        image.header.stamp = rospy.Time.from_sec(max(0.0, clock_s))
        image.header.frame_id = f"{self.namespaces[i].lstrip('/')}/camera"
        self.publish_camera_info(i, intrinsics, width, height, clock_s)
        self._images[i].publish(image)
        self.counters["images"] += 1

    def publish_camera_info(self, i: int, intrinsics: np.ndarray, width_px: int, height_px: int,
                            clock_s: float) -> None:
        """Vehicle i's CameraInfo (pinhole K, no distortion: the rendered camera's), latched for late subscribers."""
        if not self._infos:
            return
        k = np.asarray(intrinsics, dtype=float).reshape(3, 3)
        info = CameraInfo(height=height_px, width=width_px, distortion_model="plumb_bob", D=[0.0] * 5,
                          K=k.ravel().tolist(), R=np.eye(3).ravel().tolist(),
                          P=np.hstack([k, np.zeros((3, 1))]).ravel().tolist())
        info.header.stamp = rospy.Time.from_sec(max(0.0, clock_s))
        info.header.frame_id = f"{self.namespaces[i].lstrip('/')}/camera"
        self._infos[i].publish(info)

    def close(self) -> None:
        """Unregister every topic (the node ends with the process)."""
        for handle in [*self._odom, *self._cmd, *self._images, *self._infos]:
            handle.unregister()
