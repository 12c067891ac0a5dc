"""The vision link: rendered camera frames -> body-frame measurements; hostile camera payloads counted, never fatal."""

import asyncio
import math
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from agent.links import open_sensing
from deploy.run.processes import free_tcp_port
from sim.cameras import CameraRig
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec
from sim.world_config import marker_colour
from transport.messages import SCHEMA_VERSION, CameraImage, CameraMsg, Counters, encode
from transport.router import router_config
from transport.session import SessionConfig, Transport, open_raw_session

from tests.agent.conftest import link_context

COUNT = 4
RADIUS_M = 0.15


@pytest.fixture(scope="module")
def scene():
    """Observer 1 at the origin looking along +x; neighbours 0, 2, 3 in front of it at 2-5 m."""
    positions = [(3.0, 1.0, 0.0), (0.0, 0.0, 0.0), (4.0, -1.5, 0.0), (2.0, -0.3, 0.0)]
    spec = WorldSpec(tuple(VehicleSpec(i, "point", p, marker_colour(i, COUNT), RADIUS_M)
                           for i, p in enumerate(positions)), camera_fov_deg=75.0)
    world = PhysicsWorld(spec)
    with CameraRig(world) as rig:
        frame = rig.render(1)
        mount = rig.camera_mount(1)
    k = frame.intrinsics
    image = CameraImage(name="front", width_px=k.width_px, height_px=k.height_px,
                        intrinsics_px=(k.fx_px, k.fy_px, k.cx_px, k.cy_px),
                        mount_position_body_m=tuple(float(v) for v in mount.position_body_m),
                        mount_rotation_body_camera=tuple(float(v) for v in np.asarray(mount.rotation_body_camera).ravel()),
                        rgb=frame.image.tobytes())
    msg = CameraMsg(agent=1, step=4, time_s=0.2, quaternion_wxyz=(1.0, 0.0, 0.0, 0.0),
                    marker_offset_body_m=tuple(float(v) for v in world.marker_offsets_body_m[0]), images=[image])
    truth = world.positions_m()
    world.close()
    return msg, truth


@pytest.fixture
def sensing():
    """Agent 1's vision link on a real router, and `feed(payload)`: the world's session puts one camera payload on
    vehicle/1/camera and the link polls until it has handled it; `detections`: what the world's session hears on
    vehicle/1/detections."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_raw_session(router_config([endpoint]))
    loop = asyncio.new_event_loop()
    transport = Transport(SessionConfig(connect=(endpoint,)), loop)
    world = Transport(SessionConfig(connect=(endpoint,)), loop)
    counters = Counters()
    colours = tuple(marker_colour(j, COUNT)[:3] for j in range(COUNT))
    ctx = link_context(transport, 1, COUNT, counters=counters, swarm="vision", sensing="vision",
                       marker_colours=colours, marker_radius_m=RADIUS_M)
    vision = open_sensing("vision", ctx)
    detections = world.subscribe("zf/vision/vehicle/1/detections")
    probe = transport.subscribe("zf/vision/probe")  # declared after the camera's: routed once this one is
    camera = world.publisher("zf/vision/vehicle/1/camera", reliable_block=True)  # a frame is never dropped on the way

    def handled() -> int:
        return (counters.decode_errors + counters.rejected + vision.frames + vision.perception_errors
                + vision.frames_skipped)

    def feed(payload: bytes) -> None:
        before, deadline = handled(), time.monotonic() + 10.0
        camera.put(payload)
        while handled() == before:
            assert time.monotonic() < deadline, "the camera payload never reached the link"
            vision.poll()
            time.sleep(0.001)  # poll interval of the bounded wait above

    deadline = time.monotonic() + 10.0
    while not len(probe):
        assert time.monotonic() < deadline, "the vision link's subscription never reached the router"
        world.put("zf/vision/probe", b"p")
        time.sleep(0.05)  # the probe's pace
    yield vision, counters, feed, detections
    world.close()
    transport.close()
    loop.close()
    router.close()


def test_a_rendered_frame_gives_body_bearings_ranges_and_areas(scene, sensing):
    msg, truth = scene
    vision, counters, _feed, _ = sensing
    _feed(encode(msg))
    reading = vision.latest()
    assert reading is not None and reading.step == 4 and counters.decode_errors + counters.rejected == 0
    assert {m.neighbour for m in reading.measurements} == {0, 2, 3} == vision.tracked
    for m in reading.measurements:
        delta = truth[m.neighbour] - truth[1]
        expected = delta / np.linalg.norm(delta)
        error_deg = math.degrees(math.acos(min(1.0, float(np.dot(m.bearing_body, expected)))))
        assert error_deg < 0.5, (m.neighbour, error_deg)
        assert abs(m.range_m - np.linalg.norm(delta)) < 0.05 * np.linalg.norm(delta)
        # the area is IBVR eq. 4 at the measured range: pi r^2 f^2 / d^2
        assert m.apparent_area_px2 == pytest.approx(math.pi * RADIUS_M ** 2 * reading.focal_px ** 2 / m.range_m ** 2)
    assert vision.stats().perception_ms_per_frame > 0


def test_hostile_camera_payloads_are_counted_and_never_reach_state(scene, sensing):
    msg, _ = scene
    vision, counters, _feed, _ = sensing
    rng = np.random.default_rng(5)
    image = msg.images[0]

    def variant(k: int) -> bytes:
        choice = k % 8
        if choice == 0:
            return rng.bytes(int(rng.integers(0, 400)))
        bad = CameraMsg(**{f: getattr(msg, f) for f in msg.__struct_fields__})
        img = CameraImage(**{f: getattr(image, f) for f in image.__struct_fields__})
        if choice == 1:
            img.rgb = image.rgb[:-3]  # one pixel short
        elif choice == 2:
            img.intrinsics_px = (0.0, 0.0, 1.0, 1.0)
        elif choice == 3:
            img.mount_rotation_body_camera = (2.0,) + image.mount_rotation_body_camera[1:]
        elif choice == 4:
            bad.agent = 3  # somebody else's frame on my key
        elif choice == 5:
            bad.quaternion_wxyz = (0.0, 0.0, 0.0, 0.0)
        elif choice == 6:
            bad.images = []
        else:
            bad.v = SCHEMA_VERSION + 1
        bad.images = [img] if choice != 6 else []
        return encode(bad)

    before = vision.latest()
    for k in range(400):
        _feed(variant(k))
    assert counters.decode_errors + counters.rejected == 400
    assert vision.latest() is before and vision.frames == 0
    # NaN or inf never decodes: the bounds are in the schema
    nan = CameraMsg(**{f: getattr(msg, f) for f in msg.__struct_fields__})
    nan.time_s = math.nan
    _feed(encode(nan))
    assert counters.rejected + counters.decode_errors == 401 and vision.latest() is None


def test_a_frame_perception_fails_on_is_counted_and_the_next_one_works(scene, sensing):
    msg, _ = scene
    vision, _, _feed, _ = sensing
    _feed(encode(msg))  # builds the pipeline
    real = vision._pipeline.step

    def broken(*args, **kwargs):
        raise ZeroDivisionError("float division by zero")

    vision._pipeline.step = broken
    _feed(encode(msg))
    assert vision.perception_errors == 1 and "ZeroDivisionError" in vision.last_error
    vision._pipeline.step = real
    _feed(encode(msg))
    assert vision.frames == 2 and vision.perception_errors == 1



def test_each_processed_frame_publishes_the_markers_it_used_at_that_frames_step(scene, sensing):
    from transport.messages import DetectionsMsg, decode
    msg, truth = scene
    vision, _, _feed, detections = sensing
    deadline = time.monotonic() + 10.0
    while not len(detections):  # the first frames may leave before the world's subscription is routed
        assert time.monotonic() < deadline, "no DetectionsMsg reached the world's session"
        _feed(encode(msg))
        time.sleep(0.01)  # poll interval of the bounded wait above
    heard = decode(detections.drain()[-1].payload, DetectionsMsg)
    reading = vision.latest()
    assert (heard.agent, heard.step, heard.time_s) == (1, msg.step, msg.time_s)
    assert sorted(row.neighbour for row in heard.detections) == [0, 2, 3]
    ranges = {m.neighbour: m.range_m for m in reading.measurements}
    image = msg.images[0]
    k = image.intrinsics_px
    for row in heard.detections:
        assert row.camera == "front" and row.range_m == pytest.approx(ranges[row.neighbour])  # the range it used
        # the ellipse sits where the neighbour projects: camera frame = body (+x ahead) turned to x right, y down
        rotation = np.asarray(image.mount_rotation_body_camera).reshape(3, 3)
        in_camera = rotation.T @ (truth[row.neighbour] - truth[1] - np.asarray(image.mount_position_body_m))
        u, v = k[0] * in_camera[0] / in_camera[2] + k[2], k[1] * in_camera[1] / in_camera[2] + k[3]
        assert math.hypot(row.centre_px[0] - u, row.centre_px[1] - v) < 0.6 * max(row.axes_px) + 3.0
        assert min(row.axes_px) > 2.0


def _queued(vision, msg, steps) -> None:
    """Frames of `steps` queued in the link's inbox as its Zenoh ring hands them on, before one poll."""
    from transport.bridge import Received
    for step in steps:
        frame = CameraMsg(**{f: getattr(msg, f) for f in msg.__struct_fields__})
        frame.step, frame.time_s = step, 0.04 * step
        vision._inbox.push(Received("zf/vision/vehicle/1/camera", encode(frame), time.monotonic()))


def _perceived_steps(vision, monkeypatch) -> list[int]:
    """The steps of the frames the link perceives from now on (its _process, spied on)."""
    steps, process = [], vision._process
    monkeypatch.setattr(vision, "_process", lambda received_s, m: (steps.append(m.step), process(received_s, m)))
    return steps


def _every_queued_frame_perceived(vision, msg, monkeypatch) -> bool:
    """A tick that finds two frames queued (a 25 Hz agent draining a 25 Hz camera, a frame late) perceives both,
    oldest first; the newest is the reading."""
    perceived = _perceived_steps(vision, monkeypatch)
    _queued(vision, msg, [10, 11])
    vision.poll()
    return (perceived == [10, 11] and vision.frames == 2 and vision.stats().frames_skipped == 0
            and vision.latest().step == 11 and {m.neighbour for m in vision.latest().measurements} == {0, 2, 3})


def test_a_poll_perceives_every_frame_queued_since_the_last_one(scene, sensing, monkeypatch):
    msg, _ = scene
    vision, _, _, _ = sensing
    assert _every_queued_frame_perceived(vision, msg, monkeypatch)


def test_control_a_link_that_perceives_only_the_newest_queued_frame_fails_the_check(scene, sensing, monkeypatch):
    """The broken variant (the link before issue 35): of the frames queued at a poll only the newest is perceived."""
    from transport.bridge import Inbox
    msg, _ = scene
    vision, _, _, _ = sensing
    drain = Inbox.drain
    monkeypatch.setattr(Inbox, "drain", lambda self: drain(self)[-1:])
    assert not _every_queued_frame_perceived(vision, msg, monkeypatch)


def test_frames_beyond_the_inbox_are_skipped_and_counted_the_newest_perceived(scene, sensing, monkeypatch):
    from agent.links.vision import CAMERA_INBOX
    msg, _ = scene
    vision, _, _, _ = sensing
    perceived = _perceived_steps(vision, monkeypatch)
    _queued(vision, msg, range(20, 20 + CAMERA_INBOX + 2))  # an agent starved for CAMERA_INBOX + 2 frames
    vision.poll()
    assert perceived == list(range(22, 22 + CAMERA_INBOX)) and vision.frames == CAMERA_INBOX
    assert vision.stats().frames_skipped == 2  # every frame put is perceived or counted
