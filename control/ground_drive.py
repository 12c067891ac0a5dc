"""Ground robots' drive maths: a law's planar velocity as an omni base's or a unicycle's twist, and their limits."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GROUND_KINDS = ("omni", "unicycle")


@dataclass(frozen=True)
class GroundLimits:
    """A ground base's drive limits and the unicycle's look-ahead distance l (SI)."""

    max_speed_mps: float = 1.0          # |v| of the base (omni: of the planar velocity; unicycle: forward speed)
    max_yaw_rate_rps: float = 2.0       # |omega|
    lookahead_m: float = 0.2            # unicycle: the controlled point p' = p + l h(theta)

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0: got {value}")


def unicycle_twist(velocity_xy_mps, yaw_rad: float, lookahead_m: float) -> tuple[float, float]:
    """(u in R^2, theta, l) -> (v, omega): the look-ahead point's velocity as a unicycle's forward speed and turn rate.

    The point p' = p + l h, h = (cos theta, sin theta), moves at p'' = v h + l omega h_perp, h_perp = (-sin, cos);
    asking p'' = u gives v = h^T u and omega = h_perp^T u / l (feedback linearisation of the unicycle about a
    point ahead of its axle). The robot's own position p then moves at (h h^T) u: the law's velocity projected on
    the heading, the rest turning the heading towards u. No limit here: see `limit_twist`.
    """
    if not (math.isfinite(lookahead_m) and lookahead_m > 0.0):
        raise ValueError(f"lookahead_m must be > 0: got {lookahead_m}")
    ux, uy = (float(c) for c in velocity_xy_mps[:2])
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * ux + s * uy, (-s * ux + c * uy) / lookahead_m


def unicycle_twists(velocities_xy_mps: np.ndarray, yaws_rad: np.ndarray, lookahead_m: float) -> np.ndarray:
    """(N, 2) u, (N,) theta -> (N, 2) [v, omega]: `unicycle_twist` for every row."""
    u = np.asarray(velocities_xy_mps, dtype=float)
    c, s = np.cos(yaws_rad), np.sin(yaws_rad)
    return np.stack([c * u[:, 0] + s * u[:, 1], (-s * u[:, 0] + c * u[:, 1]) / lookahead_m], axis=1)


def body_from_world_xy(velocity_xy_mps, yaw_rad: float) -> tuple[float, float]:
    """A planar world velocity in the body frame of a base at yaw theta: R(theta)^T u (an omni base's cmd_vel)."""
    ux, uy = (float(c) for c in velocity_xy_mps[:2])
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * ux + s * uy, -s * ux + c * uy


def limit_twist(forward_mps: float, lateral_mps: float, yaw_rate_rps: float,
                limits: GroundLimits) -> tuple[float, float, float]:
    """A body twist within the base's limits: the planar speed scaled to max_speed_mps (direction kept), the yaw
    rate clipped to +-max_yaw_rate_rps; a non-finite component makes the twist zero (NaN never reaches a motor)."""
    if not all(map(math.isfinite, (forward_mps, lateral_mps, yaw_rate_rps))):
        return 0.0, 0.0, 0.0
    speed = math.hypot(forward_mps, lateral_mps)
    scale = min(1.0, limits.max_speed_mps / speed) if speed > 0.0 else 1.0
    rate = max(-limits.max_yaw_rate_rps, min(limits.max_yaw_rate_rps, yaw_rate_rps))
    return forward_mps * scale, lateral_mps * scale, rate
