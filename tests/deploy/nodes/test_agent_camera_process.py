"""`zenflock agent --camera FILE --calibration FILE` as a process on a real router beside a `zenflock world`: the
robot's own camera (a video file of rendered markers) drives its perception, and what it shares is what the frames
show (the pipeline's bearings in-process, and the render's truth), while the world supplies its vehicle."""

import asyncio
import subprocess
import sys

import cv2
import numpy as np
import pytest

from agent.links.camera_calibration import CameraCalibration, save_calibration
from deploy.run.processes import free_tcp_port, until_listening
from perception.vision_pipeline import VisionPipeline
from tests.deploy.conftest import ROOT
from transport.keys import Keys
from transport.messages import OpsMsg, ShareMsg, StatusMsg, decode, encode
from transport.session import SessionConfig, Transport

pytestmark = pytest.mark.processes

SWARM = "camproc"
FRAMES, FPS = 60, 30.0
WAIT_S = 120.0  # wall, for the agent's first shares from the camera (three processes start on a loaded machine)

# geometric sensing for the world (it renders nothing); --camera turns agent 0 to the vision pipeline on its frames
SCENARIO = f"""
name = "camproc"
swarm = "{SWARM}"
seed = 1
duration_s = 60.0
dimension = 3
mode = "realtime"
[agents]
count = 4
vehicle = "point"
initial = [[0.0, 0.0, 1.0], [3.0, 0.0, 1.0], [6.0, 0.0, 1.0], [9.0, 0.0, 1.0]]
initial_yaw = "zero"
[graph]
edges = "complete"
[formation]
shape = "points"
points = [[0.0, 0.0, 1.0], [3.0, 0.0, 1.0], [6.0, 0.0, 1.0], [9.0, 0.0, 1.0]]
[sensing]
marker_radius_m = 0.15
[control]
law = "bearing"
rate_hz = 20.0
[world]
record = false
"""


def _spawn(args, logs, name):
    log = open(logs / f"{name}.log", "w")
    return subprocess.Popen([sys.executable, "-m", "deploy.cli", *args], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)


def test_an_agent_process_on_its_own_camera_shares_what_the_video_shows(tmp_path):
    from deploy.bench.rendered_scenes import SceneParams, generate_scene_frames
    (scene,) = generate_scene_frames(1, SceneParams(seed=3))  # observer 0 and markers of robots 1-3 in view
    video, calibration = tmp_path / "front.mkv", tmp_path / "front.yaml"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), FPS, (320, 240))
    for _ in range(FRAMES):  # one still scene, 2 s of it: every frame shows the same bearings
        writer.write(cv2.cvtColor(scene.image, cv2.COLOR_RGB2BGR))
    writer.release()
    save_calibration(calibration, CameraCalibration(scene.intrinsics.matrix, np.zeros(5), 320, 240))
    expected = {m.neighbour: np.asarray(m.bearing_body) for m in VisionPipeline(scene.colours, 0.15).step(
        {"front": scene.image}, {"front": scene.intrinsics}, 0.0).measurements}
    assert sorted(expected) == [1, 2, 3]
    path = tmp_path / "camproc.toml"
    path.write_text(SCENARIO)
    router = f"tcp/127.0.0.1:{free_tcp_port()}"
    procs = [_spawn(["router", "--listen", router], tmp_path, "router")]
    try:
        assert asyncio.run(until_listening(router, procs[0], timeout_s=60.0)), "the router did not listen"
        procs.append(_spawn(["world", "--scenario", str(path), "--router", router], tmp_path, "world"))
        procs.append(_spawn(["agent", "--scenario", str(path), "--id", "0", "--router", router, "--camera",
                             str(video), "--calibration", str(calibration), "--camera-pace", "every_frame"],
                            tmp_path, "agent"))
        shares, statuses = asyncio.run(asyncio.wait_for(_listen(router, procs), WAIT_S + 30.0))
    finally:
        for proc in procs[::-1]:
            proc.terminate()
        for proc in procs[::-1]:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
    seen = [s for s in shares if s.bearings]
    assert seen, f"no share with bearings; statuses {[(s.state, s.reason) for s in statuses][-5:]}"
    for share in seen:
        got = {b.neighbour: np.asarray(b.bearing_world) for b in share.bearings}
        assert sorted(got) == [1, 2, 3]
        for j, bearing in got.items():  # identity attitude: world = body; the same frame, the same pipeline
            assert np.degrees(np.arccos(np.clip(bearing @ expected[j], -1.0, 1.0))) < 0.1, (j, bearing, expected[j])
    # and against the render's truth (camera axes -> body: forward z, left -x, up -y), the marker's centre
    for j, truth_camera in scene.truth_bearing_in_camera.items():
        truth_body = np.array([truth_camera[2], -truth_camera[0], -truth_camera[1]])
        assert np.degrees(np.arccos(np.clip(truth_body @ expected[j], -1.0, 1.0))) < 1.0, j
    assert any(s.perception_ms_per_frame > 0 for s in statuses)


async def _listen(router: str, procs) -> tuple[list[ShareMsg], list[StatusMsg]]:
    """Start the run (ops/start, again each second: the world and agent may come up late), collect agent 0's shares
    and statuses until a few shares with bearings came or WAIT_S passed."""
    keys = Keys(SWARM)
    shares: list[ShareMsg] = []
    statuses: list[StatusMsg] = []
    with Transport(SessionConfig(connect=(router,))) as t:
        share_in = t.subscribe(f"{keys.prefix}/agent/0/share", maxlen=256)
        status_in = t.subscribe(f"{keys.prefix}/agent/0/status", maxlen=256)
        start = t.publisher(keys.ops("start"))
        deadline = asyncio.get_running_loop().time() + WAIT_S
        while asyncio.get_running_loop().time() < deadline and all(p.poll() is None for p in procs):
            start.put(encode(OpsMsg(verb="start")))
            for item in await share_in.wait(1.0):
                shares.append(decode(item.payload, ShareMsg))
            statuses.extend(decode(item.payload, StatusMsg) for item in status_in.drain())
            if sum(1 for s in shares if s.bearings) >= 5:
                break
    return shares, statuses
