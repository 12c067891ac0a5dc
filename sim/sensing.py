"""Synthetic geometric sensing from truth: noisy body-frame bearings and ranges along graph edges."""

from __future__ import annotations

import math

import numpy as np

# Below this distance a bearing is undefined and reported as NaN.
MIN_BEARING_DISTANCE_M = 1e-9


def perturb_bearings(bearings: np.ndarray, noise_rad: float, rng: np.random.Generator) -> np.ndarray:
    """(E, 3) unit bearings each rotated by an angle ~ N(0, noise_rad) about a random axis perpendicular to it.

    Rotating b by theta about a unit axis a perpendicular to b gives cos(theta) b + sin(theta) (a x b), and
    a x b is itself a uniformly random unit vector perpendicular to b, drawn here directly.
    """
    count = bearings.shape[0]
    if noise_rad == 0.0 or count == 0:
        return bearings.copy()
    angles_rad = rng.normal(0.0, noise_rad, size=count)
    random_vectors = rng.normal(size=(count, 3))
    perpendicular = random_vectors - (random_vectors * bearings).sum(axis=1, keepdims=True) * bearings
    perpendicular /= np.linalg.norm(perpendicular, axis=1, keepdims=True)
    return np.cos(angles_rad)[:, None] * bearings + np.sin(angles_rad)[:, None] * perpendicular


def relative_measurements(
    positions_m: np.ndarray,
    rotations_world_body: np.ndarray,
    edges_directed: list[tuple[int, int]],
    range_pairs: set[tuple[int, int]],
    bearing_noise_rad: float,
    range_noise_rel: float,
    rng: np.random.Generator,
) -> dict[int, list[tuple[int, np.ndarray, float]]]:
    """For every observer i: [(j, unit bearing i->j in i's body frame, range_m or nan), ...] in edge order.

    positions_m (N, 3) world, rotations_world_body (N, 3, 3) body->world. Range is measured when
    (min(i, j), max(i, j)) is in range_pairs, with multiplicative noise: d (1 + N(0, range_noise_rel)).
    Every observer 0..N-1 is a key, with an empty list when it observes nobody.
    """
    positions = np.asarray(positions_m, dtype=float)
    rotations = np.asarray(rotations_world_body, dtype=float)
    count = positions.shape[0] if positions.ndim == 2 else -1
    if positions.shape != (count, 3):
        raise ValueError(f"positions_m must have shape (N, 3): got {positions.shape}")
    if rotations.shape != (count, 3, 3):
        raise ValueError(f"rotations_world_body must have shape ({count}, 3, 3): got {rotations.shape}")
    if not (math.isfinite(bearing_noise_rad) and bearing_noise_rad >= 0.0):
        raise ValueError(f"bearing_noise_rad must be finite and >= 0: got {bearing_noise_rad}")
    if not (math.isfinite(range_noise_rel) and range_noise_rel >= 0.0):
        raise ValueError(f"range_noise_rel must be finite and >= 0: got {range_noise_rel}")
    edges = np.asarray(edges_directed, dtype=np.int64).reshape(-1, 2)
    if edges.size and (edges.min() < 0 or edges.max() >= count or np.any(edges[:, 0] == edges[:, 1])):
        bad = [(int(i), int(j)) for i, j in edges if not (0 <= i < count and 0 <= j < count and i != j)]
        raise ValueError(f"edges must join two different vehicles in 0..{count - 1}: got {bad}")

    observers, targets = edges[:, 0], edges[:, 1]
    offsets_world_m = positions[targets] - positions[observers]
    distances_m = np.linalg.norm(offsets_world_m, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        bearings_world = offsets_world_m / distances_m[:, None]
    bearings_world[distances_m < MIN_BEARING_DISTANCE_M] = np.nan
    # b_body = R_world_body^T b_world, row by row.
    bearings_body = np.einsum("eji,ej->ei", rotations[observers], bearings_world)
    bearings_body = perturb_bearings(bearings_body, bearing_noise_rad, rng)

    has_range = np.array(
        [(min(i, j), max(i, j)) in range_pairs for i, j in edges.tolist()], dtype=bool
    ).reshape(-1)
    range_noise = rng.normal(0.0, range_noise_rel, size=len(edges)) if range_noise_rel > 0.0 else 0.0
    ranges_m = np.where(has_range, distances_m * (1.0 + range_noise), np.nan)

    measurements: dict[int, list[tuple[int, np.ndarray, float]]] = {i: [] for i in range(count)}
    for edge, (i, j) in enumerate(edges.tolist()):
        measurements[i].append((j, bearings_body[edge], float(ranges_m[edge])))
    return measurements
