"""Leader handling: a leader follows a commanded velocity or pose instead of the formation law (Tron's experiments)."""

from __future__ import annotations

import numpy as np


def _check_dimension(dimension: int) -> None:
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3: got {dimension!r}")


def leader_velocity(commanded_velocity_mps: np.ndarray, dimension: int) -> np.ndarray:
    """R^3 (or R^2) -> R^3: the leader's velocity is the commanded one, z zeroed in 2-D; non-finite -> zeros."""
    _check_dimension(dimension)
    command = np.asarray(commanded_velocity_mps, dtype=float).reshape(-1)
    if command.shape[0] not in (2, 3):
        raise ValueError(f"commanded_velocity_mps must have 2 or 3 entries: got {command.shape[0]}")
    velocity_mps = np.zeros(3)
    velocity_mps[: command.shape[0]] = command
    if not np.all(np.isfinite(velocity_mps)):
        return np.zeros(3)
    if dimension == 2:
        velocity_mps[2] = 0.0
    return velocity_mps


def leader_pose_velocity(position_m: np.ndarray, target_m: np.ndarray, gain: float, dimension: int) -> np.ndarray:
    """R^3 x R^3 -> R^3: position-controlled leader, v = k (p* - p) (P controller toward a commanded point)."""
    _check_dimension(dimension)
    if not np.isfinite(gain) or gain <= 0.0:
        raise ValueError(f"gain must be > 0: got {gain!r}")
    error_m = np.asarray(target_m, dtype=float).reshape(3) - np.asarray(position_m, dtype=float).reshape(3)
    return leader_velocity(gain * error_m, dimension)
