"""A sphere's visual cone: from its image conic (Tron eq. 32), its least-squares refinement, ranges (IBVR eq. 4)."""

from __future__ import annotations

import math

import numpy as np

from control.ibvr import SphereCamera, distance_from_area_m
from control.camera_model import Intrinsics


def sphere_cones_from_conics(conics_px: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, ...]:
    """(K, 3, 3) image conics of spheres -> centre directions (K, 3), angular radii alpha (K,), asymmetry (K,), valid (K,).

    Tron eq. 32 written in normalised coordinates, Q_n = K^T Q K. The rays x on the visual cone of a sphere with centre
    direction a and angular radius alpha satisfy x^T (a a^T - cos^2(alpha) I) x = 0, so Q_n's eigenvalues are
    proportional to (sin^2 alpha, -cos^2 alpha, -cos^2 alpha): a is the eigenvector of the eigenvalue whose sign differs
    and tan^2 alpha = lambda_+ / -lambda_-. (For a planar circle this is where eq. 33-34 take the normal instead.)
    The ellipse centre is not the image of the sphere centre off-axis; a is. A conic without one positive and two
    negative eigenvalues of -Q_n is not a sphere's: valid is False and its other outputs are NaN.
    """
    k = intrinsics.matrix
    qn = np.einsum("ji,njk,kl->nil", k, np.asarray(conics_px, dtype=float).reshape(-1, 3, 3), k)
    eigenvalues, eigenvectors = np.linalg.eigh(-qn)  # ascending; a sphere gives one positive, two negative
    valid = (eigenvalues[:, 2] > 0.0) & (eigenvalues[:, 1] < 0.0)
    negative_mean = np.where(valid, eigenvalues[:, :2].mean(axis=1), -1.0)
    asymmetry = np.abs(eigenvalues[:, 1] - eigenvalues[:, 0]) / np.abs(negative_mean)
    axes = eigenvectors[:, :, 2] * np.where(eigenvectors[:, 2:3, 2] < 0.0, -1.0, 1.0)
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    alphas = np.arctan(np.sqrt(np.maximum(eigenvalues[:, 2], 0.0) / -negative_mean))
    invalid = ~valid
    axes[invalid], alphas[invalid], asymmetry[invalid] = np.nan, np.nan, np.nan
    return axes, alphas, asymmetry, valid


def sphere_cone_from_conic(conic_px: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, float, float] | None:
    """Image conic of a sphere -> (centre direction in camera frame, angular radius alpha, asymmetry), or None.

    One conic of sphere_cones_from_conics (Tron eq. 32: the eigenvectors of K^T Q K).
    """
    axes, alphas, asymmetry, valid = sphere_cones_from_conics(np.asarray(conic_px)[None], intrinsics)
    if not valid[0]:
        return None
    return axes[0], float(alphas[0]), float(asymmetry[0])


def tangent_basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 3) unit vectors a -> two (..., 3) unit vectors completing each to a right-handed basis (Duff et al. 2017)."""
    a = np.asarray(a, dtype=float)
    x, y, z = a[..., 0], a[..., 1], a[..., 2]
    sign = np.where(z >= 0.0, 1.0, -1.0)
    k = -1.0 / (sign + z)
    m = x * y * k
    e1 = np.stack((1.0 + sign * x * x * k, sign * m, -sign * x), axis=-1)
    e2 = np.stack((m, sign + y * y * k, -y), axis=-1)
    return e1, e2


def refine_sphere_cones(
    rays: np.ndarray, starts: np.ndarray, axes: np.ndarray, alphas_rad: np.ndarray, iterations: int, tolerance: float = 1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares sphere cones of Tron eq. 32 (axis a_k, half-angle alpha_k) through K sets of unit rays, Gauss-Newton.

    rays (M, 3) hold the K sets one after another, set k starting at row starts[k]; axes (K, 3), alphas_rad (K,) start
    the iteration. Each set minimises sum_i (angle(u_i, a_k) - alpha_k)^2: a sphere's silhouette is exactly this cone,
    so the fit has 3 degrees of freedom where an ellipse has 5. The step over (x e1 + y e2 moving a_k in its tangent
    plane, alpha_k) is -(J^T J)^-1 J^T r with J_i = -[(u_i . e1) / sin angle_i, (u_i . e2) / sin angle_i, 1]; every
    set's J^T J and J^T r come from one segmented sum, so the cost is a fixed number of numpy calls for all K cones.
    Stops after `iterations` steps or once every step is below `tolerance` (rad).
    """
    starts = np.asarray(starts, dtype=np.intp)
    segment = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(rays))))
    counts = np.bincount(segment, minlength=len(starts)).astype(float)
    a = np.asarray(axes, dtype=float).reshape(-1, 3)
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    alpha = np.array(alphas_rad, dtype=float).reshape(-1)
    normal = np.empty((len(starts), 3, 3))
    for _ in range(iterations):
        e1, e2 = tangent_basis(a)
        basis = np.stack((a, e1, e2), axis=-1)  # (K, 3, 3), columns a, e1, e2
        projections = np.einsum("mi,mij->mj", rays, basis[segment])
        cosines = np.clip(projections[:, 0], -1.0, 1.0)
        inverse_sines = 1.0 / np.maximum(np.sqrt(1.0 - cosines * cosines), 1e-9)
        j1 = projections[:, 1] * inverse_sines
        j2 = projections[:, 2] * inverse_sines
        residual = np.arccos(cosines) - alpha[segment]
        terms = np.column_stack((j1 * j1, j1 * j2, j2 * j2, j1, j2, j1 * residual, j2 * residual, residual))
        sums = np.add.reduceat(terms, starts, axis=0)  # (K, 8)
        normal[:, 0, 0], normal[:, 0, 1], normal[:, 1, 1] = sums[:, 0], sums[:, 1], sums[:, 2]
        normal[:, 1, 0], normal[:, 0, 2], normal[:, 2, 0] = sums[:, 1], sums[:, 3], sums[:, 3]
        normal[:, 1, 2], normal[:, 2, 1], normal[:, 2, 2] = sums[:, 4], sums[:, 4], counts
        step = np.linalg.solve(normal, sums[:, 5:8, None])[:, :, 0]  # -J^T r = [j1, j2, 1]^T r
        a = a + step[:, :1] * e1 + step[:, 1:2] * e2
        a /= np.linalg.norm(a, axis=1, keepdims=True)
        alpha = alpha + step[:, 2]
        if np.abs(step).max() < tolerance:
            break
    return a, alpha


def refine_sphere_cone(rays: np.ndarray, axis: np.ndarray, alpha_rad: float, iterations: int) -> tuple[np.ndarray, float]:
    """One cone of refine_sphere_cones (Tron eq. 32, Gauss-Newton on the angular residual): (M, 3) unit rays -> (a, alpha)."""
    axes, alphas = refine_sphere_cones(np.asarray(rays, dtype=float), np.array([0]), np.asarray(axis)[None],
                                       np.array([alpha_rad]), iterations)
    return axes[0], float(alphas[0])


def cone_rms_px(rays: np.ndarray, starts: np.ndarray, axes: np.ndarray, alphas_rad: np.ndarray, focal_px: float) -> np.ndarray:
    """(K,) RMS angular distance of each set of unit rays to its cone (axis, alpha) of eq. 32, in pixels at focal_px."""
    starts = np.asarray(starts, dtype=np.intp)
    segment = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(rays))))
    residual = np.arccos(np.clip(np.einsum("mi,mi->m", rays, axes[segment]), -1.0, 1.0)) - alphas_rad[segment]
    mean_square = np.add.reduceat(residual * residual, starts) / np.bincount(segment, minlength=len(starts))
    return np.sqrt(mean_square) * focal_px


class PixelSolidAngles:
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


def range_from_angular_radius_m(alpha_rad: float, radius_m: float) -> float:
    """Sphere range from the half-angle of its cone (eq. 32): d = r / sin(alpha)."""
    return radius_m / math.sin(alpha_rad)
