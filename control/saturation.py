"""Actuator limits applied last to any law's output: speed saturation."""

from __future__ import annotations

import math

import numpy as np


def saturate_speed(velocity_mps: np.ndarray, max_speed_mps: float) -> np.ndarray:
    """R^3 -> R^3: v * min(1, v_max / ||v||); non-finite input gives zeros (NaN-safe), v_max must be > 0.

    In floats (a live agent calls it once per tick); equal to `saturate_speeds` on one row.
    """
    if not (0.0 < max_speed_mps < math.inf):
        raise ValueError(f"max_speed_mps must be > 0: got {max_speed_mps!r}")
    try:
        x, y, z = (float(c) for c in velocity_mps)
    except ValueError:
        raise ValueError(f"velocity_mps must have 3 components: got shape {np.shape(velocity_mps)}") from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return np.zeros(3)
    speed_mps = math.hypot(x, y, z)
    factor = 1.0 if speed_mps <= max_speed_mps else max_speed_mps / speed_mps
    return np.array((x * factor, y * factor, z * factor))


def saturate_speeds(velocities_mps: np.ndarray, max_speed_mps: float) -> np.ndarray:
    """R^{N x 3} -> R^{N x 3}: saturate_speed applied to each row (rows with non-finite entries become zeros)."""
    if not np.isfinite(max_speed_mps) or max_speed_mps <= 0.0:
        raise ValueError(f"max_speed_mps must be > 0: got {max_speed_mps!r}")
    velocities = np.array(velocities_mps, dtype=float, copy=True)
    bad = ~np.all(np.isfinite(velocities), axis=1)
    velocities[bad] = 0.0
    speeds_mps = np.linalg.norm(velocities, axis=1)
    factor = np.minimum(1.0, max_speed_mps / np.maximum(speeds_mps, 1e-300))
    return velocities * factor[:, None]
