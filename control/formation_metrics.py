"""Formation quality from ground truth: bearing and distance errors per edge, minimum separation, scale."""

from __future__ import annotations

import numpy as np

from control.graphs import Edge


def _edge_vectors(positions_m: np.ndarray, edges: list[Edge]) -> np.ndarray:
    """(..., N, 3) positions -> (..., E, 3) edge vectors p_j - p_i; leading axes (e.g. time) pass through."""
    positions = np.asarray(positions_m, dtype=float)
    if positions.ndim < 2 or positions.shape[-1] != 3:
        raise ValueError(f"positions must be (N, 3) (with optional leading axes): got shape {positions.shape}")
    index = np.asarray(edges, dtype=int).reshape(-1, 2)
    if len(index) == 0:
        return np.zeros(positions.shape[:-2] + (0, 3))
    if index.min() < 0 or index.max() >= positions.shape[-2]:
        raise ValueError(f"edge index outside 0..{positions.shape[-2] - 1}")
    return positions[..., index[:, 1], :] - positions[..., index[:, 0], :]


def bearing_errors_deg(positions_m: np.ndarray, desired_m: np.ndarray, edges: list[Edge]) -> np.ndarray:
    """R^{N x 3} x R^{N x 3} x E -> R^{|E|}: angle (deg) between true direction p_j - p_i and desired d_j - d_i (leading axes pass)."""
    actual = _edge_vectors(positions_m, edges)
    desired = _edge_vectors(desired_m, edges)
    # atan2(|a x b|, a . b) is accurate for small angles, unlike arccos of the dot product.
    cross = np.linalg.norm(np.cross(actual, desired), axis=-1)
    dot = np.sum(actual * desired, axis=-1)
    return np.degrees(np.arctan2(cross, dot))


def gauge_yaw_rad(positions_m: np.ndarray, desired_m: np.ndarray, edges: list[Edge]) -> np.ndarray | float:
    """R^{N x 3} x R^{N x 3} x E -> R: the yaw psi about +z minimising sum ||a_e - Rz(psi) d_e||^2 over unit edge
    directions (actual a_e, desired d_e): atan2(sum (d x a)_z, sum of horizontal d . a). Leading axes pass."""
    actual = _edge_vectors(positions_m, edges)
    desired = np.broadcast_to(_edge_vectors(desired_m, edges), actual.shape)
    actual = actual / np.maximum(np.linalg.norm(actual, axis=-1, keepdims=True), 1e-12)
    desired = desired / np.maximum(np.linalg.norm(desired, axis=-1, keepdims=True), 1e-12)
    cross = np.sum(desired[..., 0] * actual[..., 1] - desired[..., 1] * actual[..., 0], axis=-1)
    dot = np.sum(desired[..., 0] * actual[..., 0] + desired[..., 1] * actual[..., 1], axis=-1)
    yaw = np.arctan2(cross, dot)
    return float(yaw) if np.ndim(yaw) == 0 else yaw


def bearing_errors_up_to_yaw_deg(positions_m: np.ndarray, desired_m: np.ndarray, edges: list[Edge]) -> np.ndarray:
    """Like bearing_errors_deg, against the desired formation turned by gauge_yaw_rad: robots that share no frame
    (only gravity) can reach the formation's shape and vertical, never its heading. Leading axes pass."""
    yaw = np.asarray(gauge_yaw_rad(positions_m, desired_m, edges), dtype=float)
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    desired = np.asarray(desired_m, dtype=float)
    turned = np.stack(np.broadcast_arrays(c * desired[..., 0] - s * desired[..., 1],
                                          s * desired[..., 0] + c * desired[..., 1], desired[..., 2]), axis=-1)
    actual = _edge_vectors(positions_m, edges)
    wanted = _edge_vectors(turned, edges)
    cross = np.linalg.norm(np.cross(actual, wanted), axis=-1)
    return np.degrees(np.arctan2(cross, np.sum(actual * wanted, axis=-1)))


def alignment_scale(positions_m: np.ndarray, desired_m: np.ndarray) -> float | np.ndarray:
    """R^{N x 3} x R^{N x 3} -> R: s minimising sum ||(p_k - p_bar) - s (d_k - d_bar)||^2 (translation + scale, no rotation).

    Leading axes of positions_m give one scale each.
    """
    actual = np.asarray(positions_m, dtype=float)
    desired = np.asarray(desired_m, dtype=float)
    actual_c = actual - actual.mean(axis=-2, keepdims=True)
    desired_c = desired - desired.mean(axis=-2, keepdims=True)
    spread = float(np.sum(desired_c * desired_c))
    if spread <= 0.0:
        return 1.0 if actual.ndim == 2 else np.ones(actual.shape[:-2])
    scale = np.maximum(np.sum(actual_c * desired_c, axis=(-2, -1)) / spread, 0.0)
    return float(scale) if actual.ndim == 2 else scale


def distance_errors_m(
    positions_m: np.ndarray, desired_m: np.ndarray, edges: list[Edge], allow_scale: bool
) -> np.ndarray:
    """R^{N x 3} x R^{N x 3} x E -> R^{|E|}: | ||p_j - p_i|| - s ||d_j - d_i|| | per edge.

    s = 1 when allow_scale is False (translation-only alignment, for laws that control scale); else
    s is the least-squares translation + scale alignment of desired onto actual (no rotation: bearings
    are in the world frame, so a rotated formation is an error).
    """
    scale = np.asarray(alignment_scale(positions_m, desired_m) if allow_scale else 1.0)
    actual = np.linalg.norm(_edge_vectors(positions_m, edges), axis=-1)
    desired = np.linalg.norm(_edge_vectors(desired_m, edges), axis=-1)
    return np.abs(actual - scale[..., None] * desired)


def min_pairwise_distance_m(positions_m: np.ndarray) -> float:
    """R^{N x 3} -> R: smallest ||p_i - p_j|| over i != j (inf for fewer than two agents).

    Each point's nearest other point from a k-d tree (scipy.spatial.cKDTree): O(N log N), where all N^2 pairs
    cost a 500-robot run's summary ~10 s over its 1,200 truth samples.
    """
    positions = np.asarray(positions_m, dtype=float)
    if positions.shape[0] < 2:
        return float("inf")
    if positions.shape[0] <= 32:  # a few robots: the pairs directly, cheaper than building a tree
        gap_m = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)
        gap_m[np.diag_indices(positions.shape[0])] = np.inf
        return float(np.min(gap_m))
    from scipy.spatial import cKDTree
    distances, _ = cKDTree(positions).query(positions, k=2)
    return float(np.min(distances[:, 1]))


def formation_scale_m(positions_m: np.ndarray) -> float | np.ndarray:
    """R^{N x 3} -> R: RMS distance of the agents to their centroid (the scale alpha of the shape decomposition)."""
    positions = np.asarray(positions_m, dtype=float)
    centred = positions - positions.mean(axis=-2, keepdims=True)
    scale = np.sqrt(np.mean(np.sum(centred * centred, axis=-1), axis=-1))
    return float(scale) if positions.ndim == 2 else scale
