"""Camera frames of one robot -> body-frame neighbour measurements: detect, track, smooth range, compensate lever arms."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from control.camera_model import CameraMount, Intrinsics
from perception.marker_detection import DetectionParams, MarkerDetection, MarkerDetector, MarkerIdentity
from perception.range_filter import RangeFilterParams, RangeKalman
from perception.tracking import IouTracker, TrackerParams


@dataclass(frozen=True)
class VisionMeasurement:
    """One neighbour seen by vision. Same first three fields as agent.links.Measurement (body frame, metres).

    bearing_body points from this robot's body origin to the neighbour's body origin when reference="body" (lever
    arms removed), or from the camera to the marker centre when reference="marker".
    """

    neighbour: int
    bearing_body: np.ndarray
    range_m: float
    camera: str
    detection: MarkerDetection


def marker_position_body_m(detection: MarkerDetection, mount: CameraMount, range_m: float | None = None) -> np.ndarray:
    """Marker centre in the body frame: t_cam + range * R_body_camera bearing_in_camera."""
    distance = detection.range_m if range_m is None else range_m
    return np.asarray(mount.position_body_m, dtype=float) + distance * (np.asarray(mount.rotation_body_camera) @ detection.bearing_in_camera)


def to_measurement(
    detection: MarkerDetection,
    camera: str,
    mount: CameraMount,
    marker_offset_body_m: np.ndarray,
    rotation_world_body: np.ndarray | None,
    reference: str,
    range_m: float | None = None,
) -> VisionMeasurement:
    """Detection -> VisionMeasurement. reference="body": subtract the neighbour's marker offset, assumed vertical in
    the world (level neighbour), rotated into this body with rotation_world_body (identity when None)."""
    distance = detection.range_m if range_m is None else range_m
    if reference == "marker":
        bearing = np.asarray(mount.rotation_body_camera) @ detection.bearing_in_camera
        return VisionMeasurement(detection.identity, bearing / np.linalg.norm(bearing), float(distance), camera, detection)
    if reference != "body":
        raise ValueError(f"reference must be 'body' or 'marker': got {reference!r}")
    marker_body = marker_position_body_m(detection, mount, distance)
    offset = np.asarray(marker_offset_body_m, dtype=float).reshape(3)
    offset_in_body = offset if rotation_world_body is None else np.asarray(rotation_world_body).T @ offset
    vector = marker_body - offset_in_body
    norm = float(np.linalg.norm(vector))
    return VisionMeasurement(detection.identity, vector / norm, norm, camera, detection)


def vision_measurements(
    frames_by_camera: Mapping[str, np.ndarray],
    intrinsics: Mapping[str, Intrinsics],
    colours_by_id: Mapping[int, tuple[float, float, float]],
    *,
    marker_radius_m: float,
    marker_offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    mounts: Mapping[str, CameraMount] | None = None,
    rotation_world_body: np.ndarray | None = None,
    reference: str = "body",
    params: DetectionParams = DetectionParams(),
    detector: MarkerDetector | None = None,
) -> list[VisionMeasurement]:
    """Frames of one robot's cameras -> one body-frame measurement per neighbour seen (stateless; no tracking).

    frames_by_camera: camera name -> (H, W, 3) uint8 RGB; intrinsics: camera name -> Intrinsics; colours_by_id:
    neighbour index -> marker RGB in [0, 1] (leave this robot's own colour out); mounts: camera name -> CameraMount
    (default: at the body origin looking along body +x). A neighbour seen by several cameras keeps the detection with
    the larger apparent area. Pass a `detector` built once to avoid rebuilding lookup tables every call.
    """
    if detector is None:
        identities = tuple(MarkerIdentity(int(i), tuple(colour[:3]), marker_radius_m) for i, colour in sorted(colours_by_id.items()))
        detector = MarkerDetector(identities, params)
    best: dict[int, VisionMeasurement] = {}
    for camera, frame in frames_by_camera.items():
        mount = (mounts or {}).get(camera, CameraMount())
        for detection in detector.detect(frame, intrinsics[camera]):
            measurement = to_measurement(detection, camera, mount, np.asarray(marker_offset_body_m), rotation_world_body, reference)
            previous = best.get(detection.identity)
            if previous is None or detection.area_px > previous.detection.area_px:
                best[detection.identity] = measurement
    return [best[i] for i in sorted(best)]


@dataclass(frozen=True)
class VisionReading:
    time_s: float
    measurements: tuple[VisionMeasurement, ...]
    tracked: frozenset[int]  # neighbour identities with a live, matched track this frame


class VisionPipeline:
    """One robot's stateful perception: detector + IoU tracker per camera + a range Kalman filter per neighbour."""

    def __init__(
        self,
        colours_by_id: Mapping[int, tuple[float, float, float]],
        marker_radius_m: float,
        *,
        marker_offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
        mounts: Mapping[str, CameraMount] | None = None,
        detection_params: DetectionParams = DetectionParams(),
        tracker_params: TrackerParams = TrackerParams(),
        range_filter_params: RangeFilterParams = RangeFilterParams(),
        reference: str = "body",
    ) -> None:
        identities = tuple(MarkerIdentity(int(i), tuple(c[:3]), marker_radius_m) for i, c in sorted(colours_by_id.items()))
        self.detector = MarkerDetector(identities, detection_params)
        self.marker_offset_body_m = np.asarray(marker_offset_body_m, dtype=float)
        self.mounts = dict(mounts or {})
        self.tracker_params = tracker_params
        self.range_filter_params = range_filter_params
        self.reference = reference
        self.trackers: dict[str, IouTracker] = {}
        self.filters: dict[int, RangeKalman] = {}
        self._last_time_s: float | None = None

    def step(
        self, frames_by_camera: Mapping[str, np.ndarray], intrinsics: Mapping[str, Intrinsics], time_s: float,
        rotation_world_body: np.ndarray | None = None,
    ) -> VisionReading:
        """Detect, track and smooth one exposure of every camera (all taken at time_s)."""
        dt_s = 0.0 if self._last_time_s is None else max(time_s - self._last_time_s, 0.0)
        self._last_time_s = time_s
        for kalman in self.filters.values():
            kalman.predict(dt_s)
        best: dict[int, tuple[MarkerDetection, str]] = {}
        for camera, frame in frames_by_camera.items():
            tracker = self.trackers.setdefault(camera, IouTracker(self.tracker_params))
            for track in tracker.update(self.detector.detect(frame, intrinsics[camera])):
                detection = track.detection
                if detection.identity not in best or detection.area_px > best[detection.identity][0].area_px:
                    best[detection.identity] = (detection, camera)
        measurements = []
        for identity in sorted(best):
            detection, camera = best[identity]
            kalman = self.filters.get(identity)
            if kalman is None:  # built once per neighbour (a filterpy KalmanFilter each frame was ~0.1 ms a marker)
                kalman = self.filters[identity] = RangeKalman(self.range_filter_params)
            smoothed = kalman.update(detection.range_m)
            mount = self.mounts.get(camera, CameraMount())
            measurements.append(to_measurement(detection, camera, mount, self.marker_offset_body_m, rotation_world_body,
                                               self.reference, smoothed if math.isfinite(smoothed) else None))
        return VisionReading(time_s, tuple(measurements), frozenset(best))
