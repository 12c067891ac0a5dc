"""The camera link: a robot's Sensing from its own cameras (sensing link `camera`). Frames from FrameReaders
(camera_source.py), undistorted with their calibration, through the same perception pipeline as the world's frames
(perception/vision_pipeline.py), levelled with the vehicle's attitude at capture time."""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from agent.links.camera_calibration import CameraCalibration, load_calibration
from agent.links.camera_source import ROS_SCHEME, CapturedFrame, FrameReader, encode_jpeg, open_frame_source
from agent.links.readings import SenseReading, SensingStats, Vehicle
from agent.links.receive_checks import quaternion_wxyz, rotation_from_wxyz
from agent.links.vision import finite_measurements
from control.camera_model import CameraMount
from perception.undistortion import FrameUndistorter
from perception.vision_pipeline import VisionPipeline
from transport.messages import CompressedFrameMsg, encode

ATTITUDES_KEPT = 64  # vehicle attitudes kept to level a frame with the one of its capture (~1 s of 50 Hz ATTITUDE)


class AttitudeHistory:
    """The vehicle's attitudes as the link saw them arrive (time.monotonic() s): `at(t)` is the one nearest t."""

    def __init__(self, vehicle: Vehicle, kept: int = ATTITUDES_KEPT) -> None:
        self._vehicle = vehicle
        self._samples: deque[tuple[float, np.ndarray]] = deque(maxlen=kept)
        self._last = None

    def poll(self, now_monotonic_s: float) -> None:
        state = self._vehicle.latest_state()
        if state is not None and state is not self._last:
            self._last = state
            self._samples.append((now_monotonic_s, np.asarray(state.rotation_world_body, dtype=float)))

    def at(self, monotonic_s: float) -> np.ndarray | None:
        if not self._samples:
            return None
        return min(self._samples, key=lambda sample: abs(sample[0] - monotonic_s))[1]


@dataclass
class CameraFeed:
    """One camera of the link: its reader, calibration (and the undistortion it implies) and mount."""

    name: str
    reader: FrameReader
    calibration: CameraCalibration
    mount: CameraMount = field(default_factory=CameraMount)
    stall_s: float = 0.5
    undistorter: FrameUndistorter = field(init=False)
    pending: CapturedFrame | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        c = self.calibration
        self.undistorter = FrameUndistorter(c.camera_matrix, c.distortion, c.width_px, c.height_px)

    def down_reason(self, now_monotonic_s: float) -> str:
        """"camera ended" / "camera stalled" when this camera gives no frames, else "". A camera that gives only
        garbage says what came and what the calibration expects."""
        r = self.reader
        last = r.last_frame_monotonic_s
        quiet = now_monotonic_s - (r.started_monotonic_s if last is None else last) > self.stall_s
        if r.finished or (r.ended and quiet):
            return "camera ended"
        if not quiet:
            return ""
        if r.last_garbage:
            c = self.calibration
            return f"camera stalled (frames {r.last_garbage}, calibration {c.width_px}x{c.height_px}x3 uint8)"
        return "camera stalled"


class CameraSensing:
    """Neighbour measurements of robot `agent` from its own cameras. Each reading is one pipeline step over the
    newest frame of every camera; it waits until every camera has a new one. `status_reason` says why the robot
    must hold ("camera stalled" / "camera ended", with the camera's name when there are several, and what a camera
    that gives only garbage gives).

    Counters: frames_skipped = frames the readers dropped for a newer one + frames replaced before a step;
    perception_errors = garbage frames + frames the pipeline failed on.
    """

    def __init__(self, feeds: list[CameraFeed], *, agent: int, colours: dict[int, tuple[float, float, float]],
                 marker_radius_m: float, marker_offset_body_m=(0.0, 0.0, 0.0), attitude: AttitudeHistory | None = None,
                 publish: Callable[[bytes], None] | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        if not feeds:
            raise ValueError("the camera link needs at least one camera")
        self.index = agent
        self.feeds = feeds
        self._attitude = attitude
        self._publish = publish
        self._clock = clock
        self._epoch_s = clock()
        self._marker_radius_m = marker_radius_m
        self._pipeline = VisionPipeline(colours, marker_radius_m, marker_offset_body_m=tuple(marker_offset_body_m),
                                        mounts={f.name: f.mount for f in feeds})
        self._intrinsics = {f.name: f.undistorter.intrinsics for f in feeds}
        self.focal_px = float(feeds[0].calibration.camera_matrix[0, 0])
        self._latest: SenseReading | None = None
        self.tracked: frozenset[int] = frozenset()
        self.frames = 0
        self.replaced = 0
        self.pipeline_errors = 0
        self.frames_published = 0
        self.last_error = ""
        self.perception_s = 0.0

    @property
    def status_reason(self) -> str:
        now = self._clock()
        for feed in self.feeds:
            reason = feed.down_reason(now)
            if reason:
                return reason if len(self.feeds) == 1 else f"{reason}: {feed.name}"[:200]
        return ""

    def poll(self) -> None:
        if self._attitude is not None:
            self._attitude.poll(self._clock())
        for feed in self.feeds:
            frame = feed.reader.take()
            if frame is None:
                continue
            if feed.pending is not None:
                self.replaced += 1
            feed.pending = frame
            if self._publish is not None:
                self._record(feed.name, frame)
        if all(feed.pending is not None for feed in self.feeds):
            self._process()

    def _rotation_at(self, frame: CapturedFrame) -> np.ndarray | None:
        if frame.quaternion_wxyz is not None:  # a replay: the attitude recorded with the frame
            return rotation_from_wxyz(frame.quaternion_wxyz, "CompressedFrameMsg.quaternion_wxyz")
        return None if self._attitude is None else self._attitude.at(frame.captured_monotonic_s)

    def _process(self) -> None:
        started = time.perf_counter()
        frames = {f.name: f.pending for f in self.feeds}
        for feed in self.feeds:
            feed.pending = None
        newest = max(frames.values(), key=lambda f: f.captured_monotonic_s)
        try:
            undistorted = {f.name: f.undistorter.apply(frames[f.name].rgb) for f in self.feeds}
            reading = self._pipeline.step(undistorted, self._intrinsics, newest.captured_monotonic_s,
                                          self._rotation_at(newest))
        except Exception as exc:  # noqa: BLE001 - one bad frame must not stop a robot
            self.pipeline_errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            return
        measurements = finite_measurements(reading, self._marker_radius_m, self.focal_px)
        self.tracked = frozenset(x.neighbour for x in measurements)
        # hardware readings carry no sim step (-1): the agent pairs them with its newest state
        self._latest = SenseReading(-1, newest.captured_monotonic_s, tuple(measurements),
                                    newest.captured_monotonic_s, self.focal_px)
        self.frames += 1
        self.perception_s += time.perf_counter() - started

    def _record(self, name: str, frame: CapturedFrame) -> None:
        """The frame as its reader compressed it, with the attitude at capture (a reader that does not record
        leaves `jpeg` None: it is compressed here, on the loop)."""
        rotation = self._rotation_at(frame)
        quaternion = (1.0, 0.0, 0.0, 0.0) if rotation is None else quaternion_wxyz(rotation)
        jpeg = frame.jpeg if frame.jpeg is not None else encode_jpeg(frame.rgb)
        if jpeg is None:
            return
        self._publish(encode(CompressedFrameMsg(agent=self.index, camera=name, index=frame.index,
                                                time_s=frame.captured_monotonic_s - self._epoch_s,
                                                quaternion_wxyz=quaternion, data=jpeg)))
        self.frames_published += 1

    def latest(self) -> SenseReading | None:
        return self._latest

    def stats(self) -> SensingStats:
        dropped = sum(f.reader.dropped for f in self.feeds) + self.replaced
        garbage = sum(f.reader.garbage for f in self.feeds)
        return SensingStats(perception_ms_per_frame=1e3 * self.perception_s / self.frames if self.frames else 0.0,
                            frames_skipped=dropped, perception_errors=garbage + self.pipeline_errors)

    def close(self) -> None:
        for feed in self.feeds:
            feed.reader.close()


CAMERA_INFO_WAIT_S = 30.0  # a ROS camera without a calibration file: its first CameraInfo must come this soon


def _calibration(spec, cfg) -> CameraCalibration:
    """The camera's calibration file, or for a ROS camera without one its camera_info (agent/links/ros_camera.py)."""
    if spec.calibration or not spec.source.startswith(ROS_SCHEME):
        return load_calibration(spec.calibration)
    from agent.links.ros_camera import calibration_from_camera_info
    return calibration_from_camera_info(spec.source, CAMERA_INFO_WAIT_S, f"zenflock_agent_{cfg.agent_id}",
                                        cfg.ros_master_uri)


def open_camera_sensing(ctx) -> CameraSensing:
    """The camera link of the agent of `ctx` (LinkContext): one FrameReader per AgentConfig.cameras entry."""
    cfg = ctx.config
    if not cfg.cameras:
        raise ValueError("sensing link camera needs AgentConfig.cameras (zenflock agent --camera SOURCE)")
    feeds = []
    for spec in cfg.cameras:
        calibration = _calibration(spec, cfg)
        # a recording's frames are this robot's; of the camera of the same name when the robot has several
        camera = spec.name if len(cfg.cameras) > 1 else None
        reader = FrameReader(lambda source=spec.source, camera=camera: open_frame_source(source, cfg.agent_id, camera,
                                                                                           cfg.ros_master_uri),
                             name=spec.name, size_px=(calibration.width_px, calibration.height_px), pace=spec.pace,
                             record=spec.record)
        mount = CameraMount(spec.mount_position_body_m, np.asarray(spec.mount_rotation_body_camera).reshape(3, 3))
        feeds.append(CameraFeed(spec.name, reader, calibration, mount, spec.stall_s))
    publish = None
    if any(spec.record for spec in cfg.cameras):
        publisher = ctx.transport.publisher(ctx.keys.vehicle_camera_jpeg(cfg.agent_id))
        publish = publisher.put
    colours = {j: tuple(c) for j, c in enumerate(cfg.marker_colours) if j != cfg.agent_id}
    attitude = AttitudeHistory(ctx.vehicle) if ctx.vehicle is not None else None
    return CameraSensing(feeds, agent=cfg.agent_id, colours=colours, marker_radius_m=cfg.marker_radius_m,
                         marker_offset_body_m=cfg.marker_offset_body_m, attitude=attitude, publish=publish)
