"""Proximity sensing from truth: body-frame bearing and range to every vehicle within a radius, graph or not."""

from __future__ import annotations

import math

import numpy as np

from sim.sensing import MIN_BEARING_DISTANCE_M, perturb_bearings


def proximity_pairs(positions_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(observers, targets): every ordered pair (i, j), i != j, with ||p_j - p_i|| <= radius_m, sorted by observer
    then target; a k-d tree's fixed-radius search (scipy cKDTree.query_pairs), O(N log N + pairs) rather than O(N^2)."""
    positions = np.asarray(positions_m, dtype=float)
    if radius_m <= 0.0 or len(positions) < 2:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    from scipy.spatial import cKDTree  # here: a run that senses no proximity never pays its import (test_import_cost)
    pairs = cKDTree(positions).query_pairs(radius_m, output_type="ndarray").astype(np.int64).reshape(-1, 2)
    observers = np.concatenate([pairs[:, 0], pairs[:, 1]])
    targets = np.concatenate([pairs[:, 1], pairs[:, 0]])
    order = np.lexsort((targets, observers))
    return observers[order], targets[order]


def proximity_rows(
    positions_m: np.ndarray,
    rotations_world_body: np.ndarray,
    radius_m: float,
    bearing_noise_rad: float,
    range_noise_rel: float,
    rng: np.random.Generator,
) -> list[list[tuple[int, list[float], float]]]:
    """Row i: [(j, [bx, by, bz] unit bearing i->j in i's body frame, range_m), ...] for every vehicle j within
    radius_m of i (a ring of cameras, a lidar, UWB: what a robot senses around it whatever the formation graph is).

    positions_m (N, 3) world, rotations_world_body (N, 3, 3) body->world. The noise model is the graph sensing's
    (sim.sensing.relative_measurements): each bearing turned by N(0, bearing_noise_rad) about a random perpendicular
    axis, each range d (1 + N(0, range_noise_rel)), drawn from `rng` (pass a generator of its own: the graph
    measurements' draws stay as they were). Two vehicles closer than MIN_BEARING_DISTANCE_M have no bearing and
    are left out. radius_m <= 0: nobody is sensed (rows of empty lists).
    """
    positions = np.asarray(positions_m, dtype=float)
    count = positions.shape[0] if positions.ndim == 2 else -1
    if positions.shape != (count, 3):
        raise ValueError(f"positions_m must have shape (N, 3): got {positions.shape}")
    rotations = np.asarray(rotations_world_body, dtype=float)
    if rotations.shape != (count, 3, 3):
        raise ValueError(f"rotations_world_body must have shape ({count}, 3, 3): got {rotations.shape}")
    if not math.isfinite(radius_m):
        raise ValueError(f"radius_m must be finite: got {radius_m}")
    observers, targets = proximity_pairs(positions, radius_m)
    offsets_world_m = positions[targets] - positions[observers]
    distances_m = np.linalg.norm(offsets_world_m, axis=1)
    apart = distances_m >= MIN_BEARING_DISTANCE_M
    observers, targets, offsets_world_m, distances_m = (observers[apart], targets[apart], offsets_world_m[apart],
                                                        distances_m[apart])
    bearings_world = offsets_world_m / distances_m[:, None]
    bearings_body = np.einsum("eji,ej->ei", rotations[observers], bearings_world)  # R_world_body^T b_world
    bearings_body = perturb_bearings(bearings_body, bearing_noise_rad, rng)
    if range_noise_rel > 0.0 and len(distances_m):
        distances_m = distances_m * (1.0 + rng.normal(0.0, range_noise_rel, size=len(distances_m)))
        distances_m = np.abs(distances_m)  # a range is never negative, whatever the draw
    entries = list(zip(targets.tolist(), bearings_body.tolist(), distances_m.tolist()))
    ends = np.cumsum(np.bincount(observers, minlength=count)).tolist()
    starts = [0, *ends[:-1]]
    return [entries[start:end] for start, end in zip(starts, ends)]
