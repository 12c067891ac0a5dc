"""Coloured spherical markers in a frame: colour threshold -> contour -> RANSAC ellipse -> sphere cone -> bearing, range.

Tron, side panels "Projective geometry of circular targets" (eq. 32) and "RANSAC" (eq. 35); IBVR eq. 4 for the
area range. All directions are in the camera frame of perception/camera_model.py (x right, y down, z forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from control.ibvr import SphereCamera, distance_from_area_m
from perception.camera_model import Intrinsics

RANGE_METHODS = ("angular_radius", "area")
ELLIPSE_SAMPLE_SIZE = 5  # n of eq. 35: five points fix an ellipse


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
    min_inlier_fraction: float = 0.5
    refine_iterations: int = 3  # Gauss-Newton steps of the sphere-cone fit on the RANSAC inliers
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


def ransac_iterations(success_probability: float, outlier_fraction: float, sample_size: int = ELLIPSE_SAMPLE_SIZE) -> float:
    """N = log(1 - p) / log(1 - (1 - eps)^n), Tron eq. 35 (RANSAC side panel): iterations for success probability p."""
    inlier_power = (1.0 - min(max(outlier_fraction, 0.0), 1.0)) ** sample_size
    if inlier_power >= 1.0:
        return 0.0
    if inlier_power <= 0.0:
        return math.inf
    return math.log(1.0 - success_probability) / math.log(1.0 - inlier_power)


def ellipse_to_conic(centre_px: tuple[float, float], axes_px: tuple[float, float], angle_deg: float) -> np.ndarray:
    """cv2 ellipse (centre, full axes, angle) -> symmetric 3x3 Q with p^T Q p = 0 on the ellipse, < 0 inside (eq. 32)."""
    cx, cy = centre_px
    a, b = 0.5 * axes_px[0], 0.5 * axes_px[1]
    t = math.radians(angle_deg)
    c, s = math.cos(t), math.sin(t)
    rotation = np.array([[c, -s], [s, c]])
    a2 = rotation @ np.diag([1.0 / (a * a), 1.0 / (b * b)]) @ rotation.T
    centre = np.array([cx, cy])
    q = np.empty((3, 3))
    q[:2, :2] = a2
    q[:2, 2] = q[2, :2] = -a2 @ centre
    q[2, 2] = centre @ a2 @ centre - 1.0
    return q


def sampson_distances_px(conic: np.ndarray, points_px: np.ndarray) -> np.ndarray:
    """(M,) first-order geometric distance |p^T Q p| / ||grad|| of each point to the conic Q."""
    homogeneous = np.column_stack((points_px, np.ones(len(points_px))))
    qp = homogeneous @ conic
    value = np.einsum("ij,ij->i", qp, homogeneous)
    gradient = 2.0 * np.hypot(qp[:, 0], qp[:, 1])
    return np.abs(value) / np.maximum(gradient, 1e-12)


def sphere_cone_from_conic(conic_px: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, float, float] | None:
    """Image conic of a sphere -> (centre direction in camera frame, angular radius alpha, asymmetry), or None.

    Tron eq. 32 written in normalised coordinates, Q_n = K^T Q K. The rays x on the visual cone of a sphere with centre
    direction a and angular radius alpha satisfy x^T (a a^T - cos^2(alpha) I) x = 0, so Q_n's eigenvalues are
    proportional to (sin^2 alpha, -cos^2 alpha, -cos^2 alpha): a is the eigenvector of the eigenvalue whose sign differs
    and tan^2 alpha = lambda_+ / -lambda_-. (For a planar circle this is where eq. 33-34 take the normal instead.)
    The ellipse centre is not the image of the sphere centre off-axis; a is.
    """
    k = intrinsics.matrix
    qn = k.T @ conic_px @ k
    eigenvalues, eigenvectors = np.linalg.eigh(-qn)  # ascending; a sphere gives one positive, two negative
    if not (eigenvalues[2] > 0.0 and eigenvalues[1] < 0.0):
        return None
    negative = eigenvalues[:2]
    asymmetry = float(abs(negative[1] - negative[0]) / abs(negative.mean()))
    axis = eigenvectors[:, 2]
    if axis[2] < 0.0:
        axis = -axis
    alpha = math.atan(math.sqrt(eigenvalues[2] / -negative.mean()))
    return axis / np.linalg.norm(axis), alpha, asymmetry


def _tangent_basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing unit a to a right-handed orthonormal basis (Duff et al. 2017)."""
    sign = 1.0 if a[2] >= 0.0 else -1.0
    k = -1.0 / (sign + a[2])
    m = a[0] * a[1] * k
    return np.array([1.0 + sign * a[0] * a[0] * k, sign * m, -sign * a[0]]), np.array([m, sign + a[1] * a[1] * k, -a[1]])


def refine_sphere_cone(rays: np.ndarray, axis: np.ndarray, alpha_rad: float, iterations: int) -> tuple[np.ndarray, float]:
    """Least-squares cone (axis a, half-angle alpha) through unit rays: min sum (angle(u_i, a) - alpha)^2, Gauss-Newton.

    The sphere's silhouette is exactly this cone, so the fit has 3 degrees of freedom where an ellipse has 5.
    """
    a = axis / np.linalg.norm(axis)
    alpha = float(alpha_rad)
    jacobian = np.empty((len(rays), 3))
    jacobian[:, 2] = -1.0
    for _ in range(iterations):
        e1, e2 = _tangent_basis(a)
        projections = rays @ np.column_stack((a, e1, e2))
        angles = np.arccos(np.clip(projections[:, 0], -1.0, 1.0))
        sines = np.maximum(np.sin(angles), 1e-9)
        residual = angles - alpha
        # d angle / d(a + x e1 + y e2) = -(u . e) / sin(angle)
        jacobian[:, 0] = -projections[:, 1] / sines
        jacobian[:, 1] = -projections[:, 2] / sines
        step = np.linalg.solve(jacobian.T @ jacobian, -(jacobian.T @ residual))
        a = a + step[0] * e1 + step[1] * e2
        a /= np.linalg.norm(a)
        alpha += float(step[2])
        if abs(step).max() < 1e-6:
            break
    return a, alpha


class _PixelSolidAngles:
    """Cached (H, W) solid angle of every pixel, cos^3(theta) / (fx fy), for one set of intrinsics."""

    def __init__(self) -> None:
        self._key: Intrinsics | None = None
        self._weights = np.empty((0, 0))

    def weights(self, intrinsics: Intrinsics) -> np.ndarray:
        if self._key != intrinsics:
            u = (np.arange(intrinsics.width_px) - intrinsics.cx_px) / intrinsics.fx_px
            v = (np.arange(intrinsics.height_px) - intrinsics.cy_px) / intrinsics.fy_px
            cos_theta = 1.0 / np.sqrt(1.0 + u[None, :] ** 2 + v[:, None] ** 2)
            self._weights = cos_theta**3 / (intrinsics.fx_px * intrinsics.fy_px)
            self._key = intrinsics
        return self._weights


_SOLID_ANGLES = _PixelSolidAngles()


def range_from_solid_angle_m(solid_angle_sr: float, radius_m: float, focal_px: float) -> float:
    """Sphere range from its apparent size: IBVR eq. 4 (exact form, control.ibvr) on the equivalent on-axis area.

    A sphere of angular radius alpha covers Omega = 2 pi (1 - cos alpha) steradians anywhere in the image; on the
    optical axis it would cover s_k = pi f^2 tan^2(alpha) px^2, and eq. 4 (exact) gives d = sqrt(s_r f^2/s_k + r^2).
    """
    cos_alpha = 1.0 - solid_angle_sr / (2.0 * math.pi)
    if not 0.0 < cos_alpha < 1.0:
        return math.nan
    tan2 = (1.0 - cos_alpha * cos_alpha) / (cos_alpha * cos_alpha)
    area_px2 = math.pi * focal_px * focal_px * tan2
    return float(distance_from_area_m(area_px2, SphereCamera(radius_m=radius_m, focal_px=focal_px), exact=True))


def _hue_lut(identities: tuple[MarkerIdentity, ...], tolerance_deg: float) -> np.ndarray:
    """(256,) uint8 label (index + 1, 0 = none) per OpenCV 8-bit hue (0..179, 2 degrees per step)."""
    lut = np.zeros(256, dtype=np.uint8)
    hues_deg = np.arange(256) * 2.0
    best = np.full(256, np.inf)
    for index, identity in enumerate(identities):
        difference = np.abs((hues_deg - identity.hue_deg + 180.0) % 360.0 - 180.0)
        take = (difference <= tolerance_deg) & (difference < best)
        lut[take] = index + 1
        best[take] = difference[take]
    lut[180:] = 0
    return lut


@dataclass
class MarkerDetector:
    """Detects every identity's marker in a frame; keeps its colour lookup table and RANSAC generator between frames."""

    identities: tuple[MarkerIdentity, ...]
    params: DetectionParams = field(default_factory=DetectionParams)

    def __post_init__(self) -> None:
        self.identities = tuple(self.identities)
        if len(self.identities) > 254:
            raise ValueError(f"at most 254 identities: got {len(self.identities)}")
        self._lut = _hue_lut(self.identities, self.params.hue_tolerance_deg)
        self._rng = np.random.default_rng(self.params.seed)

    def detect(self, frame: np.ndarray, intrinsics: Intrinsics) -> list[MarkerDetection]:
        """(H, W, 3) uint8 RGB frame -> at most one MarkerDetection per identity (the best-fitting blob of its colour)."""
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"frame must be (H, W, 3) uint8: got {frame.shape} {frame.dtype}")
        if frame.shape[:2] != (intrinsics.height_px, intrinsics.width_px):
            raise ValueError(f"frame is {frame.shape[1]}x{frame.shape[0]} but intrinsics are {intrinsics.width_px}x{intrinsics.height_px}")
        params = self.params
        hsv = cv2.cvtColor(frame, cv2.COLOR_RGB2HSV)
        labels = cv2.LUT(hsv[:, :, 0], self._lut)
        saturated = cv2.inRange(hsv, (0, int(math.ceil(params.min_saturation * 255)), int(math.ceil(params.min_value * 255))), (255, 255, 255))
        labels = cv2.bitwise_and(labels, saturated)
        count, components, stats, _ = cv2.connectedComponentsWithStats((labels > 0).view(np.uint8), connectivity=8)
        best: dict[int, MarkerDetection] = {}
        height, width = labels.shape
        for component in range(1, count):
            x, y, w, h, area = stats[component]
            if area < params.min_area_px:
                continue
            x0, y0, x1, y1 = max(x - 1, 0), max(y - 1, 0), min(x + w + 1, width), min(y + h + 1, height)
            roi_labels = labels[y0:y1, x0:x1] * (components[y0:y1, x0:x1] == component)
            present = np.bincount(roi_labels.ravel(), minlength=len(self.identities) + 1)
            for label in np.nonzero(present[1:] >= params.min_area_px)[0] + 1:
                detection = self._fit(roi_labels == label, (x0, y0), self.identities[label - 1], intrinsics)
                if detection is None:
                    continue
                previous = best.get(detection.identity)
                if previous is None or detection.area_px * detection.inlier_fraction > previous.area_px * previous.inlier_fraction:
                    best[detection.identity] = detection
        return [best[key] for key in sorted(best)]

    def _fit(self, mask: np.ndarray, origin: tuple[int, int], identity: MarkerIdentity, intrinsics: Intrinsics) -> MarkerDetection | None:
        params = self.params
        mask_u8 = mask.astype(np.uint8)
        contours, _ = cv2.findContours(mask_u8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        contour = max(contours, key=cv2.contourArea)
        filled = np.zeros_like(mask_u8)
        cv2.drawContours(filled, [contour], -1, 1, thickness=-1)
        area_px = int(filled.sum())
        if area_px < params.min_area_px:
            return None
        ox, oy = origin
        # Sub-pixel edge points: the midpoint between each pair of 4-neighbours one inside, one outside.
        horizontal = filled[:, 1:] != filled[:, :-1]
        vertical = filled[1:, :] != filled[:-1, :]
        hy, hx = np.nonzero(horizontal)
        vy, vx = np.nonzero(vertical)
        points = np.concatenate(
            (np.column_stack((hx + 0.5 + ox, hy + oy)), np.column_stack((vx + ox, vy + 0.5 + oy)))
        ).astype(np.float64)
        if len(points) < 2 * ELLIPSE_SAMPLE_SIZE:
            return None
        fit = self._ransac_ellipse(points)
        if fit is None:
            return None
        ellipse, inliers, iterations = fit
        inlier_fraction = float(inliers.mean())
        if inlier_fraction < params.min_inlier_fraction:
            return None
        conic = ellipse_to_conic(*ellipse)
        cone = sphere_cone_from_conic(conic, intrinsics)
        if cone is None:
            return None
        axis, alpha, asymmetry = cone
        if asymmetry > params.max_cone_asymmetry:
            return None
        rays = intrinsics.rays_in_camera(points[inliers])
        axis, alpha = refine_sphere_cone(rays, axis, alpha, params.refine_iterations)
        if not (0.0 < alpha < 0.5 * math.pi):
            return None
        focal_px = math.sqrt(intrinsics.fx_px * intrinsics.fy_px)
        residual_px = (np.arccos(np.clip(rays @ axis, -1.0, 1.0)) - alpha) * focal_px
        if float(np.sqrt(np.mean(residual_px**2))) > params.max_cone_rms_px:
            return None
        range_cone_m = identity.radius_m / math.sin(alpha)
        y0, x0 = oy, ox
        height, width = filled.shape
        truncated = ox == 0 or oy == 0 or ox + width >= intrinsics.width_px or oy + height >= intrinsics.height_px
        truncated = bool(truncated and _touches_border(filled, origin, intrinsics))
        if truncated or inlier_fraction < 0.9:
            range_area_m = math.nan
        else:
            weights = _SOLID_ANGLES.weights(intrinsics)[y0 : y0 + height, x0 : x0 + width]
            solid_angle = float(weights[filled.astype(bool)].sum())
            range_area_m = range_from_solid_angle_m(solid_angle, identity.radius_m, focal_px)
        chosen = range_cone_m if params.range_method == "angular_radius" or not math.isfinite(range_area_m) else range_area_m
        ys, xs = np.nonzero(filled)
        return MarkerDetection(
            identity=identity.identity,
            bearing_in_camera=axis,
            angular_radius_rad=alpha,
            range_from_angular_radius_m=range_cone_m,
            range_from_area_m=range_area_m,
            range_m=chosen,
            ellipse_centre_px=(float(ellipse[0][0]), float(ellipse[0][1])),
            ellipse_axes_px=(float(ellipse[1][0]), float(ellipse[1][1])),
            ellipse_angle_deg=float(ellipse[2]),
            bbox_px=(int(xs.min() + ox), int(ys.min() + oy), int(xs.max() + ox + 1), int(ys.max() + oy + 1)),
            area_px=area_px,
            inlier_fraction=inlier_fraction,
            ransac_iterations=iterations,
            truncated=truncated,
        )

    def _ransac_ellipse(self, points: np.ndarray):
        """Adaptive RANSAC over edge points with cv2.fitEllipse on 5-point samples; N from eq. 35 after each new best."""
        params = self.params
        count = len(points)
        points32 = points.astype(np.float32)
        best_inliers: np.ndarray | None = None
        best_count = 0
        needed = float(params.ransac_max_iterations)
        iteration = 0
        # The first hypothesis is the fit to every point: on a clean blob it is already all inliers.
        while iteration < min(needed, params.ransac_max_iterations):
            if iteration == 0:
                sample = points32
            else:
                sample = points32[self._rng.choice(count, ELLIPSE_SAMPLE_SIZE, replace=False)]
            iteration += 1
            try:
                ellipse = cv2.fitEllipse(sample)
            except cv2.error:
                continue
            if not (ellipse[1][0] > 0.5 and ellipse[1][1] > 0.5 and np.isfinite(ellipse[0]).all()):
                continue
            inliers = sampson_distances_px(ellipse_to_conic(*ellipse), points) < params.ransac_inlier_threshold_px
            inlier_count = int(inliers.sum())
            if inlier_count > best_count:
                best_count, best_inliers = inlier_count, inliers
                needed = ransac_iterations(params.ransac_success_probability, 1.0 - inlier_count / count)
        if best_inliers is None or best_count < ELLIPSE_SAMPLE_SIZE:
            return None
        ellipse = cv2.fitEllipse(points32[best_inliers])
        inliers = sampson_distances_px(ellipse_to_conic(*ellipse), points) < params.ransac_inlier_threshold_px
        if inliers.sum() < ELLIPSE_SAMPLE_SIZE:
            inliers = best_inliers
        return ellipse, inliers, iteration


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
