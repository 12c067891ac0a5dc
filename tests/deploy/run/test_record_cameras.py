"""`world.record_cameras = true`: a vision run's log.mcap holds every camera frame, and each decodes to the picture
the agent's perception used (re-detected, it shows the neighbours that agent's detections of that frame name)."""

import msgspec
import numpy as np
import pytest

from control.camera_model import Intrinsics
from perception.marker_detection import MarkerIdentity, detect_markers
from sim.world_config import marker_colour
from tests.deploy.conftest import zenflock
from tests.deploy.run.run_log import channel_messages
from transport.messages import CameraMsg, DetectionsMsg

pytestmark = pytest.mark.processes

COUNT, DURATION_S, CAMERA_HZ, WIDTH, HEIGHT, MARKER_RADIUS_M = 3, 2.0, 10.0, 160, 120, 0.15

SCENARIO = f"""
name = "cams3"
seed = 2
duration_s = {DURATION_S}
dimension = 2
mode = "lockstep"
[agents]
count = {COUNT}
vehicle = "point"
initial = "perturbed"
initial_spread_m = 0.8
[graph]
edges = "complete"
[formation]
shape = "polygon"
scale_m = 1.5
[sensing]
mode = "vision"
camera_hz = {CAMERA_HZ}
fov_deg = 100.0
width = {WIDTH}
height = {HEIGHT}
marker_radius_m = {MARKER_RADIUS_M}
[control]
law = "bearing"
rate_hz = 20.0
max_speed_mps = 0.3
"""


def test_recorded_camera_frames_decode_to_what_perception_saw(tmp_path):
    path = tmp_path / "cams3.toml"
    path.write_text(SCENARIO)
    out = tmp_path / "run"
    result = zenflock("run", str(path), "--out", str(out), "--quiet", "--set", "world.record_cameras=true")
    assert result.returncode == 0, result.stderr[-2000:]
    frames = {}
    for topic, _, encoding, data in channel_messages(out, "/camera"):
        assert encoding == "json", topic
        msg = msgspec.json.decode(data, type=CameraMsg)
        assert topic.endswith(f"vehicle/{msg.agent}/camera")
        frames[(msg.agent, msg.step)] = msg
    per_agent = [sum(1 for agent, _ in frames if agent == i) for i in range(COUNT)]
    expected = int(DURATION_S * CAMERA_HZ)
    assert all(expected - 2 <= n <= expected + 1 for n in per_agent), per_agent  # every frame of the run
    detections = {}
    for _, _, _, data in channel_messages(out, "/detections"):
        msg = msgspec.json.decode(data, type=DetectionsMsg)
        detections[(msg.agent, msg.step)] = sorted(d.neighbour for d in msg.detections)
    compared = 0
    for (agent, step), msg in frames.items():
        (image,) = msg.images
        assert (image.width_px, image.height_px, len(image.rgb)) == (WIDTH, HEIGHT, WIDTH * HEIGHT * 3)
        pixels = np.frombuffer(image.rgb, dtype=np.uint8).reshape(HEIGHT, WIDTH, 3)
        assert pixels.std() > 5.0  # a picture, not a blank buffer
        if (agent, step) not in detections:
            continue
        identities = tuple(MarkerIdentity(j, tuple(marker_colour(j, COUNT)[:3]), MARKER_RADIUS_M)
                           for j in range(COUNT) if j != agent)
        fx, fy, cx, cy = image.intrinsics_px
        seen = detect_markers(pixels, Intrinsics(fx, fy, cx, cy, WIDTH, HEIGHT), identities)
        assert sorted(d.identity for d in seen) == detections[(agent, step)], (agent, step)
        compared += 1
    assert compared >= COUNT * (expected - 3)  # nearly every frame was one an agent's perception used
    assert any(detections.values())  # and its neighbours were in the picture

