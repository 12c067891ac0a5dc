"""Geometry of rotations (Tron side panel, eq. 27-31): hat/vee, SO(3)/SO(2) exp and log, geodesic distance, projection, bearings."""

from __future__ import annotations

import numpy as np

# scipy.spatial.transform (~0.3 s to import) only where it is used: every agent process imports this module

SMALL_ANGLE_RAD = 1e-8


def hat(omega: np.ndarray) -> np.ndarray:
    """R^3 -> so(3): the skew matrix with hat(w) v = w x v (Tron eq. 26 notation); works on (..., 3)."""
    w = np.asarray(omega, dtype=float)
    matrix = np.zeros(w.shape[:-1] + (3, 3))
    matrix[..., 0, 1], matrix[..., 0, 2] = -w[..., 2], w[..., 1]
    matrix[..., 1, 0], matrix[..., 1, 2] = w[..., 2], -w[..., 0]
    matrix[..., 2, 0], matrix[..., 2, 1] = -w[..., 1], w[..., 0]
    return matrix


def vee(matrix: np.ndarray) -> np.ndarray:
    """so(3) -> R^3: inverse of hat, taking the skew part of a general (..., 3, 3) matrix."""
    m = np.asarray(matrix, dtype=float)
    skew = 0.5 * (m - np.swapaxes(m, -1, -2))
    return np.stack([skew[..., 2, 1], skew[..., 0, 2], skew[..., 1, 0]], axis=-1)


def exp_so3(omega: np.ndarray) -> np.ndarray:
    """R^3 -> SO(3): Rodrigues' formula, Tron eq. 29 with R_1 = I, V = hat(w), theta = ||w||; works on (..., 3)."""
    w = np.asarray(omega, dtype=float)
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    v = hat(w)
    small = theta < SMALL_ANGLE_RAD
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * v + b * (v @ v)


def log_so3(rotation: np.ndarray) -> np.ndarray:
    """SO(3) -> R^3: rotation vector w with exp_so3(w) = R, ||w|| <= pi (Tron eq. 30 at R_1 = I, stable near 0 and pi)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(rotation, dtype=float)).as_rotvec()


def geodesic_distance(rotation_a: np.ndarray, rotation_b: np.ndarray) -> np.ndarray:
    """SO(3) x SO(3) -> [0, pi]: d(R_1, R_2) = arccos((tr(R_1^T R_2) - 1) / 2), Tron eq. 28 (computed via the log for accuracy)."""
    relative = np.swapaxes(np.asarray(rotation_a, dtype=float), -1, -2) @ np.asarray(rotation_b, dtype=float)
    return np.linalg.norm(log_so3(relative), axis=-1)


def exp_map(rotation: np.ndarray, tangent_body: np.ndarray) -> np.ndarray:
    """SO(3) x R^3 -> SO(3): exp_{R_1}(R_1 hat(w)) = R_1 exp(hat(w)), Tron eq. 29 (w in R_1's body coordinates)."""
    return np.asarray(rotation, dtype=float) @ exp_so3(tangent_body)


def log_map(rotation_a: np.ndarray, rotation_b: np.ndarray) -> np.ndarray:
    """SO(3) x SO(3) -> R^3: body coordinates w of log_{R_1}(R_2) = R_1 hat(w), Tron eq. 30 (w = log(R_1^T R_2))."""
    relative = np.swapaxes(np.asarray(rotation_a, dtype=float), -1, -2) @ np.asarray(rotation_b, dtype=float)
    return log_so3(relative)


def distance_gradient(rotation_a: np.ndarray, rotation_b: np.ndarray) -> np.ndarray:
    """SO(3) x SO(3) -> R^3: grad_{R_1} d(R_1, R_2) = -log_{R_1}(R_2) / ||log_{R_1}(R_2)||, Tron eq. 31 (body coordinates)."""
    log = log_map(rotation_a, rotation_b)
    norm = np.linalg.norm(log, axis=-1, keepdims=True)
    return -log / np.where(norm < SMALL_ANGLE_RAD, 1.0, norm)


def project_to_so3(matrix: np.ndarray) -> np.ndarray:
    """R^{3x3} -> SO(3): nearest rotation in Frobenius norm, U diag(1, 1, det(U V^T)) V^T from the SVD."""
    u, _, vt = np.linalg.svd(np.asarray(matrix, dtype=float))
    sign = np.sign(np.linalg.det(u @ vt))
    correction = np.ones(u.shape[:-1])
    correction[..., -1] = sign
    return (u * correction[..., None, :]) @ vt


def rotation_z(yaw_rad: np.ndarray | float) -> np.ndarray:
    """R -> SO(3): SO(2) embedded as the rotation by yaw about the world z axis (ENU up); works on arrays of yaw."""
    yaw = np.asarray(yaw_rad, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    matrix = np.zeros(yaw.shape + (3, 3))
    matrix[..., 0, 0], matrix[..., 0, 1] = c, -s
    matrix[..., 1, 0], matrix[..., 1, 1] = s, c
    matrix[..., 2, 2] = 1.0
    return matrix


def exp_so2(angle_rad: np.ndarray | float) -> np.ndarray:
    """R -> SO(2): [[cos, -sin], [sin, cos]]; works on arrays."""
    return rotation_z(angle_rad)[..., :2, :2]


def log_so2(rotation: np.ndarray) -> np.ndarray:
    """SO(2) -> (-pi, pi]: the angle of a 2x2 rotation (or the yaw of a z-rotation in SO(3))."""
    m = np.asarray(rotation, dtype=float)
    return np.arctan2(m[..., 1, 0], m[..., 0, 0])


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray:
    """R -> (-pi, pi]: angle wrapped to the principal range (the SO(2) geodesic distance is |wrap(a - b)|)."""
    wrapped = np.mod(np.asarray(angle_rad, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def bearing(from_position_m: np.ndarray, to_position_m: np.ndarray, rotation: np.ndarray | None = None) -> np.ndarray:
    """R^3 x R^3 (x SO(3)) -> S^2: t_ij = R_i (T_j - T_i) / ||T_j - T_i||, Tron eq. 3 (world frame when R_i is None)."""
    offset = np.asarray(to_position_m, dtype=float) - np.asarray(from_position_m, dtype=float)
    length = np.linalg.norm(offset, axis=-1, keepdims=True)
    if np.any(length < 1e-12):
        raise ValueError("bearing between coincident positions is undefined")
    direction = offset / length
    if rotation is None:
        return direction
    return np.einsum("...ij,...j->...i", np.asarray(rotation, dtype=float), direction)


def random_rotations(count: int, rng: np.random.Generator) -> np.ndarray:
    """(N, rng) -> SO(3)^N: rotations uniform on SO(3) (Haar measure) from the given generator."""
    from scipy.spatial.transform import Rotation

    return Rotation.random(count, random_state=rng).as_matrix()


def perturb_rotations(rotations: np.ndarray, noise_rad: float, rng: np.random.Generator) -> np.ndarray:
    """SO(3)^N -> SO(3)^N: R exp(hat(w)), w isotropic Gaussian with per-axis std noise_rad / sqrt(3) (RMS angle noise_rad)."""
    rotations = np.asarray(rotations, dtype=float)
    omega = rng.standard_normal(rotations.shape[:-2] + (3,)) * (noise_rad / np.sqrt(3.0))
    return rotations @ exp_so3(omega)
