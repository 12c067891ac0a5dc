"""Synthetic geometric sensing from truth: noisy body-frame bearings and ranges along graph edges."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Below this distance a bearing is undefined and reported as NaN.
MIN_BEARING_DISTANCE_M = 1e-9
# Edge plans kept for this many distinct edge lists (a world has one; tests make a few).
EDGE_PLAN_CACHE_SIZE = 8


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
    perpendicular = random_vectors - _row_sums(random_vectors * bearings)[:, None] * bearings
    perpendicular /= np.sqrt(_row_sums(perpendicular * perpendicular))[:, None]
    return np.cos(angles_rad)[:, None] * bearings + np.sin(angles_rad)[:, None] * perpendicular


def _row_sums(rows: np.ndarray) -> np.ndarray:
    """(E,) sums of the three columns of an (E, 3) array, added left to right as .sum(axis=1) does, but faster."""
    return (rows[:, 0] + rows[:, 1]) + rows[:, 2]


@dataclass(frozen=True)
class _EdgePlan:
    """What depends only on the edge list and range pairs: index arrays, range mask, grouping by observer."""

    count: int
    edges_object: object  # the caller's edge list, held so its id is not reused while cached
    edges_snapshot: list | None  # shallow copy (of immutable tuples) to detect a mutated list; None: not cached
    range_pairs_object: object
    range_pairs_snapshot: frozenset | None
    observers: np.ndarray  # (E,) int64
    targets: np.ndarray  # (E,) int64
    has_range: np.ndarray  # (E,) bool
    order: np.ndarray | None  # stable sort of the edges by observer; None when already grouped
    targets_grouped: list[int]  # targets in grouped order, as Python ints
    group_bounds: list[tuple[int, int]]  # per observer: [start, end) in grouped order

    def serves(self, edges_directed: object, range_pairs: object, count: int) -> bool:
        """Whether this plan was made for these (unchanged) edges and range pairs and this vehicle count."""
        if self.edges_snapshot is None or self.edges_object is not edges_directed or self.count != count:
            return False
        if self.edges_snapshot != edges_directed:  # same tuple objects: compared by identity, about 1 us
            return False
        if range_pairs is self.range_pairs_object and isinstance(range_pairs, frozenset):
            return True
        return range_pairs == self.range_pairs_snapshot


_EDGE_PLANS: dict[int, _EdgePlan] = {}


def _make_edge_plan(edges_directed: object, range_pairs: object, count: int) -> _EdgePlan:
    """Validate the edges against `count` and precompute everything that does not depend on the positions."""
    edges = np.asarray(edges_directed, dtype=np.int64).reshape(-1, 2)
    if edges.size and (edges.min() < 0 or edges.max() >= count or np.any(edges[:, 0] == edges[:, 1])):
        bad = [(int(i), int(j)) for i, j in edges if not (0 <= i < count and 0 <= j < count and i != j)]
        raise ValueError(f"edges must join two different vehicles in 0..{count - 1}: got {bad}")
    observers, targets = edges[:, 0], edges[:, 1]
    has_range = np.array(
        [(min(i, j), max(i, j)) in range_pairs for i, j in edges.tolist()], dtype=bool
    ).reshape(-1)
    grouped = bool(np.all(observers[1:] >= observers[:-1]))
    order = None if grouped else np.argsort(observers, kind="stable")
    per_observer = np.bincount(observers, minlength=count)
    ends = np.cumsum(per_observer)
    starts = ends - per_observer
    cacheable = (
        isinstance(edges_directed, (list, tuple))
        and all(type(edge) is tuple for edge in edges_directed)
        and isinstance(range_pairs, (set, frozenset))
    )
    return _EdgePlan(
        count=count,
        edges_object=edges_directed,
        edges_snapshot=list(edges_directed) if cacheable else None,
        range_pairs_object=range_pairs,
        range_pairs_snapshot=frozenset(range_pairs) if cacheable else None,
        observers=observers,
        targets=targets,
        has_range=has_range,
        order=order,
        targets_grouped=(targets if order is None else targets[order]).tolist(),
        group_bounds=list(zip(starts.tolist(), ends.tolist())),
    )


def _edge_plan(edges_directed: object, range_pairs: object, count: int) -> _EdgePlan:
    """The cached plan for these edges and range pairs, made (and validated) on first use or after a change."""
    plan = _EDGE_PLANS.get(id(edges_directed))
    if plan is not None and plan.serves(edges_directed, range_pairs, count):
        return plan
    plan = _make_edge_plan(edges_directed, range_pairs, count)
    if plan.edges_snapshot is not None:
        _EDGE_PLANS.pop(id(edges_directed), None)
        while len(_EDGE_PLANS) >= EDGE_PLAN_CACHE_SIZE:
            del _EDGE_PLANS[next(iter(_EDGE_PLANS))]
        _EDGE_PLANS[id(edges_directed)] = plan
    return plan


def _measure(
    positions_m: np.ndarray,
    rotations_world_body: np.ndarray,
    edges_directed: list[tuple[int, int]],
    range_pairs: set[tuple[int, int]],
    bearing_noise_rad: float,
    range_noise_rel: float,
    rng: np.random.Generator,
) -> tuple[_EdgePlan, np.ndarray, np.ndarray]:
    """The edge plan, (E, 3) noisy body-frame bearings and (E,) ranges (nan where not ranged), in edge order."""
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
    plan = _edge_plan(edges_directed, range_pairs, count)

    observers, targets = plan.observers, plan.targets
    # np.take gathers rows as positions[targets] does, a few times faster.
    offsets_world_m = np.take(positions, targets, axis=0) - np.take(positions, observers, axis=0)
    distances_m = np.sqrt(_row_sums(offsets_world_m * offsets_world_m))  # np.linalg.norm(axis=1), bit for bit
    with np.errstate(invalid="ignore", divide="ignore"):
        bearings_world = offsets_world_m / distances_m[:, None]
    bearings_world[distances_m < MIN_BEARING_DISTANCE_M] = np.nan
    # b_body = R_world_body^T b_world, row by row.
    bearings_body = np.einsum("eji,ej->ei", np.take(rotations, observers, axis=0), bearings_world)
    bearings_body = perturb_bearings(bearings_body, bearing_noise_rad, rng)

    range_noise = rng.normal(0.0, range_noise_rel, size=len(observers)) if range_noise_rel > 0.0 else 0.0
    ranges_m = np.where(plan.has_range, distances_m * (1.0 + range_noise), np.nan)
    return plan, bearings_body, ranges_m


def _grouped(plan: _EdgePlan, bearings: list, ranges_m: list[float]) -> list[list[tuple]]:
    """Per observer 0..N-1: [(j, bearing, range), ...] in edge order, from per-edge sequences in grouped order."""
    entries = list(zip(plan.targets_grouped, bearings, ranges_m))
    return [entries[start:end] for start, end in plan.group_bounds]


def relative_measurement_rows(
    positions_m: np.ndarray,
    rotations_world_body: np.ndarray,
    edges_directed: list[tuple[int, int]],
    range_pairs: set[tuple[int, int]],
    bearing_noise_rad: float,
    range_noise_rel: float,
    rng: np.random.Generator,
) -> list[list[tuple[int, list[float], float]]]:
    """`relative_measurements` as Python values for publishing: row i is [(j, [bx, by, bz], range_m or nan), ...].

    Same values and the same RNG draws as `relative_measurements`; indexed by observer 0..N-1. What depends
    only on the edges and range pairs is computed once per edge list (pass the same list and, best, a
    frozenset of range pairs every step); the per-step work is numpy plus one tolist() per array.
    """
    plan, bearings_body, ranges_m = _measure(
        positions_m, rotations_world_body, edges_directed, range_pairs, bearing_noise_rad, range_noise_rel, rng
    )
    if plan.order is not None:
        bearings_body, ranges_m = bearings_body[plan.order], ranges_m[plan.order]
    return _grouped(plan, bearings_body.tolist(), ranges_m.tolist())


def relative_measurement_arrays(
    positions_m: np.ndarray,
    rotations_world_body: np.ndarray,
    edges_directed: list[tuple[int, int]],
    range_pairs: set[tuple[int, int]],
    bearing_noise_rad: float,
    range_noise_rel: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """`relative_measurement_rows` as arrays: the (E, 3) bearings and (E,) ranges (nan where not ranged) of every
    row, observer 0 first and each observer's rows in edge order (`measured_neighbours` names their targets).

    Same values and the same RNG draws as `relative_measurement_rows`, without a Python object per row.
    """
    plan, bearings_body, ranges_m = _measure(
        positions_m, rotations_world_body, edges_directed, range_pairs, bearing_noise_rad, range_noise_rel, rng
    )
    if plan.order is not None:
        bearings_body, ranges_m = bearings_body[plan.order], ranges_m[plan.order]
    return bearings_body, ranges_m


def measured_neighbours(edges_directed: list[tuple[int, int]], count: int) -> list[list[int]]:
    """Per observer 0..count-1: the vehicles it measures, in the order of its rows (its edges' order)."""
    plan = _make_edge_plan(edges_directed, frozenset(), count)
    return [plan.targets_grouped[start:end] for start, end in plan.group_bounds]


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
    plan, bearings_body, ranges_m = _measure(
        positions_m, rotations_world_body, edges_directed, range_pairs, bearing_noise_rad, range_noise_rel, rng
    )
    if plan.order is not None:
        bearings_body, ranges_m = bearings_body[plan.order], ranges_m[plan.order]
    return dict(enumerate(_grouped(plan, list(bearings_body), ranges_m.tolist())))
