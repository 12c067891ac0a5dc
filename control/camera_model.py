"""Pinhole intrinsics K, camera mounts, and the camera-frame convention shared by perception and the world's cameras.

Camera frame (OpenCV, used everywhere in perception/): x right, y down, z forward along the optical axis;
pixel coordinates (u, v) have (0, 0) at the centre of the top-left pixel. A MuJoCo camera looks along its
own -z with +y up, so camera_cv = diag(1, -1, -1) camera_mujoco. The body camera looks along body +x:
camera x = body -y, camera y = body -z, camera z = body +x (ROTATION_BODY_CAMERA below).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# Columns are the camera (OpenCV) axes expressed in the body frame (x forward, y left, z up).
ROTATION_BODY_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# camera_cv = MUJOCO_TO_CV @ camera_mujoco
MUJOCO_TO_CV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera: focal lengths fx_px, fy_px, principal point (cx_px, cy_px), image size; no distortion."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int

    def __post_init__(self) -> None:
        if not (self.fx_px > 0.0 and self.fy_px > 0.0):
            raise ValueError(f"focal lengths must be > 0: got {self.fx_px}, {self.fy_px}")
        if self.width_px < 1 or self.height_px < 1:
            raise ValueError(f"image size must be >= 1 px: got {self.width_px}x{self.height_px}")

    @classmethod
    def from_vertical_fov(cls, fovy_deg: float, width_px: int, height_px: int) -> "Intrinsics":
        """A square-pixel camera with vertical field of view fovy_deg (MuJoCo's `fovy`), centred principal point."""
        if not 0.0 < fovy_deg < 180.0:
            raise ValueError(f"fovy_deg must be in (0, 180): got {fovy_deg}")
        focal_px = 0.5 * height_px / math.tan(math.radians(fovy_deg) / 2.0)
        return cls(focal_px, focal_px, (width_px - 1) / 2.0, (height_px - 1) / 2.0, int(width_px), int(height_px))

    @classmethod
    def from_matrix(cls, k: np.ndarray, width_px: int, height_px: int) -> "Intrinsics":
        k = np.asarray(k, dtype=float)
        return cls(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), int(width_px), int(height_px))

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) K mapping camera-frame directions to homogeneous pixels."""
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    @property
    def inverse_matrix(self) -> np.ndarray:
        return np.array(
            [
                [1.0 / self.fx_px, 0.0, -self.cx_px / self.fx_px],
                [0.0, 1.0 / self.fy_px, -self.cy_px / self.fy_px],
                [0.0, 0.0, 1.0],
            ]
        )

    def rays_in_camera(self, pixels_uv: np.ndarray) -> np.ndarray:
        """(M, 2) pixels -> (M, 3) unit directions in the camera frame: K^-1 [u v 1]^T, normalised."""
        uv = np.asarray(pixels_uv, dtype=float).reshape(-1, 2)
        rays = np.column_stack(((uv[:, 0] - self.cx_px) / self.fx_px, (uv[:, 1] - self.cy_px) / self.fy_px, np.ones(len(uv))))
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def project(self, points_in_camera_m: np.ndarray) -> np.ndarray:
        """(M, 3) camera-frame points (z > 0) -> (M, 2) pixels."""
        p = np.asarray(points_in_camera_m, dtype=float).reshape(-1, 3)
        return np.column_stack((self.fx_px * p[:, 0] / p[:, 2] + self.cx_px, self.fy_px * p[:, 1] / p[:, 2] + self.cy_px))


@dataclass(frozen=True)
class CameraMount:
    """Where a camera sits on the body: optical centre (m) and rotation camera (OpenCV axes) -> body."""

    position_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation_body_camera: np.ndarray = field(default_factory=lambda: ROTATION_BODY_CAMERA.copy())


def rotation_body_camera_from_rpy_deg(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """A camera turned from the forward one (ROTATION_BODY_CAMERA) by body-frame yaw (about z, left positive), then
    pitch (about y, positive looks down), then roll (about the optical axis, body x before the turn):
    R_body_camera = Rz(yaw) Ry(pitch) Rx(roll) ROTATION_BODY_CAMERA."""
    r, p, y = (math.radians(v) for v in (roll_deg, pitch_deg, yaw_deg))
    rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(r), -math.sin(r)], [0.0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0.0, math.sin(p)], [0.0, 1.0, 0.0], [-math.sin(p), 0.0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0.0], [math.sin(y), math.cos(y), 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx @ ROTATION_BODY_CAMERA
