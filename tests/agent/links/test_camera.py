"""The camera link in-process: rendered frames through an MP4 and through a recording give the raw frames'
detections; a source that ends, stalls, returns garbage or goes away holds the robot with the reason and resumes."""

import threading
import time

import cv2
import numpy as np
import pytest

from agent.links.camera import CameraFeed, CameraSensing
from agent.links.camera_calibration import CameraCalibration
from agent.links.camera_source import FrameReader, McapFrameSource, VideoCaptureSource
from perception.vision_pipeline import VisionPipeline

pytestmark = pytest.mark.slow  # renders its scenes (~1.5 s) and plays them through files

FRAMES = 24
FPS = 30.0


@pytest.fixture(scope="module")
def scenes():
    """24 rendered 320x240 scenes of 3 markers 1-6 m away (deploy/bench/perception.py's generator)."""
    from deploy.bench.rendered_scenes import SceneParams, generate_scene_frames
    return list(generate_scene_frames(FRAMES, SceneParams(seed=3)))


def calibration_of(scene) -> CameraCalibration:
    k = scene.intrinsics
    return CameraCalibration(k.matrix, np.zeros(5), k.width_px, k.height_px)


def wait_for(predicate, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "condition not reached in time"
        time.sleep(0.002)  # poll interval of the bounded wait


def camera_link(reader: FrameReader, scene, *, stall_s: float = 0.5, publish=None) -> CameraSensing:
    feed = CameraFeed("front", reader, calibration_of(scene), stall_s=stall_s)
    return CameraSensing([feed], agent=0, colours=scene.colours, marker_radius_m=0.15, publish=publish)


def bearings_through_link(link: CameraSensing, frames: int) -> list[dict[int, np.ndarray]]:
    """Poll the link until it has made `frames` readings; each reading's body bearings by neighbour."""
    out = []
    for _ in range(frames):
        before = link.frames + link.pipeline_errors
        wait_for(lambda: (link.poll(), link.frames + link.pipeline_errors > before)[1])
        out.append({m.neighbour: np.asarray(m.bearing_body) for m in link.latest().measurements})
    return out


def bearings_raw(scenes) -> list[dict[int, np.ndarray]]:
    pipeline = VisionPipeline(scenes[0].colours, 0.15)
    out = []
    for k, scene in enumerate(scenes):
        reading = pipeline.step({"front": scene.image}, {"front": scene.intrinsics}, k / FPS)
        out.append({m.neighbour: np.asarray(m.bearing_body) for m in reading.measurements})
    return out


def compare(raw, played) -> tuple[float, float]:
    """(median bearing difference deg over markers seen in both, |detection rate difference|)."""
    differences = [np.degrees(np.arccos(np.clip(raw[k][j] @ played[k][j], -1.0, 1.0)))
                   for k in range(len(raw)) for j in raw[k] if j in played[k]]
    markers = 3 * len(raw)
    rate = abs(sum(map(len, raw)) - sum(map(len, played))) / markers
    return float(np.median(differences)), rate


def test_rendered_frames_through_an_mp4_give_the_raw_frames_detections(scenes, tmp_path):
    """Acceptance: an MP4 written with OpenCV played back through the camera link: bearing difference median <= 0.05
    deg, detection rate within 1 % of the raw frames'; and the file's end holds the robot with "camera ended".

    FFV1 (lossless) in the MP4: the wheel's only lossy MP4 codec, mp4v, subsamples colour 4:2:0, which moves marker
    edges by ~0.5 px (0.16 deg median, 12 % fewer detections at 320x240: README, `zenflock bench perception`)."""
    path = tmp_path / "scenes.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), FPS, (320, 240))
    assert writer.isOpened()
    for scene in scenes:
        writer.write(cv2.cvtColor(scene.image, cv2.COLOR_RGB2BGR))
    writer.release()
    reader = FrameReader(lambda: VideoCaptureSource(str(path)), size_px=(320, 240), pace="every_frame")
    link = camera_link(reader, scenes[0])
    try:
        played = bearings_through_link(link, FRAMES)
        median_deg, rate = compare(bearings_raw(scenes), played)
        assert median_deg <= 0.05 and rate <= 0.01, (median_deg, rate)
        wait_for(lambda: reader.finished)
        assert link.status_reason == "camera ended"
        assert link.stats().perception_errors == 0 and link.stats().frames_skipped == 0
    finally:
        link.close()


def test_recorded_camera_frames_are_valid_log_messages_and_replay_to_the_same_detections(scenes, tmp_path):
    """Recording: every frame JPEG in a CompressedFrameMsg, into the run's MCAP by deploy/run/recorder.py, valid against
    its channel's schema; `--camera log.mcap` replays them through the pipeline to the live detections."""
    from deploy.run.recorder import Recorder
    from tests.deploy.mcap_schemas import assert_log_validates

    published: list[bytes] = []
    source = ListSource([s.image for s in scenes])
    live = camera_link(FrameReader(lambda: source, size_px=(320, 240), pace="every_frame", record=True), scenes[0],
                       publish=published.append)  # the reader's thread compresses each frame
    try:
        seen = bearings_through_link(live, FRAMES)
    finally:
        source.gone = True
        live.close()
    assert len(published) == FRAMES
    recorder = Recorder(tmp_path / "log.mcap")
    for k, payload in enumerate(published):
        recorder.record("zf/cam/vehicle/0/camera_jpeg", payload, 100.0 + k / FPS)
    recorder.close()
    check = assert_log_validates(tmp_path, keep=("camera_jpeg",))
    assert check.messages["zf/cam/vehicle/0/camera_jpeg"] == FRAMES
    replay = camera_link(FrameReader(lambda: McapFrameSource(str(tmp_path / "log.mcap")), size_px=(320, 240),
                                     pace="every_frame"), scenes[0])
    try:
        replayed = bearings_through_link(replay, FRAMES)
        median_deg, rate = compare(seen, replayed)
        assert median_deg <= 0.05 and rate <= 0.01, (median_deg, rate)
        wait_for(lambda: replay.feeds[0].reader.finished)
        assert replay.status_reason == "camera ended"
    finally:
        replay.close()


class ListSource:
    """A live camera stand-in (what a real VideoCapture cannot do on demand): read() gives the listed frames while
    `flowing` is set, blocks while it is clear or the list is empty (a stall), and returns None (the device went
    away) once `gone` is set."""

    live = True

    def __init__(self, frames):
        self.frames = list(frames)
        self.flowing = threading.Event()
        self.flowing.set()
        self.gone = False
        self.closed = False

    def read(self):
        while not (self.closed or self.gone):
            if self.flowing.is_set() and self.frames:
                return self.frames.pop(0), time.monotonic(), None, None
            time.sleep(0.002)  # a stalled camera: read() blocks
        return None, time.monotonic(), None, None

    def close(self):
        self.closed = True


def test_a_stalling_camera_holds_the_robot_and_resumes_when_frames_come_back(scenes):
    source = ListSource([s.image for s in scenes[:4]])
    source.flowing.clear()
    link = camera_link(FrameReader(lambda: source, size_px=(320, 240)), scenes[0], stall_s=0.1)
    try:
        wait_for(lambda: link.status_reason == "camera stalled")  # no first frame within stall_s
        source.flowing.set()
        wait_for(lambda: (link.poll(), link.frames >= 1)[1])
        assert link.latest().measurements
        source.flowing.clear()
        wait_for(lambda: link.status_reason == "camera stalled")
        source.frames += [s.image for s in scenes[4:6]]
        source.flowing.set()
        wait_for(lambda: (link.poll(), link.status_reason == "")[1])
    finally:
        source.gone = True  # unblock read() so the reader's thread ends at once
        link.close()


def test_garbage_frames_are_counted_never_reach_perception_and_good_ones_resume(scenes):
    garbage = [np.zeros((240, 320), np.uint8), np.zeros((10, 10, 3), np.uint8), np.zeros((240, 320, 3), np.float32),
               b"garbage"]  # a grey frame, a wrong size, floats, not an image at all
    source = ListSource(garbage)
    link = camera_link(FrameReader(lambda: source, size_px=(320, 240)), scenes[0], stall_s=0.1)
    try:
        wait_for(lambda: link.feeds[0].reader.garbage == 4)
        link.poll()
        assert link.latest() is None and link.stats().perception_errors == 4
        wait_for(lambda: link.status_reason == "camera stalled (frames bytes, calibration 320x240x3 uint8)")
        source.frames.append(np.zeros((480, 640, 3), np.uint8))  # a camera at another size than calibrated
        wait_for(lambda: link.status_reason == "camera stalled (frames 640x480x3 uint8, calibration 320x240x3 uint8)")
        source.frames.append(scenes[0].image)
        wait_for(lambda: (link.poll(), link.frames == 1)[1])
        assert link.latest().measurements and link.stats().perception_errors == 5
        wait_for(lambda: link.status_reason == "camera stalled")  # the source blocks again: no garbage since
    finally:
        source.gone = True
        link.close()


def test_a_live_camera_that_goes_away_is_ended_until_it_is_opened_again(scenes):
    opened: list[ListSource] = []
    unplugged = threading.Event()

    def open_source():
        if unplugged.is_set():
            raise OSError("no such device")  # opening fails too while it is unplugged
        opened.append(ListSource([s.image for s in scenes[:2]]))
        return opened[-1]

    reader = FrameReader(open_source, size_px=(320, 240), reopen_s=0.02)
    link = camera_link(reader, scenes[0], stall_s=0.1)
    try:
        wait_for(lambda: reader.frames == 2)
        unplugged.set()
        opened[0].gone = True  # read() returns None: the device went away
        wait_for(lambda: link.status_reason == "camera ended")
        assert not reader.finished and len(opened) == 1 and "no such device" in reader.last_error
        unplugged.clear()  # plugged in again: the next open works
        wait_for(lambda: reader.frames == 4 and len(opened) == 2)
        wait_for(lambda: (link.poll(), link.status_reason == "" and link.frames >= 1)[1])
    finally:
        unplugged.set()
        for source in opened:
            source.gone = True
        link.close()


def test_frames_arriving_faster_than_the_loop_polls_keep_the_newest_and_count_the_dropped(scenes):
    source = ListSource([s.image for s in scenes[:5]])
    reader = FrameReader(lambda: source, size_px=(320, 240))
    link = camera_link(reader, scenes[4])
    try:
        wait_for(lambda: reader.frames == 5)
        link.poll()  # one poll after five frames: one reading, of the last frame
        assert link.frames == 1 and link.stats().frames_skipped == 4
        assert reader.take() is None
    finally:
        source.gone = True
        link.close()


def test_an_agent_on_the_camera_link_sees_a_video_file_then_holds_with_camera_ended(scenes, tmp_path, loopback_router):
    """The wiring, in this process: run_agents opens the `camera` sensing link of a config with a video file; its
    frames reach perception (status perception_ms_per_frame) and, once the file has ended, the agent's status says
    it holds because "camera ended" while the vehicle keeps reporting."""
    import asyncio

    from agent.config import CameraLinkSpec
    from agent.links.camera_calibration import save_calibration
    from agent.process import run_agents
    from tests.agent.conftest import agent_config
    from transport.messages import StatusMsg, VehicleStateMsg, decode, encode
    from transport.session import SessionConfig, Transport

    video, calibration = tmp_path / "front.mp4", tmp_path / "front.yaml"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), FPS, (320, 240))
    for scene in scenes[:12]:
        writer.write(cv2.cvtColor(scene.image, cv2.COLOR_RGB2BGR))
    writer.release()
    save_calibration(calibration, calibration_of(scenes[0]))
    colours = tuple((0.0, 0.0, 0.0) if j == 0 else scenes[0].colours[j] for j in range(4))
    config = agent_config(0, 4, swarm="camlink", sensing="vision", sensing_link="camera", marker_colours=colours,
                          marker_radius_m=0.15, rate_hz=20.0,
                          cameras=(CameraLinkSpec(source=str(video), calibration=str(calibration), name="front"),))
    session = SessionConfig(connect=(loopback_router,))
    statuses: list[StatusMsg] = []

    async def main():
        world = Transport(session, asyncio.get_running_loop())
        status_in = world.subscribe("zf/camlink/agent/0/status", maxlen=1000)
        stop = asyncio.Event()
        agents = asyncio.create_task(run_agents([config], session, stop))
        try:
            deadline = asyncio.get_running_loop().time() + 20.0
            step = 0
            while asyncio.get_running_loop().time() < deadline:
                step += 1
                world.put("zf/camlink/vehicle/0/state", encode(VehicleStateMsg(
                    agent=0, step=step, time_s=0.02 * step, position_m=(0.0, 0.0, 1.0), velocity_world_mps=(0, 0, 0),
                    quaternion_wxyz=(1.0, 0.0, 0.0, 0.0), angular_velocity_body_rps=(0, 0, 0),
                    specific_force_body_mps2=(0, 0, 9.81))))
                statuses.extend(decode(item.payload, StatusMsg) for item in status_in.drain())
                if any(s.reason == "camera ended" and s.perception_ms_per_frame > 0 for s in statuses):
                    break
                await asyncio.sleep(0.02)  # the vehicle's state rate
        finally:
            stop.set()
            await asyncio.wait_for(agents, 10.0)
            world.close()

    asyncio.run(main())
    ended = [s for s in statuses if s.reason == "camera ended"]
    assert ended and ended[-1].state == "holding" and ended[-1].perception_ms_per_frame > 0, \
        [(s.state, s.reason) for s in statuses]


class TiltedVehicle:
    """The Vehicle side the camera link reads: latest_state() with a settable attitude."""

    def __init__(self, rotation):
        from agent.links.readings import VehicleReading
        self.state = VehicleReading(-1, 0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), rotation, True, False, False)

    def latest_state(self):
        return self.state


def roll(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def test_the_attitude_nearest_the_capture_levels_the_frame(scenes):
    """AttitudeHistory gives the attitude that arrived nearest a capture time; the link hands it to the pipeline,
    so lever-arm removal (marker offset 0.2 m up) uses the attitude of the moment the frame was taken."""
    from agent.links.camera import AttitudeHistory

    vehicle = TiltedVehicle(roll(0.0))
    history = AttitudeHistory(vehicle)
    for t, deg in ((10.0, 0.0), (10.1, 10.0), (10.2, 20.0)):
        vehicle.state = TiltedVehicle(roll(deg)).state
        history.poll(t)
    assert np.allclose(history.at(10.12), roll(10.0)) and np.allclose(history.at(99.0), roll(20.0))
    vehicle.state = TiltedVehicle(roll(25.0)).state
    source = ListSource([scenes[0].image])
    feed = CameraFeed("front", FrameReader(lambda: source, size_px=(320, 240)), calibration_of(scenes[0]))
    link = CameraSensing([feed], agent=0, colours=scenes[0].colours, marker_radius_m=0.15,
                         marker_offset_body_m=(0.0, 0.0, 0.2), attitude=AttitudeHistory(vehicle))
    try:
        wait_for(lambda: (link.poll(), link.frames == 1)[1])
        got = {m.neighbour: np.asarray(m.bearing_body) for m in link.latest().measurements}
    finally:
        source.gone = True
        link.close()
    expected = {}
    for rotation in (roll(25.0), None):
        pipeline = VisionPipeline(scenes[0].colours, 0.15, marker_offset_body_m=(0.0, 0.0, 0.2))
        reading = pipeline.step({"front": scenes[0].image}, {"front": scenes[0].intrinsics}, 0.0, rotation)
        expected[rotation is None] = {m.neighbour: np.asarray(m.bearing_body) for m in reading.measurements}
    assert got and all(np.allclose(got[j], expected[False][j]) for j in got)
    assert not all(np.allclose(got[j], expected[True][j], atol=1e-3) for j in got)  # levelling changed them


def test_two_cameras_step_together_and_one_that_stalls_is_named(scenes):
    sources = [ListSource([s.image for s in scenes[:3]]), ListSource([s.image for s in scenes[3:6]])]
    # the right camera is allowed 30 s between frames, the left 0.1 s: only the left one stalls in this test
    feeds = [CameraFeed(name, FrameReader(lambda source=source: source, size_px=(320, 240)), calibration_of(scenes[0]),
                        stall_s=stall_s) for name, source, stall_s in zip(("right", "left"), sources, (30.0, 0.1))]
    link = CameraSensing(feeds, agent=0, colours=scenes[0].colours, marker_radius_m=0.15)
    try:
        wait_for(lambda: all(f.reader.frames == 3 for f in feeds))
        link.poll()
        assert link.frames == 1  # one step over both cameras' newest frames
        sources[1].frames.append(scenes[6].image)
        wait_for(lambda: feeds[1].reader.frames == 4)
        link.poll()
        assert link.frames == 1  # the right camera has nothing new: no step yet
        assert feeds[0].down_reason(time.monotonic()) == ""
        wait_for(lambda: link.status_reason == "camera stalled: left")
    finally:
        for source in sources:
            source.gone = True
        link.close()


def test_a_replay_takes_this_robots_frames_of_the_named_camera(tmp_path):
    """`--camera log.mcap` as agent 1: the frames agent 1 recorded, of the camera asked for (several cameras), in
    order, not agent 0's."""
    from agent.links.camera_source import encode_jpeg, open_frame_source
    from deploy.run.recorder import Recorder
    from transport.messages import CompressedFrameMsg, encode

    recorder = Recorder(tmp_path / "log.mcap")
    for k in range(6):
        agent, camera = k % 2, ("left", "right")[k // 2 % 2]
        image = np.full((24, 32, 3), 40 * k, np.uint8)
        recorder.record(f"zf/r/vehicle/{agent}/camera_jpeg", encode(CompressedFrameMsg(
            agent=agent, camera=camera, index=k, time_s=0.1 * k, data=encode_jpeg(image))), 10.0 + 0.1 * k)
    recorder.close()
    for camera, expected in ((None, [1, 3, 5]), ("right", [3])):
        source = open_frame_source(str(tmp_path / "log.mcap"), 1, camera)
        levels = []
        while (frame := source.read())[0] is not None:
            levels.append(round(float(frame[0].mean()) / 40))
            assert frame[2] == pytest.approx(0.1 * levels[-1]) and frame[3] == (1.0, 0.0, 0.0, 0.0)
        source.close()
        assert levels == expected, camera
