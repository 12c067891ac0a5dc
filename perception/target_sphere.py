"""The [target]'s black sphere in a robot's frames: dark blobs -> RANSAC ellipse -> sphere cone -> body-frame bearing, range.

The markers' geometry (perception/marker_detection.py: Tron eq. 32 and 35, range r / sin(alpha)) on the pixels dark
enough to be the unpainted target rather than a marker's hue: the target is found as the neighbours are, its range
from its apparent size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Mapping

import cv2
import numpy as np

from control.camera_model import CameraMount, Intrinsics
from perception.colour_blobs import COARSE_STRIDE_PX, ROI_MARGIN_PX
from perception.marker_detection import DetectionParams, MarkerDetection, MarkerDetector, MarkerIdentity
from perception.vision_pipeline import marker_position_body_m

TARGET_IDENTITY = -1  # the detections' identity: no vehicle's
MAX_DARK_VALUE = 40   # a pixel with every RGB channel at most this (of 255) may be the black sphere (rendered ~13-30)


class DarkBlobs:
    """Candidate windows of near-black pixels, the `blobs` source of a MarkerDetector (ColourBlobs' contract)."""

    def __init__(self, max_value: int = MAX_DARK_VALUE) -> None:
        if not 0 < max_value < 255:
            raise ValueError(f"max_value must be in 1..254: got {max_value}")
        self.max_value = int(max_value)
        self._dilation = np.ones((3, 3), np.uint8)

    def mask(self, image: np.ndarray) -> np.ndarray:
        """(h, w, 3) uint8 RGB -> (h, w) uint8 1 where every channel is at most max_value."""
        return (cv2.inRange(image, (0, 0, 0), (self.max_value,) * 3) > 0).view(np.uint8)

    def windows(self, frame: np.ndarray, min_area_px: int) -> Iterator[tuple[np.ndarray, tuple[int, int], int]]:
        """Yield (mask (h, w) uint8 0/1, window origin (x0, y0) px, 0) per dark candidate blob (found on the frame
        subsampled by COARSE_STRIDE_PX, then masked at full resolution in its own window)."""
        stride, (height, width) = COARSE_STRIDE_PX, frame.shape[:2]
        coarse_size = ((width + stride - 1) // stride, (height + stride - 1) // stride)
        coarse = cv2.dilate(self.mask(cv2.resize(frame, coarse_size, interpolation=cv2.INTER_NEAREST)), self._dilation)
        outlines, _ = cv2.findContours(coarse, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        for outline in outlines:
            x, y, w, h = cv2.boundingRect(outline)
            x0, y0 = max(stride * x - ROI_MARGIN_PX, 0), max(stride * y - ROI_MARGIN_PX, 0)
            x1, y1 = min(stride * (x + w) + ROI_MARGIN_PX, width), min(stride * (y + h) + ROI_MARGIN_PX, height)
            mask = self.mask(frame[y0:y1, x0:x1])
            if cv2.countNonZero(mask) >= min_area_px:
                yield mask, (int(x0), int(y0)), 0


@dataclass(frozen=True)
class TargetSighting:
    """The target seen in one exposure: the vector from the body origin to its centre, body frame (FLU, metres)."""

    bearing_body: np.ndarray  # (3,) unit
    range_m: float
    camera: str
    detection: MarkerDetection


class TargetSphereFinder:
    """Finds the target's sphere (radius_m, black) in every camera of one exposure; keeps the detector between frames.

    A frame's dark blobs are fitted as the markers are; the sighting with the largest apparent area wins (the target
    nearest, least truncated). The range is r / sin(alpha) of the fitted cone (eq. 32), unsmoothed: the target
    filter downstream is the smoother.
    """

    def __init__(self, radius_m: float, params: DetectionParams = DetectionParams(),
                 mounts: Mapping[str, CameraMount] | None = None) -> None:
        self.detector = MarkerDetector((MarkerIdentity(TARGET_IDENTITY, (0.0, 0.0, 0.0), radius_m),), params,
                                       blobs=DarkBlobs())
        self.mounts = dict(mounts or {})

    def find(self, frames_by_camera: Mapping[str, np.ndarray],
             intrinsics: Mapping[str, Intrinsics]) -> TargetSighting | None:
        best = None
        for camera, frame in frames_by_camera.items():
            for detection in self.detector.detect(frame, intrinsics[camera]):
                if detection.truncated or not np.isfinite(detection.range_m):
                    continue
                if best is None or detection.area_px > best[0].area_px:
                    best = (detection, camera)
        if best is None:
            return None
        detection, camera = best
        centre_body = marker_position_body_m(detection, self.mounts.get(camera, CameraMount()))
        range_m = float(np.linalg.norm(centre_body))
        return TargetSighting(centre_body / range_m, range_m, camera, detection)
