"""Actuator limits applied last to any law's output: speed saturation."""

from __future__ import annotations

import numpy as np


def saturate_speed(velocity_mps: np.ndarray, max_speed_mps: float) -> np.ndarray:
    """R^3 -> R^3: v * min(1, v_max / ||v||); non-finite input gives zeros (NaN-safe), v_max must be > 0."""
    if not np.isfinite(max_speed_mps) or max_speed_mps <= 0.0:
        raise ValueError(f"max_speed_mps must be > 0: got {max_speed_mps!r}")
    velocity = np.asarray(velocity_mps, dtype=float)
    if not np.all(np.isfinite(velocity)):
        return np.zeros_like(velocity)
    speed_mps = float(np.linalg.norm(velocity))
    if speed_mps <= max_speed_mps:
        return velocity.copy()
    return velocity * (max_speed_mps / speed_mps)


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
