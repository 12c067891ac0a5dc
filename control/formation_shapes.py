"""Desired formation shapes: named shapes and explicit point lists as (N,3) ENU positions in metres."""

from __future__ import annotations

import numpy as np

SHAPES = ("polygon", "line", "points")
CROWN_HEIGHT_FRACTION = 0.3


def formation_points(
    shape: str, count: int, dimension: int, scale_m: float, points: list | None = None
) -> np.ndarray:
    """(shape, N, d, s) -> R^{N x 3}: desired positions in ENU metres, centred at the origin.

    'polygon': regular polygon of circumradius scale_m in the xy plane, point k at angle 2*pi*k/N;
    in 3-D the z of point k is +0.3*scale_m for even k and -0.3*scale_m for odd k (a crown, so 3-D
    formations are not planar; for odd N the z values are kept exactly, so the z-centroid is 0.3*s/N).
    'line': points spaced scale_m along x, centred. 'points': the given list of [x, y] or [x, y, z]
    rows (2-D rows get z = 0), returned as given (not re-centred); count must match.
    In 2-D z is 0. Raises ValueError on bad input.
    """
    if shape not in SHAPES:
        raise ValueError(f"shape must be one of {', '.join(SHAPES)}: got {shape!r}")
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3: got {dimension!r}")
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"count must be an integer >= 1: got {count!r}")
    if shape == "points":
        return _explicit_points(points, count, dimension)
    if points is not None:
        raise ValueError(f"points is only used with shape 'points': got shape {shape!r}")
    if not np.isfinite(scale_m) or scale_m <= 0.0:
        raise ValueError(f"scale_m must be > 0: got {scale_m!r}")
    positions_m = np.zeros((count, 3))
    index = np.arange(count)
    if shape == "polygon":
        if count == 1:
            return positions_m
        angle_rad = 2.0 * np.pi * index / count
        positions_m[:, 0] = scale_m * np.cos(angle_rad)
        positions_m[:, 1] = scale_m * np.sin(angle_rad)
        if dimension == 3:
            positions_m[:, 2] = np.where(index % 2 == 0, 1.0, -1.0) * CROWN_HEIGHT_FRACTION * scale_m
        return positions_m
    positions_m[:, 0] = (index - (count - 1) / 2.0) * scale_m
    return positions_m


def _explicit_points(points: list | None, count: int, dimension: int) -> np.ndarray:
    if points is None:
        raise ValueError("shape 'points' needs a points list: got None")
    try:
        array = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(f"points must be a list of [x, y] or [x, y, z] numbers: {error}") from None
    if array.ndim != 2 or array.shape[1] not in (2, 3):
        raise ValueError(f"points must be rows of [x, y] or [x, y, z]: got shape {array.shape}")
    if array.shape[0] != count:
        raise ValueError(f"points has {array.shape[0]} rows but count is {count}")
    if not np.all(np.isfinite(array)):
        raise ValueError("points must be finite numbers")
    positions_m = np.zeros((count, 3))
    positions_m[:, : array.shape[1]] = array
    if dimension == 2:
        if array.shape[1] == 3 and np.any(array[:, 2] != 0.0):
            raise ValueError("points have non-zero z but dimension is 2")
        positions_m[:, 2] = 0.0
    if count > 1:
        gap_m = np.linalg.norm(positions_m[:, None, :] - positions_m[None, :, :], axis=-1)
        gap_m[np.diag_indices(count)] = np.inf
        if np.min(gap_m) < 1e-9:
            i, j = np.unravel_index(np.argmin(gap_m), gap_m.shape)
            raise ValueError(f"points {min(i, j)} and {max(i, j)} coincide")
    return positions_m
