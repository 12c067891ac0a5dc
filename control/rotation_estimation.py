"""Distributed rotation estimation from relative rotations (Tron eq. 13-15) and its gauge-aligned error."""

from __future__ import annotations

import numpy as np

from control.distributed_gradient import minimise
from control.pairwise_costs import RotationCost
from control.reshaping import Reshaping
from control.so3 import geodesic_distance, project_to_so3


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
