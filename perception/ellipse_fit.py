"""Image ellipses as conics: cv2 ellipse -> conic (Tron eq. 32), five-point conics, Sampson distance, RANSAC (Tron eq. 35)."""

from __future__ import annotations

import math

import cv2
import numpy as np

ELLIPSE_SAMPLE_SIZE = 5  # n of eq. 35: five points fix an ellipse
MAX_HYPOTHESES_PER_BATCH = 64  # random samples scored together in one numpy call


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
    # A = R diag(1/a^2, 1/b^2) R^T with R = [[c, -s], [s, c]], written out.
    ia, ib = 1.0 / (a * a), 1.0 / (b * b)
    a00, a01, a11 = c * c * ia + s * s * ib, c * s * (ia - ib), s * s * ia + c * c * ib
    q02, q12 = -(a00 * cx + a01 * cy), -(a01 * cx + a11 * cy)
    q22 = a00 * cx * cx + 2.0 * a01 * cx * cy + a11 * cy * cy - 1.0
    return np.array([[a00, a01, q02], [a01, a11, q12], [q02, q12, q22]])


def conics_through_five_points(samples: np.ndarray) -> np.ndarray:
    """(K, 5, 2) point sets -> (K, 6) conic coefficients (a, b, c, d, e, f) through each set (Tron eq. 32's Q, up to scale).

    Rows are a x^2 + b xy + c y^2 + d x + e y + f = 0. With f = 1 the five points give a 5x5 linear system; sets
    whose conic passes through the origin (f = 0) or that are degenerate fall back to the null vector of the 5x6
    design matrix as a generalised cross product, c_j = (-1)^j det(A without column j), zeros when degenerate.
    """
    x, y = samples[..., 0], samples[..., 1]
    design = np.stack((x * x, x * y, y * y, x, y, np.ones_like(x)), axis=-1)  # (K, 5, 6)
    try:
        coefficients = np.empty(design.shape[:1] + (6,))
        coefficients[:, :5] = np.linalg.solve(design[:, :, :5], -design[:, :, 5:])[:, :, 0]
        coefficients[:, 5] = 1.0
        if np.isfinite(coefficients).all():
            return coefficients
    except np.linalg.LinAlgError:
        pass
    minors = np.linalg.det(design[:, :, _MINOR_COLUMNS].transpose(0, 2, 1, 3))  # (K, 6)
    return minors * np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])


_MINOR_COLUMNS = np.array([[j for j in range(6) if j != i] for i in range(6)])  # (6, 5): columns left when i is removed


def draw_samples(rng: np.random.Generator, count: int, batch: int, size: int = ELLIPSE_SAMPLE_SIZE) -> np.ndarray:
    """(batch, size) indices in [0, count): eq. 35's random n-point samples, uniform, no repeats (such rows are redrawn)."""
    samples = rng.integers(0, count, (batch, size))
    while True:
        ordered = np.sort(samples, axis=1)
        repeated = (ordered[:, 1:] == ordered[:, :-1]).any(axis=1)
        if not repeated.any():
            return samples
        samples[repeated] = rng.integers(0, count, (int(np.count_nonzero(repeated)), size))


def _design_rows(points: np.ndarray) -> np.ndarray:
    """(M, 2) points -> (3, M, 6) rows giving a conic's value and its x and y derivatives from its 6 coefficients."""
    x, y = points[:, 0], points[:, 1]
    rows = np.zeros((3, len(points), 6))
    rows[0] = np.column_stack((x * x, x * y, y * y, x, y, np.ones_like(x)))
    rows[1, :, 0], rows[1, :, 1], rows[1, :, 3] = 2.0 * x, y, 1.0
    rows[2, :, 1], rows[2, :, 2], rows[2, :, 4] = x, 2.0 * y, 1.0
    return rows


def _sampson_below(rows: np.ndarray, coefficients: np.ndarray, threshold2: float) -> np.ndarray:
    """(3, M, 6) design rows x (6, K) conics -> (M, K) Sampson distance^2 = value^2 / |grad|^2 < threshold2."""
    value, d_dx, d_dy = np.square(rows @ coefficients)
    return value < threshold2 * (d_dx + d_dy)


def sampson_distances_px(conic: np.ndarray, points_px: np.ndarray) -> np.ndarray:
    """(M,) first-order geometric distance |p^T Q p| / ||grad|| of each point to the conic Q: RANSAC's inlier score (eq. 35)."""
    homogeneous = np.column_stack((points_px, np.ones(len(points_px))))
    return _sampson(conic, homogeneous)


def _sampson(conic: np.ndarray, homogeneous: np.ndarray) -> np.ndarray:
    """sampson_distances_px on (M, 3) homogeneous points already built."""
    qp = homogeneous @ conic
    value = np.einsum("ij,ij->i", qp, homogeneous)
    return np.abs(value) / np.maximum(2.0 * np.hypot(qp[:, 0], qp[:, 1]), 1e-12)


def _fit_ellipse(points32: np.ndarray) -> tuple | None:
    """cv2.fitEllipse, or None if it fails or is degenerate (its inlier sets beat fitEllipseDirect's on the bench)."""
    try:
        ellipse = cv2.fitEllipse(points32)
    except cv2.error:
        return None
    return ellipse if ellipse[1][0] > 0.5 and ellipse[1][1] > 0.5 and np.isfinite(ellipse[0]).all() else None


def ransac_ellipse(
    points_px: np.ndarray,
    rng: np.random.Generator,
    *,
    success_probability: float,
    inlier_threshold_px: float,
    max_iterations: int,
    early_exit_inlier_fraction: float = 1.0,
) -> tuple[tuple, np.ndarray, int] | None:
    """(M, 2) edge points -> (cv2 ellipse, (M,) inlier mask, iterations used), or None: adaptive RANSAC, Tron eq. 35.

    Hypothesis 1 is cv2.fitEllipse on every point (on a clean blob it is already all inliers); the others are exact
    conics through random 5-point samples, drawn in batches of the iterations N of eq. 35 still asks for given the
    best inlier fraction so far (capped at max_iterations), scored together by Sampson distance. Non-ellipses count as
    failed iterations. Sampling stops early once early_exit_inlier_fraction of the points are inliers. The best inlier
    set is refitted the same way, unless hypothesis 1 (the fit to every point) already reached that fraction.
    """
    count = len(points_px)
    if count < ELLIPSE_SAMPLE_SIZE:
        return None
    points32 = points_px.astype(np.float32)
    homogeneous = np.column_stack((points_px, np.ones(count)))
    best_inliers: np.ndarray | None = None
    best_count = 0
    first = _fit_ellipse(points32)
    if first is not None:
        best_inliers = _sampson(ellipse_to_conic(*first), homogeneous) < inlier_threshold_px
        best_count = int(np.count_nonzero(best_inliers))
    best_from_first = True
    iteration = 1
    needed = ransac_iterations(success_probability, 1.0 - best_count / count) if best_count else float(max_iterations)
    if best_count >= early_exit_inlier_fraction * count:
        needed = 0.0
    normalised = None
    while iteration < min(needed, max_iterations):
        if normalised is None:  # normalised coordinates (zero mean, unit spread) keep the 5x5 determinants well conditioned
            scale = max(float(points_px.std()), 1e-9)
            normalised = (points_px - points_px.mean(axis=0)) / scale
            rows = _design_rows(normalised)  # (3, M, 6): value, d/dx, d/dy
            threshold2 = (inlier_threshold_px / scale) ** 2
        batch = max(int(min(math.ceil(needed) - iteration, max_iterations - iteration, MAX_HYPOTHESES_PER_BATCH)), 1)
        iteration += batch
        coefficients = conics_through_five_points(normalised[draw_samples(rng, count, batch)]).T  # (6, K)
        a, b, c = coefficients[0], coefficients[1], coefficients[2]
        is_ellipse = 4.0 * a * c - b * b > 1e-12 * np.square(coefficients).sum(axis=0)
        if not is_ellipse.any():
            continue
        inliers = _sampson_below(rows, coefficients[:, is_ellipse], threshold2)  # (M, K)
        inlier_counts = np.count_nonzero(inliers, axis=0)
        winner = int(np.argmax(inlier_counts))
        if inlier_counts[winner] > best_count:
            best_count, best_inliers, best_from_first = int(inlier_counts[winner]), inliers[:, winner], False
            needed = ransac_iterations(success_probability, 1.0 - best_count / count)
            if best_count >= early_exit_inlier_fraction * count:
                break
    if best_inliers is None or best_count < ELLIPSE_SAMPLE_SIZE:
        return None
    if first is not None and best_from_first and best_count >= early_exit_inlier_fraction * count:
        return first, best_inliers, iteration  # hypothesis 1 already fits (nearly) every point: its refit would too
    ellipse = _fit_ellipse(points32[best_inliers])
    if ellipse is None:
        return None
    inliers = _sampson(ellipse_to_conic(*ellipse), homogeneous) < inlier_threshold_px
    if np.count_nonzero(inliers) < ELLIPSE_SAMPLE_SIZE:
        inliers = best_inliers
    return ellipse, inliers, iteration
