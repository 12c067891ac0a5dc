"""IBVR (IBVR seed eq. 1-13): apparent area of a spherical neighbour vs distance, area rigidity, area-error control law."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control.rigidity import distance_rigidity_matrix


def _positive(name: str, value: float) -> None:
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be > 0: got {value!r}")


@dataclass(frozen=True)
class SphereCamera:
    """A neighbour is a sphere of radius_m seen by a pinhole camera of focal length focal_px; s_r = pi r^2 (m^2)."""

    radius_m: float = 0.15
    focal_px: float = 600.0

    def __post_init__(self) -> None:
        _positive("radius_m", self.radius_m)
        _positive("focal_px", self.focal_px)

    @property
    def true_area_m2(self) -> float:
        """() -> R: s_r = pi r^2, the sphere's cross-section (m^2)."""
        return float(np.pi * self.radius_m**2)


def apparent_area_px2(distance_m: np.ndarray, camera: SphereCamera, exact: bool = False) -> np.ndarray:
    """R -> R: image area s_k of a sphere at centre distance d: s_r f^2 / d^2 (eq. 4), or exactly s_r f^2 / (d^2 - r^2).

    The exact form is eq. 1 with the visible cap: rim radius a = r sqrt(1 - r^2/d^2) at depth d_o = d - r^2/d.
    """
    d = np.asarray(distance_m, dtype=float)
    if np.any(d <= camera.radius_m):
        raise ValueError(f"distance must exceed the sphere radius {camera.radius_m} m")
    denominator = d * d - camera.radius_m**2 if exact else d * d
    return camera.true_area_m2 * camera.focal_px**2 / denominator


def distance_from_area_m(area_px2: np.ndarray, camera: SphereCamera, exact: bool = False) -> np.ndarray:
    """R -> R: inverse of apparent_area_px2, d = f sqrt(s_r / s_k) (eq. 4) or sqrt(s_r f^2 / s_k + r^2) (exact)."""
    s = np.asarray(area_px2, dtype=float)
    if np.any(s <= 0.0):
        raise ValueError("area_px2 must be > 0")
    squared = camera.true_area_m2 * camera.focal_px**2 / s
    return np.sqrt(squared + camera.radius_m**2) if exact else np.sqrt(squared)


def relative_position_from_image(pixel_offset_px: np.ndarray, area_px2: float, camera: SphereCamera) -> np.ndarray:
    """(p_x, p_y) x s_k -> R^3: z_k = [z_r p_x / f, z_r p_y / f, z_r], z_r = f sqrt(s_r / s_k), eq. 5 (camera frame, z forward)."""
    p = np.asarray(pixel_offset_px, dtype=float).reshape(2)
    depth_m = float(distance_from_area_m(area_px2, camera))
    return np.array([depth_m * p[0] / camera.focal_px, depth_m * p[1] / camera.focal_px, depth_m])


def area_rigidity_matrix(positions_m: np.ndarray, edges: list[tuple[int, int]], camera: SphereCamera, dimension: int = 3) -> np.ndarray:
    """R^{N x d} x E -> R^{|E| x dN}: R_area = dF_area/dq = -T(d) dQ/dq, T = diag(s_r f^2 / d_k^4), eq. 6-7."""
    positions = np.asarray(positions_m, dtype=float)[:, :dimension]
    index = np.asarray(edges, dtype=int).reshape(-1, 2)
    squared = np.sum((positions[index[:, 1]] - positions[index[:, 0]]) ** 2, axis=1)
    scaling = camera.true_area_m2 * camera.focal_px**2 / squared**2
    # distance_rigidity_matrix is d(Q/2)/dq, so dQ/dq is twice it.
    return -scaling[:, None] * 2.0 * distance_rigidity_matrix(positions, list(map(tuple, index)), dimension)


def ibvr_potential(areas_px2: np.ndarray, desired_areas_px2: np.ndarray, gains: np.ndarray | float = 1.0) -> float:
    """R^K x R^K -> R: V(e) = 1/2 sum_k kappa_k (s*_k - s_k)^2, eq. 11-12."""
    error = np.asarray(desired_areas_px2, dtype=float) - np.asarray(areas_px2, dtype=float)
    return float(0.5 * np.sum(np.asarray(gains, dtype=float) * error**2))


@dataclass(frozen=True)
class IbvrParams:
    """Per-edge gain kappa of eq. 12-13 (m / (px^2 s)), the sphere/camera model and the ambient dimension.

    Areas are in px^2, so kappa is small: with the default camera (r = 0.15 m, f = 600 px) a 20 % area error at
    2 m gives ~0.3 m/s for kappa = 1.5e-7.
    """

    gain: float = 1.5e-7
    camera: SphereCamera = SphereCamera()
    dimension: int = 3

    def __post_init__(self) -> None:
        _positive("gain", self.gain)
        if self.dimension not in (2, 3):
            raise ValueError(f"dimension must be 2 or 3: got {self.dimension!r}")


def ibvr_velocity(
    relative_positions_m: np.ndarray, areas_px2: np.ndarray, desired_areas_px2: np.ndarray, params: IbvrParams
) -> np.ndarray:
    """R^{K x 3} x R^K x R^K -> R^3: u_i = sum_j kappa s_ij^2 e_ij / (s_r f^2) z_ij / ||z_ij||, IBVR eq. 13 (sign as descent).

    e_ij = s*_ij - s_ij (eq. 11) and z_ij the neighbour's relative position (eq. 5, any consistent frame). As printed,
    eq. 13 carries a leading minus, which with e = s* - s drives an agent that is too far (e > 0) further away; the
    sign here descends V of eq. 12. Each term is the exact gradient -dV/dq_i divided by 2 ||z_ij|| (the paper drops
    that factor), so the direction per edge is the gradient's. Rows with a non-finite area are skipped; 2-D zeroes z.
    """
    z = np.asarray(relative_positions_m, dtype=float).reshape(-1, 3)
    s = np.asarray(areas_px2, dtype=float).reshape(-1)
    target = np.asarray(desired_areas_px2, dtype=float).reshape(-1)
    if not (len(z) == len(s) == len(target)):
        raise ValueError(f"need one relative position, area and desired area per neighbour: got {len(z)}, {len(s)}, {len(target)}")
    norms = np.linalg.norm(z, axis=1)
    valid = np.isfinite(s) & np.isfinite(target) & np.isfinite(norms) & (norms > 0.0)
    camera = params.camera
    weight = params.gain * s[valid] ** 2 * (target[valid] - s[valid]) / (camera.true_area_m2 * camera.focal_px**2)
    velocity_mps = np.sum(weight[:, None] * z[valid] / norms[valid, None], axis=0) if np.any(valid) else np.zeros(3)
    if params.dimension == 2:
        velocity_mps[2] = 0.0
    return velocity_mps


def ibvr_potential_gradient(positions_m: np.ndarray, neighbour_positions_m: np.ndarray, desired_areas_px2: np.ndarray,
                            params: IbvrParams) -> np.ndarray:
    """R^3 x R^{K x 3} x R^K -> R^3: exact dV/dq_i of eq. 12 with s_k from eq. 4 (reference for eq. 13)."""
    z = np.asarray(neighbour_positions_m, dtype=float) - np.asarray(positions_m, dtype=float)
    d = np.linalg.norm(z, axis=1)
    s = apparent_area_px2(d, params.camera)
    error = np.asarray(desired_areas_px2, dtype=float) - s
    # ds/dq_i = 2 s_r f^2 d^-4 z ; dV/dq_i = -kappa e ds/dq_i.
    ds_dq = 2.0 * params.camera.true_area_m2 * params.camera.focal_px**2 / d**4
    return -np.sum((params.gain * error * ds_dq)[:, None] * z, axis=0)
