"""Bearing-only (and bearing+distance) localization: distributed (Tron eq. 16, 17, 22), centralized baseline, Procrustes alignment."""

from __future__ import annotations

import numpy as np

from control.distributed_gradient import minimise
from control.pairwise_costs import BearingLocalizationCost
from control.reshaping import Reshaping


def measure_bearings(positions_m: np.ndarray, rotations: np.ndarray, directed: np.ndarray) -> np.ndarray:
    """R^{N x 3} x SO(3)^N x directed E -> S^2 per edge: t_ij = R_i (T_j - T_i) / ||T_j - T_i||, Tron eq. 3."""
    offset = positions_m[directed[:, 1]] - positions_m[directed[:, 0]]
    direction = offset / np.linalg.norm(offset, axis=1, keepdims=True)
    return np.einsum("eij,ej->ei", rotations[directed[:, 0]], direction)


def distributed_bearing_localization(
    directed: np.ndarray,
    rotations: np.ndarray,
    measured_bearings: np.ndarray,
    initial_m: np.ndarray,
    *,
    measured_distances_m: np.ndarray | None = None,
    reshaping: Reshaping | None = None,
    gain: float = 1.0,
    dt: float = 0.05,
    iterations: int = 2000,
    initial_scale: float = 10.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(E, R_i, t~_ij, T(0)) -> (T, lambda, phi history): eq. 7-8 on eq. 16 (+ 22), lambda_ij >= 1 projected on unranged edges (eq. 17).

    The start is made consistent: T(0) is scaled so its shortest edge is initial_scale and
    lambda_ij(0) = ||T_j(0) - T_i(0)||. With f_T = x^2 the unconstrained flow is linear, so a large start
    keeps lambda >= 1 inactive and converges linearly; starting at lambda = 1 is also valid but the active
    constraints leave a near-zero curvature along the scale direction and need ~100x more iterations.
    """
    cost = BearingLocalizationCost(
        rotations[directed[:, 0]], measured_bearings, reshaping or Reshaping(), measured_distances_m
    )
    initial = np.asarray(initial_m, dtype=float)
    lengths = np.linalg.norm(initial[directed[:, 1]] - initial[directed[:, 0]], axis=1)
    if np.min(lengths) <= 1e-12:
        raise ValueError("initial_m has coincident agents on an edge")
    if measured_distances_m is None or not np.any(np.isfinite(measured_distances_m)):
        factor = initial_scale / np.min(lengths)
        initial, lengths = initial * factor, lengths * factor
    return minimise(
        cost, initial, lengths, directed, gain=gain, dt=dt, iterations=iterations, y_constrained=~cost.ranged()
    )


def centralized_bearing_localization(
    directed: np.ndarray,
    world_bearings: np.ndarray,
    count: int,
    measured_distances_m: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(E, R_i^T t~_ij, N) -> (T, lambda): global minimiser of sum ||T_j - T_i - lambda_ij b_ij||^2 (+ (lambda - lambda~)^2), lambda >= 1.

    A bounded linear least-squares problem (scipy lsq_linear) over all measurements at once, T_0 fixed at 0;
    the optimum of the same cost the distributed algorithm descends, with f_T = f_D = x^2.
    """
    edges = len(directed)
    ranged = np.zeros(edges, dtype=bool) if measured_distances_m is None else np.isfinite(measured_distances_m)
    unknowns = 3 * (count - 1) + edges
    rows = 3 * edges + int(np.sum(ranged))
    matrix = np.zeros((rows, unknowns))
    target = np.zeros(rows)
    for k, (i, j) in enumerate(directed):
        for axis in range(3):
            row = 3 * k + axis
            if j > 0:
                matrix[row, 3 * (j - 1) + axis] += 1.0
            if i > 0:
                matrix[row, 3 * (i - 1) + axis] -= 1.0
            matrix[row, 3 * (count - 1) + k] = -world_bearings[k, axis]
    for row, k in enumerate(np.flatnonzero(ranged), start=3 * edges):
        matrix[row, 3 * (count - 1) + k] = 1.0
        target[row] = measured_distances_m[k]
    lower = np.full(unknowns, -np.inf)
    lower[3 * (count - 1) :] = np.where(ranged, -np.inf, 1.0)
    from scipy.optimize import lsq_linear  # the centralized baseline only: scipy.optimize takes ~0.2 s to import

    solution = lsq_linear(matrix, target, bounds=(lower, np.full(unknowns, np.inf)), tol=1e-12, lsmr_tol="auto", max_iter=5000)
    positions = np.zeros((count, 3))
    positions[1:] = solution.x[: 3 * (count - 1)].reshape(count - 1, 3)
    return positions, solution.x[3 * (count - 1) :]


def similarity_align(estimate_m: np.ndarray, truth_m: np.ndarray, allow_rotation: bool = True,
                     allow_scale: bool = True) -> np.ndarray:
    """R^{N x 3} x R^{N x 3} -> R^{N x 3}: s R x + t closest to truth in least squares (Umeyama; R = I, s = 1 when
    not allowed: without scale, the best rigid motion)."""
    estimate = np.asarray(estimate_m, dtype=float)
    truth = np.asarray(truth_m, dtype=float)
    estimate_c = estimate - estimate.mean(axis=0)
    truth_c = truth - truth.mean(axis=0)
    rotation = np.eye(3)
    if allow_rotation:
        u, _, vt = np.linalg.svd(truth_c.T @ estimate_c)
        correction = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
        rotation = u @ correction @ vt
    rotated = estimate_c @ rotation.T
    spread = float(np.sum(rotated * rotated))
    scale = float(np.sum(rotated * truth_c)) / spread if spread > 0 and allow_scale else 1.0
    return scale * rotated + truth.mean(axis=0)


def localization_rmse_m(estimate_m: np.ndarray, truth_m: np.ndarray, allow_rotation: bool = True) -> float:
    """R^{N x 3} x R^{N x 3} -> R: RMS position error after similarity alignment (scale is unobservable from bearings)."""
    aligned = similarity_align(estimate_m, truth_m, allow_rotation)
    return float(np.sqrt(np.mean(np.sum((aligned - truth_m) ** 2, axis=1))))


def localization_node_step(
    position_m: np.ndarray,
    distances: np.ndarray,
    neighbour_positions_m: np.ndarray,
    bearings_ij: np.ndarray,
    bearings_ji: np.ndarray,
    distances_ji: np.ndarray,
    measured_distances_m: np.ndarray,
    *,
    gain: float,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(T_i, lambda_ij, T_j, t_ij, t_ji, lambda_ji, lambda~_ij) -> (T_i+, lambda_ij+): node i's Euler step of eq. 7-8.

    Tron eq. 16 (+ eq. 22 where lambda~_ij is finite) with f_T = f_D = x^2, bearings already in the common frame
    (R_i^T t~_ij). T_i descends grad phi_ij + grad phi_ji (eq. 7); phi_ji needs j's t_ji and lambda_ji from its share
    and counts only where both are known (finite). lambda_ij descends grad phi_ij (eq. 8), then is projected onto
    lambda_ij >= 1 on unranged edges (eq. 17).
    """
    own = np.asarray(position_m, dtype=float)
    others = np.asarray(neighbour_positions_m, dtype=float).reshape(-1, 3)
    if len(others) == 0:
        return own, np.asarray(distances, dtype=float)
    measured = np.asarray(measured_distances_m, dtype=float)
    identity = np.broadcast_to(np.eye(3), (len(others), 3, 3))
    mine = BearingLocalizationCost(identity, np.asarray(bearings_ij, dtype=float), Reshaping(), measured)
    terms = mine.terms(np.broadcast_to(own, others.shape), others, np.asarray(distances, dtype=float))
    gradient = terms.grad_i.sum(axis=0)
    back = np.asarray(bearings_ji, dtype=float).reshape(-1, 3)
    lambda_ji = np.asarray(distances_ji, dtype=float)
    known = np.isfinite(back).all(axis=1) & np.isfinite(lambda_ji)
    if np.any(known):
        theirs = BearingLocalizationCost(identity[known], back[known], Reshaping())
        gradient = gradient + theirs.terms(others[known], np.broadcast_to(own, others[known].shape),
                                           lambda_ji[known]).grad_j.sum(axis=0)
    position = own - dt * gain * gradient
    updated = np.asarray(distances, dtype=float) - dt * gain * terms.grad_y
    return position, np.where(np.isfinite(measured), updated, np.maximum(updated, 1.0))
