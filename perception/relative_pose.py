"""Relative rotation and translation direction between two views from ORB matches and the essential matrix (Tron eq. 25-26)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from control.camera_model import Intrinsics


_METHODS = {"ransac": cv2.RANSAC, "magsac": getattr(cv2, "USAC_MAGSAC", cv2.RANSAC)}


@dataclass(frozen=True)
class RelativePoseParams:
    orb_features: int = 1000
    ratio_test: float = 0.8
    ransac_probability: float = 0.999
    ransac_threshold_px: float = 1.0
    min_inliers: int = 15
    features: str = "sift"  # "sift" (sub-pixel keypoints: < 1 deg on rendered views) or "orb" (binary, faster, ~2 deg)
    refine: bool = True  # Gauss-Newton on the inliers' Sampson error of eq. 26 after RANSAC
    method: str = "ransac"  # "ransac" (classic 5-point RANSAC) or "magsac" (OpenCV USAC MAGSAC++)

    def __post_init__(self) -> None:
        if self.orb_features < 8:
            raise ValueError(f"orb_features must be >= 8: got {self.orb_features}")
        if not 0.0 < self.ratio_test <= 1.0:
            raise ValueError(f"ratio_test must be in (0, 1]: got {self.ratio_test}")
        if self.features not in ("orb", "sift"):
            raise ValueError(f"features must be 'orb' or 'sift': got {self.features!r}")
        if self.method not in _METHODS:
            raise ValueError(f"method must be one of {tuple(_METHODS)}: got {self.method!r}")


@dataclass(frozen=True)
class RelativePose:
    """R_ij maps view j's camera frame to view i's; t_ij_unit is the unit direction of T_ij (in i's camera frame)."""

    rotation_ij: np.ndarray  # (3, 3)
    translation_ij_unit: np.ndarray  # (3,)
    inliers: int
    matches: int


def relative_pose_from_views(
    frame_i: np.ndarray, frame_j: np.ndarray, intrinsics: Intrinsics, params: RelativePoseParams = RelativePoseParams()
) -> RelativePose | None:
    """Two (H, W, 3) uint8 frames of one camera model -> (R_ij, t_ij) from eq. 26 p_i^T [T_ij]x R_ij p_j = 0, or None.

    ORB features, Lowe ratio test, cv2.findEssentialMat (5-point RANSAC), cv2.recoverPose (cheirality). OpenCV's pose
    maps view-i points into view j (X_j = R X_i + t); eq. 25 writes p_i = R_ij p_j + T_ij, so R_ij = R^T, T_ij = -R^T t.
    """
    if params.features == "sift":
        extractor, norm = cv2.SIFT_create(nfeatures=params.orb_features), cv2.NORM_L2
    else:
        extractor, norm = cv2.ORB_create(nfeatures=params.orb_features), cv2.NORM_HAMMING
    grey_i = cv2.cvtColor(frame_i, cv2.COLOR_RGB2GRAY)
    grey_j = cv2.cvtColor(frame_j, cv2.COLOR_RGB2GRAY)
    keys_i, desc_i = extractor.detectAndCompute(grey_i, None)
    keys_j, desc_j = extractor.detectAndCompute(grey_j, None)
    if desc_i is None or desc_j is None or len(keys_i) < 8 or len(keys_j) < 8:
        return None
    matcher = cv2.BFMatcher(norm)
    good = [m for m, n in (pair for pair in matcher.knnMatch(desc_i, desc_j, k=2) if len(pair) == 2)
            if m.distance < params.ratio_test * n.distance]
    if len(good) < max(params.min_inliers, 5):
        return None
    points_i = np.float64([keys_i[m.queryIdx].pt for m in good])
    points_j = np.float64([keys_j[m.trainIdx].pt for m in good])
    k = intrinsics.matrix
    essential, mask = cv2.findEssentialMat(points_i, points_j, k, method=_METHODS[params.method],
                                           prob=params.ransac_probability, threshold=params.ransac_threshold_px)
    if essential is None or essential.shape != (3, 3):
        return None
    inliers, rotation, translation, pose_mask = cv2.recoverPose(essential, points_i, points_j, k, mask=mask)
    if inliers < params.min_inliers:
        return None
    if params.refine:
        keep = pose_mask.ravel() > 0
        rotation, translation = refine_essential(
            intrinsics.rays_in_camera(points_i[keep]), intrinsics.rays_in_camera(points_j[keep]), rotation, translation.reshape(3)
        )
    rotation_ij = rotation.T
    translation_ij = -rotation.T @ translation.reshape(3)
    return RelativePose(rotation_ij, translation_ij / np.linalg.norm(translation_ij), int(inliers), len(good))


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def sampson_residuals(rays_1: np.ndarray, rays_2: np.ndarray, rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """(M,) Sampson residuals of x2^T E x1 = 0 with E = [t]x R (eq. 26 in OpenCV's direction, X2 = R X1 + t)."""
    x1 = rays_1 / rays_1[:, 2:3]
    x2 = rays_2 / rays_2[:, 2:3]
    essential = _skew(translation) @ rotation
    e_x1 = x1 @ essential.T
    et_x2 = x2 @ essential
    value = np.einsum("ij,ij->i", x2, e_x1)
    return value / np.sqrt(e_x1[:, 0] ** 2 + e_x1[:, 1] ** 2 + et_x2[:, 0] ** 2 + et_x2[:, 1] ** 2 + 1e-18)


def refine_essential(rays_1: np.ndarray, rays_2: np.ndarray, rotation: np.ndarray, translation: np.ndarray,
                     iterations: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Minimise the Sampson error of eq. 26 over R (3 dof) and the unit t (2 dof) by Gauss-Newton (numeric Jacobian)."""
    r = np.asarray(rotation, dtype=float)
    t = np.asarray(translation, dtype=float) / np.linalg.norm(translation)

    def perturbed(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rotated = cv2.Rodrigues(delta[:3].reshape(3, 1))[0] @ r
        helper = np.array([1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(t, helper)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(t, e1)
        moved = t + delta[3] * e1 + delta[4] * e2
        return rotated, moved / np.linalg.norm(moved)

    residual = sampson_residuals(rays_1, rays_2, r, t)
    cost = float(residual @ residual)
    step_size = 1e-6
    for _ in range(iterations):
        jacobian = np.empty((len(residual), 5))
        for column in range(5):
            delta = np.zeros(5)
            delta[column] = step_size
            jacobian[:, column] = (sampson_residuals(rays_1, rays_2, *perturbed(delta)) - residual) / step_size
        step = np.linalg.lstsq(jacobian, -residual, rcond=None)[0]
        candidate_r, candidate_t = perturbed(step)
        candidate_residual = sampson_residuals(rays_1, rays_2, candidate_r, candidate_t)
        candidate_cost = float(candidate_residual @ candidate_residual)
        if candidate_cost >= cost:
            break
        r, t, residual, cost = candidate_r, candidate_t, candidate_residual, candidate_cost
    return r, t


def rotation_angle_deg(rotation_a: np.ndarray, rotation_b: np.ndarray) -> float:
    """Geodesic distance on SO(3) between two rotations, in degrees."""
    cosine = (np.trace(np.asarray(rotation_a).T @ np.asarray(rotation_b)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))
