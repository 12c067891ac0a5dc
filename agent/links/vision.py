"""The vision link: a robot's Sensing from its onboard cameras, `vehicle/<i>/camera` frames -> perception -> body-frame
measurements."""

from __future__ import annotations

import math
import time

import numpy as np

from agent.links.readings import Measurement, SenseReading, SensingStats
from agent.links.receive_checks import check_rotation, check_unit_quaternion, rotation_from_wxyz
from control.camera_model import CameraMount, Intrinsics
from perception.vision_pipeline import VisionPipeline
from transport.messages import CameraMsg, DetectionsMsg, MarkerSeen, RejectedMessage, decode_counted, encode


def detections_used(reading, used: frozenset[int], agent: int, step: int) -> DetectionsMsg:
    """The markers of a perception reading that became measurements (`used`), as the frame's DetectionsMsg."""
    rows = [MarkerSeen(neighbour=m.neighbour, camera=m.camera, centre_px=tuple(map(float, d.ellipse_centre_px)),
                       axes_px=tuple(map(float, d.ellipse_axes_px)), angle_deg=float(d.ellipse_angle_deg),
                       range_m=float(m.range_m))
            for m in reading.measurements if m.neighbour in used for d in (m.detection,)]
    return DetectionsMsg(agent=agent, step=step, time_s=reading.time_s, detections=rows)


def finite_measurements(reading, marker_radius_m: float, focal_px: float) -> list[Measurement]:
    """A perception reading's neighbours as Measurements, each with the on-axis image area its smoothed range implies
    (IBVR eq. 4 inverted: foreshortening-free); a bearing or range that is not finite and positive is left out
    (perception never puts NaN into state)."""
    measurements = []
    for m in reading.measurements:
        bearing = np.asarray(m.bearing_body, dtype=float)
        if not (np.all(np.isfinite(bearing)) and math.isfinite(m.range_m) and m.range_m > 0):
            continue
        area_px2 = math.pi * marker_radius_m ** 2 * focal_px ** 2 / m.range_m ** 2
        measurements.append(Measurement(m.neighbour, bearing, float(m.range_m), area_px2))
    return measurements


# frames one poll may find queued, all perceived: a tick a frame or two behind the camera catches up; older ones are
# dropped (frames_skipped)
CAMERA_INBOX = 3


class VisionSensing:
    """Neighbour measurements of agent i from its own camera frames (IBVR pipeline: detect, track, smooth range).

    Every frame queued since the last poll is perceived, oldest first (tracker, range filter and DetectionsMsg see
    each): on the wall clock a 25 Hz agent drains a 25 Hz camera, and the two clocks' jitter puts two frames in one
    tick now and then. `frames_skipped` counts the frames lost before perception (the inbox of CAMERA_INBOX frames
    overflowed: the agent could not keep up). `latest()` carries the neighbours matched in the newest frame;
    `tracked` is that set (the halt rule's input).
    """

    status_reason = ""  # frames come from the world: its own failsafes cover a missing one

    def __init__(self, ctx) -> None:
        cfg = ctx.config
        self.index = cfg.agent_id
        self._counters = ctx.counters
        self._count = cfg.count
        self._colours = {j: tuple(c) for j, c in enumerate(cfg.marker_colours) if j != self.index}
        self._marker_radius_m = cfg.marker_radius_m
        self._inbox = ctx.listen(ctx.keys.vehicle_camera(self.index), CAMERA_INBOX)
        self._detections_out = ctx.transport.publisher(ctx.keys.vehicle_detections(self.index))
        self._pipeline: VisionPipeline | None = None
        self._calibration: tuple | None = None
        self._intrinsics: dict[str, Intrinsics] = {}
        self._target_radius_m = cfg.target_marker_radius_m  # [target]: its sphere is looked for in every frame
        self._target_finder = None
        self._vehicle = ctx.vehicle  # over MAVLink: the autopilot's attitude of each exposure's instant
        self._latest: SenseReading | None = None
        self.tracked: frozenset[int] = frozenset()
        self.frames = 0
        self.perception_errors = 0
        self.last_error = ""
        self.perception_s = 0.0
        self.focal_px = math.nan

    @property
    def frames_skipped(self) -> int:
        """Frames lost before perception: evicted from the full inbox (a full Zenoh ring counts one: a lower bound)."""
        return self._inbox.dropped_overflow

    def poll(self) -> None:
        for item in self._inbox.drain():  # every payload is checked and counted, and every good frame perceived
            msg = decode_counted(item.payload, CameraMsg, self._counters, agent_count=self._count, check=self._check)
            if msg is not None:
                self._process(item.received_monotonic_s, msg)

    def _check(self, msg: CameraMsg) -> None:
        if msg.agent != self.index:
            raise RejectedMessage(f"CameraMsg.agent: {msg.agent} on vehicle {self.index}'s key")
        if not msg.images:
            raise RejectedMessage("CameraMsg.images: empty")
        check_unit_quaternion(msg.quaternion_wxyz, "CameraMsg.quaternion_wxyz")
        for k, image in enumerate(msg.images):
            if len(image.rgb) != image.width_px * image.height_px * 3:
                raise RejectedMessage(f"CameraMsg.images[{k}].rgb: {len(image.rgb)} bytes for "
                                      f"{image.width_px}x{image.height_px} RGB")
            fx, fy, _, _ = image.intrinsics_px
            if not (fx > 0 and fy > 0):
                raise RejectedMessage(f"CameraMsg.images[{k}].intrinsics_px: focal lengths must be > 0")
            check_rotation(image.mount_rotation_body_camera, f"CameraMsg.images[{k}].mount_rotation_body_camera")

    def _setup(self, msg: CameraMsg) -> None:
        """(Re)build the pipeline when the calibration (mounts, intrinsics, marker offset) changes."""
        calibration = (msg.marker_offset_body_m, tuple((i.name, i.width_px, i.height_px, i.intrinsics_px,
                                                       i.mount_position_body_m, i.mount_rotation_body_camera)
                                                      for i in msg.images))
        if calibration == self._calibration:
            return
        self._calibration = calibration
        mounts = {i.name: CameraMount(i.mount_position_body_m, np.asarray(i.mount_rotation_body_camera).reshape(3, 3))
                  for i in msg.images}
        self._intrinsics = {i.name: Intrinsics(*i.intrinsics_px, i.width_px, i.height_px) for i in msg.images}
        self.focal_px = float(msg.images[0].intrinsics_px[0])
        self._pipeline = VisionPipeline(self._colours, self._marker_radius_m,
                                        marker_offset_body_m=msg.marker_offset_body_m, mounts=mounts)
        if self._target_radius_m > 0.0:
            from perception.target_sphere import TargetSphereFinder
            self._target_finder = TargetSphereFinder(self._target_radius_m, mounts=mounts)

    def _attitude(self, msg: CameraMsg) -> np.ndarray:
        """R_world_body at the exposure: the autopilot's, for the instant its clock stamped (MAVLink), else the one
        the frame came with (the simulated vehicle's)."""
        if msg.vehicle_time_s >= 0.0 and self._vehicle is not None:
            rotation = self._vehicle.attitude_at(msg.vehicle_time_s)
            if rotation is not None:
                return rotation
        return rotation_from_wxyz(msg.quaternion_wxyz)

    def _process(self, received_monotonic_s: float, msg: CameraMsg) -> None:
        started = time.perf_counter()
        self._setup(msg)
        frames = {i.name: np.frombuffer(i.rgb, dtype=np.uint8).reshape(i.height_px, i.width_px, 3)
                  for i in msg.images}
        try:
            reading = self._pipeline.step(frames, self._intrinsics, msg.time_s, self._attitude(msg))
            seen = (self._target_finder.find(frames, self._intrinsics)
                    if self._target_finder is not None and msg.target_k >= 0 else None)
        except Exception as exc:  # noqa: BLE001 - e.g. a degenerate ellipse fit: one bad frame must not stop a robot
            self.perception_errors += 1  # the frame is lost, the robot is not
            self.last_error = f"{type(exc).__name__}: {exc}"
            return
        measurements = finite_measurements(reading, self._marker_radius_m, self.focal_px)
        self.tracked = frozenset(x.neighbour for x in measurements)
        self._detections_out.put(encode(detections_used(reading, self.tracked, self.index, msg.step)))
        target = {}
        if msg.target_k >= 0:  # the target's iteration, seen in this exposure or not
            target["target_k"] = msg.target_k
            if seen is not None and np.all(np.isfinite(seen.bearing_body)) and seen.range_m > 0:
                target["target_bearing_body"] = tuple(float(v) for v in seen.bearing_body)
                target["target_range_m"] = seen.range_m
        self._latest = SenseReading(msg.step, msg.time_s, tuple(measurements), received_monotonic_s, self.focal_px,
                                    vehicle_time_s=msg.vehicle_time_s, **target)
        self.frames += 1
        self.perception_s += time.perf_counter() - started

    def latest(self) -> SenseReading | None:
        return self._latest

    def stats(self) -> SensingStats:
        return SensingStats(perception_ms_per_frame=1e3 * self.perception_s / self.frames if self.frames else 0.0,
                            frames_skipped=self.frames_skipped, perception_errors=self.perception_errors)

    def close(self) -> None:
        pass
