"""Each vehicle's own odometry frame (scenario [estimation] frame = "local"): a seeded yaw and origin offset from the
world frame, gravity shared (roll and pitch true), and the vehicle's state and setpoints carried across it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

LOCAL_FRAME_STREAM = 0x10CA1  # the seed's own stream: the other seeded draws of a run stay what they were


@dataclass(frozen=True)
class LocalFrames:
    """Vehicle i's odometry frame O_i: p_world = Rz(yaw_i) p_odometry + origin_i (ENU; a yaw about world +z)."""

    yaws_rad: np.ndarray     # (N,) in [-pi, pi)
    origins_m: np.ndarray    # (N, 3) world position of each odometry frame's origin

    @classmethod
    def seeded(cls, count: int, offset_m: float, seed: int, dimension: int = 3) -> "LocalFrames":
        """Yaws uniform in [-180, 180) deg; origins uniform in a disc (2-D) or ball (3-D) of radius offset_m."""
        if offset_m < 0 or not math.isfinite(offset_m):
            raise ValueError(f"local_offset_m must be >= 0: got {offset_m}")
        rng = np.random.default_rng([seed, LOCAL_FRAME_STREAM])
        yaws = rng.uniform(-math.pi, math.pi, count)
        direction = rng.normal(size=(count, 3))
        if dimension == 2:
            direction[:, 2] = 0.0
        direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-12)
        radius = offset_m * rng.uniform(0.0, 1.0, count) ** (1.0 / dimension)
        return cls(yaws, direction * radius[:, None])

    def rotations_world_odometry(self) -> np.ndarray:
        """(N, 3, 3): Rz(yaw_i), odometry axes to world axes."""
        c, s = np.cos(self.yaws_rad), np.sin(self.yaws_rad)
        out = np.zeros((len(c), 3, 3))
        out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
        return out

    def states_in_odometry(self, positions_m: np.ndarray, velocities_world_mps: np.ndarray,
                           quaternions_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World-frame states (N, 3), (N, 3), (N, 4) as each vehicle's odometry reports them: Rz(-yaw_i) (p - o_i),
        Rz(-yaw_i) v, q_z(-yaw_i) q (body -> odometry)."""
        c, s = np.cos(self.yaws_rad), np.sin(self.yaws_rad)
        d = np.asarray(positions_m, dtype=float) - self.origins_m
        v = np.asarray(velocities_world_mps, dtype=float)
        position = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1)
        velocity = np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=1)
        q = np.asarray(quaternions_wxyz, dtype=float)
        a, z = np.cos(-0.5 * self.yaws_rad), np.sin(-0.5 * self.yaws_rad)  # q_z(-yaw) = (a, 0, 0, z)
        quaternion = np.stack([a * q[:, 0] - z * q[:, 3], a * q[:, 1] - z * q[:, 2],
                               a * q[:, 2] + z * q[:, 1], a * q[:, 3] + z * q[:, 0]], axis=1)
        return position, velocity, quaternion

    def quaternion_in_odometry(self, vehicle: int, quaternion_wxyz) -> np.ndarray:
        """One vehicle's attitude (body -> world) as its odometry reports it: q_z(-yaw_i) q."""
        w, x, y, z = (float(c) for c in quaternion_wxyz)
        a, s = math.cos(-0.5 * self.yaws_rad[vehicle]), math.sin(-0.5 * self.yaws_rad[vehicle])
        return np.array([a * w - s * z, a * x - s * y, a * y + s * x, a * z + s * w])

    def velocity_to_world(self, vehicle: int, velocity_odometry_mps) -> tuple[float, float, float]:
        """A setpoint in vehicle's odometry frame as the world applies it: Rz(yaw_i) v."""
        c, s = math.cos(self.yaws_rad[vehicle]), math.sin(self.yaws_rad[vehicle])
        x, y, z = velocity_odometry_mps
        return (c * x - s * y, s * x + c * y, float(z))
