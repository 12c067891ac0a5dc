"""A ROS 1 camera as a camera-link source (`--camera ros:/nexus1/usb_cam/image_raw`): sensor_msgs/Image (rgb8, bgr8,
mono8) or sensor_msgs/CompressedImage (a topic ending in /compressed), and the camera's sensor_msgs/CameraInfo (the
sibling topic camera_info, as image_transport names it) as its calibration when no file is given."""

from __future__ import annotations

import os
import threading
import time

import cv2
import numpy as np
import rospy
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from agent.links.camera_calibration import CalibrationError, CameraCalibration
from agent.links.ros_node import ros_node

SCHEME = "ros:"
WAIT_S = 0.5  # read() wakes this often to see whether it was closed


def ros_topic(spec: str) -> str:
    """'ros:/ns/usb_cam/image_raw' -> '/ns/usb_cam/image_raw' (a ValueError for anything else)."""
    topic = spec[len(SCHEME):] if spec.startswith(SCHEME) else ""
    if not topic.startswith("/") or topic.endswith("/") or " " in topic:
        raise ValueError(f"a ROS camera is ros:/TOPIC (e.g. ros:/nexus1/usb_cam/image_raw): got {spec!r}")
    return topic


def camera_info_topic(image_topic: str) -> str:
    """The camera_info beside an image topic: /ns/usb_cam/image_raw[/compressed] -> /ns/usb_cam/camera_info."""
    base = image_topic.removesuffix("/compressed")
    return f"{base.rsplit('/', 1)[0]}/camera_info"


def _node(name: str, master_uri: str) -> None:
    ros_node(name, master_uri or os.environ.get("ROS_MASTER_URI", ""))


def image_rgb(msg) -> np.ndarray:
    """An Image or CompressedImage as (H, W, 3) uint8 RGB; an empty array for an encoding it cannot read (the reader
    counts it as garbage)."""
    if isinstance(msg, CompressedImage):
        bgr = cv2.imdecode(np.frombuffer(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        return np.zeros((0, 0, 3), np.uint8) if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    channels = {"rgb8": 3, "bgr8": 3, "mono8": 1}.get(msg.encoding)
    if channels is None or msg.step < msg.width * channels or len(msg.data) < msg.step * msg.height:
        return np.zeros((0, 0, 3), np.uint8)
    rows = np.frombuffer(msg.data, dtype=np.uint8, count=msg.step * msg.height).reshape(msg.height, msg.step)
    pixels = rows[:, :msg.width * channels].reshape(msg.height, msg.width, channels)
    if msg.encoding == "bgr8":
        return cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB)
    if msg.encoding == "mono8":
        return cv2.cvtColor(pixels, cv2.COLOR_GRAY2RGB)
    return pixels.copy()


class RosImageSource:
    """The frames of one ROS image topic, newest first (older ones are dropped by the reader), stamped on arrival."""

    live = True

    def __init__(self, spec: str, node_name: str = "zenflock_camera", master_uri: str = "") -> None:
        self.topic = ros_topic(spec)
        _node(node_name, master_uri)
        self._condition = threading.Condition()
        self._msg = None
        self._received_s = 0.0
        self._closed = False
        kind = CompressedImage if self.topic.endswith("/compressed") else Image
        self._sub = rospy.Subscriber(self.topic, kind, self._on_image, queue_size=1, buff_size=2 ** 24)

    def _on_image(self, msg) -> None:  # rospy's thread
        with self._condition:
            self._msg, self._received_s = msg, time.monotonic()
            self._condition.notify_all()

    def read(self):
        with self._condition:
            while self._msg is None and not self._closed:
                self._condition.wait(WAIT_S)
            msg, received_s, self._msg = self._msg, self._received_s, None
        if msg is None:
            return None, time.monotonic(), None, None
        return image_rgb(msg), received_s, None, None

    def close(self) -> None:
        with self._condition:
            self._closed = True
            self._condition.notify_all()
        self._sub.unregister()


def calibration_from_camera_info(spec: str, timeout_s: float, node_name: str = "zenflock_camera",
                                 master_uri: str = "") -> CameraCalibration:
    """The camera's calibration from the first CameraInfo on the image topic's camera_info (K, D, width, height);
    CalibrationError naming the topic when none comes within timeout_s or it holds no K."""
    topic = camera_info_topic(ros_topic(spec))
    _node(node_name, master_uri)
    try:
        info = rospy.wait_for_message(topic, CameraInfo, timeout=timeout_s)
    except rospy.ROSException:
        raise CalibrationError(f"{topic}: no CameraInfo within {timeout_s:.0f} s: give --calibration FILE") from None
    k = np.asarray(info.K, dtype=float).reshape(3, 3)
    if not (np.all(np.isfinite(k)) and k[0, 0] > 0 and k[1, 1] > 0 and info.width > 0 and info.height > 0):
        raise CalibrationError(f"{topic}: CameraInfo without a camera matrix K or size: give --calibration FILE")
    distortion = np.asarray(info.D if len(info.D) else [0.0] * 5, dtype=float)
    return CameraCalibration(k, distortion, int(info.width), int(info.height))
