"""Centre-steering yaw-rate P controller and the lost-contact halt decision (IBVR seed, control pipeline 3-4)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SteeringParams:
    """Yaw-rate gain (1/s) on the horizontal angle to the neighbours' centre, and its saturation (rad/s)."""

    gain_per_s: float = 1.5
    max_yaw_rate_rps: float = 1.0
    deadband_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain_per_s) and self.gain_per_s > 0.0):
            raise ValueError(f"gain_per_s must be > 0: got {self.gain_per_s}")
        if not (math.isfinite(self.max_yaw_rate_rps) and self.max_yaw_rate_rps > 0.0):
            raise ValueError(f"max_yaw_rate_rps must be > 0: got {self.max_yaw_rate_rps}")
        if not self.deadband_rad >= 0.0:
            raise ValueError(f"deadband_rad must be >= 0: got {self.deadband_rad}")


def centre_steering_yaw_rate(bearings_body: np.ndarray, params: SteeringParams = SteeringParams()) -> float:
    """R^{K x 3} -> R: omega_z = sat(k * atan2(c_y, c_x)), c = mean of the unit level-plane bearings (IBVR, centre steering).

    Turning the body +x (camera axis) toward the centre of the tracked neighbours keeps them in view at equal viewing
    angles. Bearings in the body (or levelled) frame, x forward, y left; positive output turns left (CCW about +z).
    No bearings gives 0.
    """
    b = np.asarray(bearings_body, dtype=float).reshape(-1, 3)
    b = b[np.all(np.isfinite(b), axis=1)]
    planar = b[:, :2]
    norms = np.linalg.norm(planar, axis=1)
    planar = planar[norms > 1e-9] / norms[norms > 1e-9, None]
    if len(planar) == 0:
        return 0.0
    centre = planar.mean(axis=0)
    if np.linalg.norm(centre) < 1e-9:
        return 0.0
    angle = math.atan2(centre[1], centre[0])
    if abs(angle) <= params.deadband_rad:
        return 0.0
    return saturate_yaw_rate(params.gain_per_s * angle, params.max_yaw_rate_rps)


def saturate_yaw_rate(yaw_rate_rps: float, max_yaw_rate_rps: float) -> float:
    """Clip a yaw-rate command to +-max_yaw_rate_rps."""
    return float(min(max(yaw_rate_rps, -max_yaw_rate_rps), max_yaw_rate_rps))


def lost_contact_halt(required_neighbours: set[int] | frozenset[int], tracked_neighbours: set[int] | frozenset[int]) -> bool:
    """True (halt: stop publishing motion) when any required neighbour is not currently tracked (IBVR ID-loss fail-safe).

    Resuming is the same call returning False once every required neighbour is tracked again.
    """
    return not set(required_neighbours) <= set(tracked_neighbours)
