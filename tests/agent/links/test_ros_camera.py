"""The ROS camera source of the camera link (ros:/TOPIC): sensor_msgs/Image encodings and CompressedImage to RGB,
the camera_info beside an image topic, and, against Debian's `rostopic pub` and a real master, frames and the
calibration a camera_info gives."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tests.ros_tools import requires_ros, rostopic_pub

pytestmark = requires_ros


def test_topics_and_the_camera_info_beside_them():
    from agent.links.ros_camera import camera_info_topic, ros_topic
    assert ros_topic("ros:/nexus1/usb_cam/image_raw") == "/nexus1/usb_cam/image_raw"
    assert camera_info_topic("/nexus1/usb_cam/image_raw") == "/nexus1/usb_cam/camera_info"
    assert camera_info_topic("/nexus1/usb_cam/image_raw/compressed") == "/nexus1/usb_cam/camera_info"
    for bad in ("ros:nexus1/image", "ros:/", "/nexus1/image_raw"):
        with pytest.raises(ValueError, match="ros:/TOPIC"):
            ros_topic(bad)


def test_image_encodings_and_compressed_frames_become_rgb():
    import cv2
    from sensor_msgs.msg import CompressedImage, Image

    from agent.links.ros_camera import image_rgb
    rgb = np.arange(2 * 4 * 3, dtype=np.uint8).reshape(2, 4, 3)
    padded = np.zeros((2, 16), dtype=np.uint8)  # rows padded past width * 3, as some drivers send them
    padded[:, :12] = rgb.reshape(2, 12)
    np.testing.assert_array_equal(image_rgb(Image(height=2, width=4, encoding="rgb8", step=16,
                                                  data=padded.tobytes())), rgb)
    bgr = rgb[:, :, ::-1].copy()
    np.testing.assert_array_equal(image_rgb(Image(height=2, width=4, encoding="bgr8", step=12, data=bgr.tobytes())),
                                  rgb)
    mono = image_rgb(Image(height=2, width=4, encoding="mono8", step=4, data=bytes(range(8))))
    assert mono.shape == (2, 4, 3) and mono[1, 3].tolist() == [7, 7, 7]
    ok, png = cv2.imencode(".png", bgr)
    np.testing.assert_array_equal(image_rgb(CompressedImage(format="png", data=png.tobytes())), rgb)
    # what it cannot read is an empty frame, which the reader counts as garbage
    assert image_rgb(Image(height=2, width=4, encoding="16UC1", step=8, data=bytes(16))).size == 0
    assert image_rgb(Image(height=2, width=4, encoding="rgb8", step=12, data=bytes(5))).size == 0


@pytest.mark.processes
def test_frames_and_calibration_from_a_ros_camera(ros_master):
    from agent.links.ros_camera import RosImageSource, calibration_from_camera_info
    info = ("{width: 4, height: 2, distortion_model: plumb_bob, D: [0.1, 0.0, 0.0, 0.0, 0.0], "
            "K: [200.0, 0.0, 2.0, 0.0, 201.0, 1.0, 0.0, 0.0, 1.0]}")
    image = "{height: 2, width: 4, encoding: rgb8, step: 12, data: [" + ", ".join(str(v) for v in range(24)) + "]}"
    with rostopic_pub("/cam_a/usb_cam/camera_info", "sensor_msgs/CameraInfo", info, ros_master, rate_hz=5.0), \
            rostopic_pub("/cam_a/usb_cam/image_raw", "sensor_msgs/Image", image, ros_master, rate_hz=10.0):
        calibration = calibration_from_camera_info("ros:/cam_a/usb_cam/image_raw", 60.0, master_uri=ros_master)
        assert (calibration.width_px, calibration.height_px) == (4, 2)
        assert calibration.camera_matrix[0, 0] == 200.0 and calibration.camera_matrix[1, 2] == 1.0
        assert calibration.distortion[0] == pytest.approx(0.1)
        source = RosImageSource("ros:/cam_a/usb_cam/image_raw", master_uri=ros_master)
        try:
            rgb, captured_s, source_s, quaternion = source.read()
            assert rgb.shape == (2, 4, 3) and rgb[1, 3].tolist() == [21, 22, 23]
            assert abs(captured_s - time.monotonic()) < 5.0 and source_s is None and quaternion is None
        finally:
            source.close()
    from agent.links.camera_calibration import CalibrationError
    with pytest.raises(CalibrationError, match="/nobody/usb_cam/camera_info: no CameraInfo"):
        calibration_from_camera_info("ros:/nobody/usb_cam/image_raw", 1.0, master_uri=ros_master)
