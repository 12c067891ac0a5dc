"""Per-agent bearing-only and bearing+distance formation control laws (Tron eq. 7, 18-20, 23)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PLANAR_BEARING_MIN_NORM = 1e-9


def _check_gain(name: str, value: float) -> None:
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be > 0: got {value!r}")


def _check_dimension(dimension: int) -> None:
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3: got {dimension!r}")


@dataclass(frozen=True)
class BearingFormationParams:
    """gain k of eq. 7 (1/s) and ambient dimension d (2: xy plane, z held; 3: full)."""

    gain: float = 1.0
    dimension: int = 3

    def __post_init__(self) -> None:
        _check_gain("gain", self.gain)
        _check_dimension(self.dimension)


@dataclass(frozen=True)
class BearingDistanceParams:
    """gain k of eq. 7 (1/s), weight w of f_D(x) = w x^2 in eq. 23 (1/m), dimension d."""

    gain: float = 1.0
    distance_gain: float = 1.0
    dimension: int = 3

    def __post_init__(self) -> None:
        _check_gain("gain", self.gain)
        _check_gain("distance_gain", self.distance_gain)
        _check_dimension(self.dimension)


def _unit_rows(vectors: np.ndarray, dimension: int, name: str, count: int | None = None) -> np.ndarray:
    """Rows as unit vectors in R^3 (projected to the xy plane in 2-D); unusable rows become NaN."""
    rows = np.array(vectors, dtype=float).reshape(-1, 3) if np.size(vectors) else np.zeros((0, 3))
    if count is not None and rows.shape[0] != count:
        raise ValueError(f"{name} must have {count} rows of 3: got shape {np.shape(vectors)}")
    if dimension == 2:
        rows[:, 2] = 0.0
    with np.errstate(invalid="ignore", over="ignore"):
        norms = np.sqrt(np.einsum("ij,ij->i", rows, rows))  # per-tick hot path: cheaper than linalg.norm
        usable = np.isfinite(norms) & (norms >= PLANAR_BEARING_MIN_NORM)
    if usable.all():
        rows /= norms[:, None]
        return rows
    rows[~usable] = np.nan
    rows[usable] /= norms[usable, None]
    return rows


def _planar_fraction(vectors: np.ndarray, dimension: int) -> np.ndarray:
    """Length of the in-plane part of each measured bearing (1 in 3-D): converts a 3-D range to the plane."""
    rows = np.asarray(vectors, dtype=float).reshape(-1, 3)
    if dimension == 3:
        return np.ones(rows.shape[0])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.linalg.norm(rows[:, :2], axis=1) / np.linalg.norm(rows, axis=1)


def _inputs(bearings_world, desired_bearings_world, mutual_bearings_world, dimension):
    measured = _unit_rows(bearings_world, dimension, "bearings_world")
    count = measured.shape[0]
    desired = _unit_rows(desired_bearings_world, dimension, "desired_bearings_world", count)
    if mutual_bearings_world is None:
        mutual = np.full((count, 3), np.nan)
    else:
        mutual = _unit_rows(mutual_bearings_world, dimension, "mutual_bearings_world", count)
    valid = np.all(np.isfinite(measured), axis=1) & np.all(np.isfinite(desired), axis=1)
    has_mutual = valid & np.all(np.isfinite(mutual), axis=1)
    return measured, desired, mutual, valid, has_mutual


def bearing_gradient_own(measured: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """R^{K x 3} x R^{K x 3} -> R^{K x 3}: Tron eq. 20, grad_{T_i} phi_ij = -f_C(c) t~ - f_C'(c)(I - t~ t~^T) t, f_C = 1 - c."""
    c = np.sum(measured * desired, axis=1, keepdims=True)
    f_c, f_c_prime = 1.0 - c, -1.0
    tangent = desired - c * measured
    return -f_c * measured - f_c_prime * tangent


def bearing_gradient_mutual(mutual: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """R^{K x 3} x R^{K x 3} -> R^{K x 3}: grad_{T_i} phi_ji from j's bearing t~_ji and t_ji = -t_ij (eq. 20, other endpoint)."""
    return -bearing_gradient_own(mutual, -desired)


def bearing_formation_velocity(
    bearings_world: np.ndarray,
    desired_bearings_world: np.ndarray,
    mutual_bearings_world: np.ndarray | None,
    params: BearingFormationParams,
) -> np.ndarray:
    """R^{K x 3} x R^{K x 3} x R^{K x 3} -> R^3: Tron eq. 7 with eq. 18-20, f_C(c) = 1 - c.

    v_i = -k sum_j (grad_{T_i} phi_ij + grad_{T_i} phi_ji). Row k of bearings_world is the measured
    unit bearing t~_ij (world frame) to the k-th neighbour j, desired_bearings_world[k] the desired
    t_ij, mutual_bearings_world[k] neighbour j's measured t~_ji (NaN row or None when not shared:
    the own term is then used twice, equal in the noiseless case). With f_C = 1 - c each term is
    t_ij - t~_ij. Rows with a NaN bearing are skipped. In 2-D bearings are projected to the xy
    plane first and the z component of the velocity is 0.

    Row by row in floats (a live agent's per-tick call, a handful of rows); equal to
    `bearing_formation_velocity_reference` (numpy) to rounding, which tests check.
    """
    planar = params.dimension == 2
    measured = _float_rows(bearings_world, "bearings_world")
    count = len(measured)
    desired = _float_rows(desired_bearings_world, "desired_bearings_world", count)
    mutual = (_float_rows(mutual_bearings_world, "mutual_bearings_world", count)
              if mutual_bearings_world is not None else [None] * count)
    units = [_unit(row, planar) for row in desired]
    return np.array(bearing_velocity_rows(measured, units, mutual, params.gain, planar))


def bearing_velocity_rows(measured: list, desired_units: list, mutual: list, gain: float,
                          planar: bool) -> tuple[float, float, float]:
    """Tron eq. 7 with eq. 18-20, f_C(c) = 1 - c, on rows already in floats: the kernel of
    `bearing_formation_velocity`, for a caller (the agent's tick) that builds its rows itself.

    measured[k]: 3 floats, t~_ij (world frame; NaN rows skipped); desired_units[k]: the desired t_ij as a
    unit vector (z = 0 in 2-D) or None to skip the row; mutual[k]: j's t~_ji as 3 floats or None (the own
    term is then used twice). Returns v_i = -k sum_j (grad_{T_i} phi_ij + grad_{T_i} phi_ji) as 3 floats.
    """
    # Performance optimization: `_unit` and `_gradient_own` written out in the loop, the same operations in the same
    # order (bit for bit: tests/control/test_bearing_formation.py checks it against them); a 500-robot process
    # runs this 10,000 times a second and the calls were a fifth of it.
    sqrt, inf, min_norm = math.sqrt, math.inf, PLANAR_BEARING_MIN_NORM
    vx = vy = vz = 0.0
    for row_m, d, row_u in zip(measured, desired_units, mutual):
        x, y, z = row_m[0], row_m[1], 0.0 if planar else row_m[2]
        norm = sqrt(x * x + y * y + z * z)
        if not (norm >= min_norm and norm < inf) or d is None:
            continue
        m0, m1, m2 = x / norm, y / norm, z / norm
        d0, d1, d2 = d
        c = m0 * d0 + m1 * d1 + m2 * d2
        f_c = 1.0 - c
        o0, o1, o2 = -f_c * m0 + (d0 - c * m0), -f_c * m1 + (d1 - c * m1), -f_c * m2 + (d2 - c * m2)
        t0, t1, t2 = o0, o1, o2  # the mutual term: the own one again when j's bearing is not shared
        if row_u is not None:
            x, y, z = row_u[0], row_u[1], 0.0 if planar else row_u[2]
            norm = sqrt(x * x + y * y + z * z)
            if norm >= min_norm and norm < inf:
                u0, u1, u2 = x / norm, y / norm, z / norm
                e0, e1, e2 = -d0, -d1, -d2
                c = u0 * e0 + u1 * e1 + u2 * e2
                f_c = 1.0 - c
                t0 = -(-f_c * u0 + (e0 - c * u0))
                t1 = -(-f_c * u1 + (e1 - c * u1))
                t2 = -(-f_c * u2 + (e2 - c * u2))
        vx += o0 + t0
        vy += o1 + t1
        vz += o2 + t2
    k = -gain
    return (k * vx, k * vy, 0.0 if planar else k * vz)


def _float_rows(vectors, name: str, count: int | None = None) -> list:
    """Rows of 3 floats as Python lists (any array-like of K x 3; a list of 3-tuples of floats is taken as it is)."""
    if isinstance(vectors, list) and all(type(row) is tuple and len(row) == 3 for row in vectors):
        rows = vectors
    else:
        rows = np.asarray(vectors, dtype=float).reshape(-1, 3).tolist() if np.size(vectors) else []
    if count is not None and len(rows) != count:
        raise ValueError(f"{name} must have {count} rows of 3: got shape {np.shape(vectors)}")
    return rows


def unit_row(row, planar: bool) -> tuple[float, float, float] | None:
    """A desired bearing as `bearing_velocity_rows` takes it: unit, z dropped in 2-D, None when unusable."""
    return _unit(row, planar)


def _unit(row, planar: bool) -> tuple[float, float, float] | None:
    """A row as a unit vector (z dropped in 2-D), or None when it is unusable (NaN, inf or ~0)."""
    x, y, z = row[0], row[1], 0.0 if planar else row[2]
    norm = math.sqrt(x * x + y * y + z * z)
    if not (norm >= PLANAR_BEARING_MIN_NORM and norm < math.inf):
        return None
    return (x / norm, y / norm, z / norm)


def _gradient_own(m: tuple, d: tuple) -> tuple[float, float, float]:
    """One row of bearing_gradient_own: -f_C(c) t~ - f_C'(c)(t - c t~), f_C = 1 - c."""
    c = m[0] * d[0] + m[1] * d[1] + m[2] * d[2]
    f_c = 1.0 - c
    return (-f_c * m[0] + (d[0] - c * m[0]), -f_c * m[1] + (d[1] - c * m[1]), -f_c * m[2] + (d[2] - c * m[2]))


def bearing_formation_velocity_reference(
    bearings_world: np.ndarray,
    desired_bearings_world: np.ndarray,
    mutual_bearings_world: np.ndarray | None,
    params: BearingFormationParams,
) -> np.ndarray:
    """R^{K x 3} x R^{K x 3} x R^{K x 3} -> R^3: Tron eq. 7 with eq. 18-20, f_C(c) = 1 - c (numpy, any K).

    The plain vectorised statement of the law; `bearing_formation_velocity` computes the same per row
    in floats, which for the few neighbours of a live agent costs a tenth of the numpy calls.

    v_i = -k sum_j (grad_{T_i} phi_ij + grad_{T_i} phi_ji). Row k of bearings_world is the measured
    unit bearing t~_ij (world frame) to the k-th neighbour j, desired_bearings_world[k] the desired
    t_ij, mutual_bearings_world[k] neighbour j's measured t~_ji (NaN row or None when not shared:
    the own term is then used twice, equal in the noiseless case). With f_C = 1 - c each term is
    t_ij - t~_ij. Rows with a NaN bearing are skipped. In 2-D bearings are projected to the xy
    plane first and the z component of the velocity is 0.
    """
    measured, desired, mutual, valid, has_mutual = _inputs(
        bearings_world, desired_bearings_world, mutual_bearings_world, params.dimension
    )
    own = bearing_gradient_own(measured[valid], desired[valid])
    other = own.copy()
    with_mutual = has_mutual[valid]
    other[with_mutual] = bearing_gradient_mutual(mutual[has_mutual], desired[has_mutual])
    velocity_mps = -params.gain * np.sum(own + other, axis=0) if own.size else np.zeros(3)
    if params.dimension == 2:
        velocity_mps[2] = 0.0
    return velocity_mps


def distance_gradient_own(
    measured: np.ndarray, desired: np.ndarray, ranges_m: np.ndarray, desired_distances_m: np.ndarray, weight: float
) -> np.ndarray:
    """R^{K x 3} x R^{K x 3} x R^K x R^K -> R^{K x 3}: Tron eq. 23 term, grad_{T_i} f_D(lambda c - lambda*) = -f_D' t, f_D = w x^2."""
    c = np.sum(measured * desired, axis=1)
    residual_m = ranges_m * c - desired_distances_m
    return -2.0 * weight * residual_m[:, None] * desired


def distance_gradient_mutual(
    mutual: np.ndarray, desired: np.ndarray, ranges_m: np.ndarray, desired_distances_m: np.ndarray, weight: float
) -> np.ndarray:
    """R^{K x 3} x R^{K x 3} x R^K x R^K -> R^{K x 3}: grad_{T_i} of phi_ji's eq. 23 term from j's bearing t~_ji."""
    return -distance_gradient_own(mutual, -desired, ranges_m, desired_distances_m, weight)


def bearing_distance_velocity(
    bearings_world: np.ndarray,
    desired_bearings_world: np.ndarray,
    mutual_bearings_world: np.ndarray | None,
    ranges_m: np.ndarray,
    desired_distances_m: np.ndarray,
    params: BearingDistanceParams,
) -> np.ndarray:
    """R^{K x 3} x R^{K x 3} x R^{K x 3} x R^K x R^K -> R^3: Tron eq. 7 with eq. 18-20 and eq. 23, f_D(x) = w x^2.

    Adds to the bearing-only law, on each edge k with a finite ranges_m[k] = ||T_j - T_i||, the
    gradient of f_D(lambda_ij c_ij - desired_distances_m[k]) for phi_ij and phi_ji (phi_ji from the
    mutual bearing when given). ranges_m[k] is NaN on edges without a range measurement. In 2-D
    the range is projected to the plane with the bearing.
    """
    bearing_params = BearingFormationParams(gain=params.gain, dimension=params.dimension)
    velocity_mps = bearing_formation_velocity(
        bearings_world, desired_bearings_world, mutual_bearings_world, bearing_params
    )
    measured, desired, mutual, valid, has_mutual = _inputs(
        bearings_world, desired_bearings_world, mutual_bearings_world, params.dimension
    )
    count = measured.shape[0]
    ranges = np.asarray(ranges_m, dtype=float).reshape(-1)
    targets = np.asarray(desired_distances_m, dtype=float).reshape(-1)
    if ranges.shape[0] != count or targets.shape[0] != count:
        raise ValueError(
            f"ranges_m and desired_distances_m must have {count} entries: got {ranges.shape[0]} and {targets.shape[0]}"
        )
    ranged = valid & np.isfinite(ranges) & np.isfinite(targets)
    if not np.any(ranged):
        return velocity_mps
    planar_ranges_m = ranges * _planar_fraction(bearings_world, params.dimension)
    own = distance_gradient_own(
        measured[ranged], desired[ranged], planar_ranges_m[ranged], targets[ranged], params.distance_gain
    )
    other = own.copy()
    with_mutual = has_mutual[ranged]
    rows = ranged & has_mutual
    other[with_mutual] = distance_gradient_mutual(
        mutual[rows], desired[rows], planar_ranges_m[rows], targets[rows], params.distance_gain
    )
    velocity_mps = velocity_mps - params.gain * np.sum(own + other, axis=0)
    if params.dimension == 2:
        velocity_mps[2] = 0.0
    return velocity_mps
