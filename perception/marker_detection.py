"""Coloured spherical markers in a frame: colour threshold -> contour -> RANSAC ellipse -> sphere cone -> bearing, range.

Tron, side panels "Projective geometry of circular targets" (eq. 32) and "RANSAC" (eq. 35); IBVR eq. 4 for the
area range. All directions are in the camera frame of control/camera_model.py (x right, y down, z forward).
Colour windows: perception/colour_blobs.py; geometry: perception/ellipse_fit.py, perception/sphere_cone.py (names re-exported).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import cv2
import numpy as np

from control.camera_model import Intrinsics
from perception.colour_blobs import ColourBlobs
from perception.ellipse_fit import ELLIPSE_SAMPLE_SIZE, ellipse_to_conic, ransac_ellipse, ransac_iterations, sampson_distances_px
from perception.sphere_cone import (PixelSolidAngles, cone_rms_px, range_from_angular_radius_m, range_from_solid_angle_m,
                                    refine_sphere_cone, refine_sphere_cones, sphere_cone_from_conic, sphere_cones_from_conics)

__all__ = [
    "DetectionParams", "ELLIPSE_SAMPLE_SIZE", "MarkerDetection", "MarkerDetector", "MarkerIdentity", "RANGE_METHODS",
    "detect_markers", "ellipse_to_conic", "range_from_solid_angle_m", "ransac_iterations", "refine_sphere_cone",
    "sampson_distances_px", "sphere_cone_from_conic",
]

RANGE_METHODS = ("angular_radius", "area")


@dataclass(frozen=True)
class MarkerIdentity:
    """A neighbour's marker: its identity (vehicle index), RGB colour in [0, 1] and sphere radius in metres."""

    identity: int
    rgb: tuple[float, float, float]
    radius_m: float

    def __post_init__(self) -> None:
        if not self.radius_m > 0.0:
            raise ValueError(f"marker {self.identity}: radius_m must be > 0: got {self.radius_m}")
        if len(self.rgb) < 3 or not all(0.0 <= c <= 1.0 for c in self.rgb[:3]):
            raise ValueError(f"marker {self.identity}: rgb must be 3 numbers in [0, 1]: got {self.rgb}")

    @property
    def hue_deg(self) -> float:
        r, g, b = self.rgb[:3]
        return float(cv2.cvtColor(np.array([[[r, g, b]]], dtype=np.float32), cv2.COLOR_RGB2HSV)[0, 0, 0])


@dataclass(frozen=True)
class DetectionParams:
    """Colour thresholds, RANSAC settings (eq. 35) and acceptance tests for marker detection."""

    hue_tolerance_deg: float = 14.0
    min_saturation: float = 0.80  # markers are painted at saturation 0.9; the scenery's colours stay below 0.8
    min_value: float = 0.04
    min_area_px: int = 5
    ransac_success_probability: float = 0.99  # p of eq. 35
    ransac_inlier_threshold_px: float = 0.6  # Sampson distance of an edge point to a sampled ellipse
    ransac_max_iterations: int = 60
    ransac_early_exit_inlier_fraction: float = 0.95  # stop sampling once this share of edge points are inliers
    min_inlier_fraction: float = 0.5
    refine_iterations: int = 3  # at most this many Gauss-Newton steps of the sphere-cone fit on the RANSAC inliers
    refine_tolerance_rad: float = 1e-4  # ... stopping once every step is smaller (convergence is quadratic: ~1e-7 rad left)
    max_cone_asymmetry: float = 1.0  # |lambda_a - lambda_b| / |lambda| of the two negative conic eigenvalues
    max_cone_rms_px: float = 0.6  # RMS of the inliers' distance to the refined sphere cone, in pixels
    range_method: str = "angular_radius"  # the `range_m` reported: "angular_radius" or "area"
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 < self.hue_tolerance_deg < 90.0:
            raise ValueError(f"hue_tolerance_deg must be in (0, 90): got {self.hue_tolerance_deg}")
        if not 0.0 < self.ransac_success_probability < 1.0:
            raise ValueError(f"ransac_success_probability must be in (0, 1): got {self.ransac_success_probability}")
        if not self.ransac_inlier_threshold_px > 0.0:
            raise ValueError(f"ransac_inlier_threshold_px must be > 0: got {self.ransac_inlier_threshold_px}")
        if self.ransac_max_iterations < 1:
            raise ValueError(f"ransac_max_iterations must be >= 1: got {self.ransac_max_iterations}")
        if not 0.0 < self.ransac_early_exit_inlier_fraction <= 1.0:
            raise ValueError(f"ransac_early_exit_inlier_fraction must be in (0, 1]: got {self.ransac_early_exit_inlier_fraction}")
        if self.range_method not in RANGE_METHODS:
            raise ValueError(f"range_method must be one of {RANGE_METHODS}: got {self.range_method!r}")


@dataclass(frozen=True)
class MarkerDetection:
    """One marker seen in one frame. Directions are unit vectors in the camera frame; ranges to the sphere centre."""

    identity: int
    bearing_in_camera: np.ndarray  # (3,) direction of the sphere centre (the cone axis, not the ellipse centre)
    angular_radius_rad: float
    range_from_angular_radius_m: float  # r / sin(alpha)
    range_from_area_m: float  # IBVR eq. 4 (exact form) on the foreshortening-corrected area; NaN if truncated
    range_m: float  # the method chosen by DetectionParams.range_method
    ellipse_centre_px: tuple[float, float]
    ellipse_axes_px: tuple[float, float]  # full axis lengths
    ellipse_angle_deg: float
    bbox_px: tuple[int, int, int, int]  # x0, y0, x1, y1 (exclusive) of the pixels of this colour
    area_px: int
    inlier_fraction: float
    ransac_iterations: int
    truncated: bool  # the blob touches the image border

    @property
    def centre_px(self) -> tuple[float, float]:
        return self.ellipse_centre_px


@dataclass
class MarkerDetector:
    """Detects every identity's marker in a frame; keeps its colour lookup table and RANSAC generator between frames.

    Candidate windows come from perception/colour_blobs.py (a coarse threshold, then full resolution in each window);
    every window's ellipse is fitted alone (RANSAC, eq. 35), then all sphere cones of the frame are refined together.
    """

    identities: tuple[MarkerIdentity, ...]
    params: DetectionParams = field(default_factory=DetectionParams)
    # where candidate blobs come from: `windows(frame, min_area_px)` yielding (mask, origin, identity index), as
    # ColourBlobs' (the default, by hue); perception/target_sphere.py's DarkBlobs finds an unpainted black sphere
    blobs: object = None

    def __post_init__(self) -> None:
        self.identities = tuple(self.identities)
        params = self.params
        self._colours = self.blobs if self.blobs is not None else ColourBlobs(
            tuple(identity.hue_deg for identity in self.identities), params.hue_tolerance_deg, params.min_saturation,
            params.min_value)
        self._rng = np.random.default_rng(params.seed)
        self._solid_angles = PixelSolidAngles()

    def detect(self, frame: np.ndarray, intrinsics: Intrinsics) -> list[MarkerDetection]:
        """(H, W, 3) uint8 RGB frame -> at most one MarkerDetection per identity (the best-fitting blob of its colour)."""
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"frame must be (H, W, 3) uint8: got {frame.shape} {frame.dtype}")
        if frame.shape[:2] != (intrinsics.height_px, intrinsics.width_px):
            raise ValueError(f"frame is {frame.shape[1]}x{frame.shape[0]} but intrinsics are {intrinsics.width_px}x{intrinsics.height_px}")
        windows = self._colours.windows(frame, self.params.min_area_px)
        blobs = [self._fit_ellipse(mask, origin, self.identities[index], intrinsics) for mask, origin, index in windows]
        best: dict[int, MarkerDetection] = {}
        for detection in self._refine([blob for blob in blobs if blob is not None], intrinsics):
            previous = best.get(detection.identity)
            if previous is None or detection.area_px * detection.inlier_fraction > previous.area_px * previous.inlier_fraction:
                best[detection.identity] = detection
        return [best[key] for key in sorted(best)]

    def _fit_ellipse(self, mask_u8: np.ndarray, origin: tuple[int, int], identity: MarkerIdentity,
                     intrinsics: Intrinsics) -> _Blob | None:
        """One colour's pixels in a window -> its largest blob with its RANSAC ellipse (eq. 35), or None."""
        params = self.params
        contours, _ = cv2.findContours(mask_u8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        contour = max(contours, key=cv2.contourArea) if len(contours) > 1 else contours[0]
        filled = np.zeros_like(mask_u8)
        cv2.drawContours(filled, [contour], -1, 1, thickness=-1)
        area_px = cv2.countNonZero(filled)
        if area_px < params.min_area_px:
            return None
        ox, oy = origin
        # Sub-pixel edge points: the midpoint between each pair of 4-neighbours one inside, one outside.
        hy, hx = np.nonzero(filled[:, 1:] != filled[:, :-1])
        vy, vx = np.nonzero(filled[1:, :] != filled[:-1, :])
        points = np.empty((len(hx) + len(vx), 2))
        points[: len(hx), 0], points[: len(hx), 1] = hx + (0.5 + ox), hy + oy
        points[len(hx) :, 0], points[len(hx) :, 1] = vx + ox, vy + (0.5 + oy)
        if len(points) < 2 * ELLIPSE_SAMPLE_SIZE:
            return None
        fit = ransac_ellipse(points, self._rng, success_probability=params.ransac_success_probability,
                             inlier_threshold_px=params.ransac_inlier_threshold_px, max_iterations=params.ransac_max_iterations,
                             early_exit_inlier_fraction=params.ransac_early_exit_inlier_fraction)
        if fit is None:
            return None
        ellipse, inliers, iterations = fit
        inlier_fraction = float(np.count_nonzero(inliers)) / len(inliers)
        if inlier_fraction < params.min_inlier_fraction:
            return None
        bx, by, bw, bh = cv2.boundingRect(contour)
        return _Blob(identity, origin, filled, (bx + ox, by + oy, bx + ox + bw, by + oy + bh), area_px, points[inliers],
                     ellipse, iterations, inlier_fraction)

    def _refine(self, blobs: list[_Blob], intrinsics: Intrinsics) -> list[MarkerDetection]:
        """Blobs -> detections: all sphere cones from their ellipses and refined at once (eq. 32), tests, ranges (IBVR eq. 4)."""
        params = self.params
        if blobs:
            conics = np.array([ellipse_to_conic(*blob.ellipse) for blob in blobs])
            axes, alphas, asymmetry, valid = sphere_cones_from_conics(conics, intrinsics)
            keep = valid & (np.nan_to_num(asymmetry, nan=np.inf) <= params.max_cone_asymmetry)
            blobs, axes, alphas = [blob for blob, k in zip(blobs, keep) if k], axes[keep], alphas[keep]
        if not blobs:
            return []
        starts = np.cumsum([0] + [len(blob.inlier_points_px) for blob in blobs[:-1]])
        rays = intrinsics.rays_in_camera(np.concatenate([blob.inlier_points_px for blob in blobs]))
        axes, alphas = refine_sphere_cones(rays, starts, axes, alphas, params.refine_iterations, params.refine_tolerance_rad)
        focal_px = math.sqrt(intrinsics.fx_px * intrinsics.fy_px)
        rms_px = cone_rms_px(rays, starts, axes, alphas, focal_px)
        detections = []
        for blob, axis, alpha, rms in zip(blobs, axes, alphas.tolist(), rms_px.tolist()):
            if not (0.0 < alpha < 0.5 * math.pi) or rms > params.max_cone_rms_px:
                continue
            detections.append(self._detection(blob, axis, alpha, intrinsics, focal_px))
        return detections

    def _detection(self, blob: _Blob, axis: np.ndarray, alpha: float, intrinsics: Intrinsics, focal_px: float) -> MarkerDetection:
        """A refined blob -> its detection; ranges r / sin(alpha) from the cone (eq. 32) and IBVR eq. 4 on its solid angle."""
        params, radius_m = self.params, blob.identity.radius_m
        range_cone_m = range_from_angular_radius_m(alpha, radius_m)
        (ox, oy), filled = blob.origin_px, blob.filled
        height, width = filled.shape
        truncated = ox == 0 or oy == 0 or ox + width >= intrinsics.width_px or oy + height >= intrinsics.height_px
        truncated = bool(truncated and _touches_border(filled, blob.origin_px, intrinsics))
        if truncated or blob.inlier_fraction < 0.9:
            range_area_m = math.nan
        else:
            weights = self._solid_angles.weights(intrinsics)[oy : oy + height, ox : ox + width]
            range_area_m = range_from_solid_angle_m(float(np.sum(weights, where=filled.view(bool))), radius_m, focal_px)
        chosen = range_cone_m if params.range_method == "angular_radius" or not math.isfinite(range_area_m) else range_area_m
        (cx, cy), (major, minor), angle = blob.ellipse
        return MarkerDetection(
            identity=blob.identity.identity,
            bearing_in_camera=axis,
            angular_radius_rad=alpha,
            range_from_angular_radius_m=range_cone_m,
            range_from_area_m=range_area_m,
            range_m=chosen,
            ellipse_centre_px=(float(cx), float(cy)),
            ellipse_axes_px=(float(major), float(minor)),
            ellipse_angle_deg=float(angle),
            bbox_px=blob.bbox_px,
            area_px=blob.area_px,
            inlier_fraction=blob.inlier_fraction,
            ransac_iterations=blob.ransac_iterations,
            truncated=truncated,
        )


class _Blob(NamedTuple):
    """One colour blob after the RANSAC ellipse, before its sphere cone: window, pixels, inlier edge points, ellipse."""

    identity: MarkerIdentity
    origin_px: tuple[int, int]
    filled: np.ndarray  # (h, w) uint8 0/1 of the blob in its window
    bbox_px: tuple[int, int, int, int]
    area_px: int
    inlier_points_px: np.ndarray  # (M, 2) edge points on the ellipse
    ellipse: tuple
    ransac_iterations: int
    inlier_fraction: float


def _touches_border(filled: np.ndarray, origin: tuple[int, int], intrinsics: Intrinsics) -> bool:
    ox, oy = origin
    height, width = filled.shape
    return bool(
        (ox == 0 and filled[:, 0].any())
        or (oy == 0 and filled[0, :].any())
        or (ox + width >= intrinsics.width_px and filled[:, -1].any())
        or (oy + height >= intrinsics.height_px and filled[-1, :].any())
    )


def detect_markers(
    frame: np.ndarray, intrinsics: Intrinsics, identities: tuple[MarkerIdentity, ...], params: DetectionParams = DetectionParams()
) -> list[MarkerDetection]:
    """(H, W, 3) uint8 frame x intrinsics -> detections (one per identity seen). Builds a MarkerDetector each call."""
    return MarkerDetector(tuple(identities), params).detect(frame, intrinsics)
