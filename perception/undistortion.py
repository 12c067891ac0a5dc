"""Lens distortion removed before detection: a whole frame remapped through maps built once per calibration.

Frames rather than points: the marker detector fits ellipses to contours and weights pixels by solid angle, both in
pinhole pixels, so undistorting only its output points would leave the fits on a curved image. A remap with
precomputed maps costs ~0.2 ms per 320x240 frame (`zenflock bench perception --source`), a fraction of detection.
"""

from __future__ import annotations

import cv2
import numpy as np

from control.camera_model import Intrinsics


def has_distortion(distortion: np.ndarray) -> bool:
    """True when any coefficient of an OpenCV distortion vector (k1, k2, p1, p2[, k3, ...]) is non-zero."""
    return bool(np.any(np.asarray(distortion, dtype=float) != 0.0))


class FrameUndistorter:
    """`apply(frame)`: an (H, W, 3) frame of a camera with K `camera_matrix` and OpenCV `distortion` as the same
    pinhole camera would have seen it without distortion (same K, same size). A camera without distortion passes
    frames through untouched."""

    def __init__(self, camera_matrix: np.ndarray, distortion: np.ndarray, width_px: int, height_px: int) -> None:
        self.camera_matrix = np.asarray(camera_matrix, dtype=float).reshape(3, 3)
        self.distortion = np.asarray(distortion, dtype=float).ravel()
        self.size_px = (int(width_px), int(height_px))
        self._maps = None
        if has_distortion(self.distortion):
            self._maps = cv2.initUndistortRectifyMap(self.camera_matrix, self.distortion, None, self.camera_matrix,
                                                     self.size_px, cv2.CV_16SC2)

    @property
    def intrinsics(self) -> Intrinsics:
        """The pinhole K of the frames `apply` returns."""
        return Intrinsics.from_matrix(self.camera_matrix, *self.size_px)

    def apply(self, frame: np.ndarray) -> np.ndarray:
        if self._maps is None:
            return frame
        return cv2.remap(frame, self._maps[0], self._maps[1], cv2.INTER_LINEAR)


def undistort_pixels(pixels_uv: np.ndarray, camera_matrix: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """(M, 2) distorted pixels -> (M, 2) pixels of the same pinhole camera without distortion (cv2.undistortPoints)."""
    k = np.asarray(camera_matrix, dtype=float).reshape(3, 3)
    points = np.asarray(pixels_uv, dtype=np.float64).reshape(-1, 1, 2)
    return cv2.undistortPoints(points, k, np.asarray(distortion, dtype=float).ravel(), P=k).reshape(-1, 2)
