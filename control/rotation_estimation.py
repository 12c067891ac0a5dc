"""Distributed rotation estimation from relative rotations (Tron eq. 13-15) and its gauge-aligned error."""

from __future__ import annotations

import numpy as np

from control.distributed_gradient import minimise
from control.pairwise_costs import RotationCost
from control.reshaping import Reshaping
from control.so3 import exp_so3, geodesic_distance, project_to_so3, rotation_z


def relative_rotations(rotations: np.ndarray, directed: np.ndarray) -> np.ndarray:
    """SO(3)^N x directed E -> SO(3)^E: R_ij = R_i R_j^T, Tron eq. 2."""
    return rotations[directed[:, 0]] @ np.swapaxes(rotations[directed[:, 1]], -1, -2)


def estimate_rotations(
    directed: np.ndarray,
    measured_relative: np.ndarray,
    initial: np.ndarray,
    *,
    reshaping: Reshaping | None = None,
    gain: float = 1.0,
    dt: float = 0.1,
    iterations: int = 500,
) -> tuple[np.ndarray, np.ndarray]:
    """(E, R~_ij, R(0)) -> (R, phi history): Riemannian gradient descent (eq. 7) on phi_ij = f_R(d(R_i R_j^T, R~_ij)) (eq. 13, 15)."""
    cost = RotationCost(np.asarray(measured_relative, dtype=float), reshaping or Reshaping("tron", 2.0))
    rotations, _, history = minimise(cost, initial, None, directed, gain=gain, dt=dt, iterations=iterations)
    return project_to_so3(rotations), history


def in_convergence_set(rotations: np.ndarray, measured_relative: np.ndarray, directed: np.ndarray) -> bool:
    """SO(3)^N -> bool: every d(R_i R_j^T, R~_ij) < pi / 2, the set X of Tron eq. 14."""
    return bool(np.all(geodesic_distance(relative_rotations(rotations, directed), measured_relative) < np.pi / 2))


def rotation_errors_rad(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """SO(3)^N x SO(3)^N -> R^N: d(R_i, R*_i G) after the best global gauge G = proj(sum R*_i^T R_i) (R_i -> R_i G keeps R_ij)."""
    gauge = project_to_so3(np.sum(np.swapaxes(truth, -1, -2) @ estimate, axis=0))
    return geodesic_distance(estimate, truth @ gauge)


def relative_yaw_from_mutual_bearings(bearing_ij_levelled: np.ndarray, bearing_ji_levelled: np.ndarray,
                                      min_horizontal: float = 1e-2) -> np.ndarray | None:
    """S^2 x S^2 -> SO(3) or None: R~_ij = R_i R_j^T = Rz(theta_ij - theta_ji - pi), Tron Fig. 6.

    t_ij is i's bearing to j in i's levelled frame (third axis along gravity), t_ji j's bearing to i in j's; as
    t_ij = -R_ij t_ji (eq. 2-3) and R_ij is a yaw, R_ij turns the horizontal direction of -t_ji onto that of t_ij.
    None when either bearing is too close to vertical (robots above each other: no yaw is observable).
    """
    a = np.asarray(bearing_ij_levelled, dtype=float)
    b = -np.asarray(bearing_ji_levelled, dtype=float)
    if np.hypot(a[0], a[1]) < min_horizontal or np.hypot(b[0], b[1]) < min_horizontal:
        return None
    return rotation_z(np.arctan2(a[1], a[0]) - np.arctan2(b[1], b[0]))


def rotation_node_step(rotation: np.ndarray, neighbour_rotations: np.ndarray, measured_relative: np.ndarray,
                       *, reshaping: Reshaping, gain: float, dt: float) -> np.ndarray:
    """SO(3) x SO(3)^k x SO(3)^k -> SO(3): node i's Euler step of Tron eq. 7 on eq. 13, R_i exp(-dt k hat(g_i)).

    g_i = sum_j grad_{R_i} phi_ij + grad_{R_i} phi_ji with phi_ji taken at R~_ji = R~_ij^T (the same two bearings
    give both), so g_i = 2 sum_j grad_{R_i} phi_ij; neighbour_rotations are the R_j they shared. The result is
    projected back onto SO(3) against round-off.
    """
    neighbours = np.asarray(neighbour_rotations, dtype=float).reshape(-1, 3, 3)
    if len(neighbours) == 0:
        return np.asarray(rotation, dtype=float)
    own = np.broadcast_to(np.asarray(rotation, dtype=float), neighbours.shape)
    terms = RotationCost(np.asarray(measured_relative, dtype=float).reshape(-1, 3, 3), reshaping).terms(own, neighbours)
    gradient = 2.0 * terms.grad_i.sum(axis=0)
    return project_to_so3(np.asarray(rotation, dtype=float) @ exp_so3(-dt * gain * gradient))
