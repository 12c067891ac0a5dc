"""The ground robots' low-level drive (omni bases and unicycles): each base's command, at every physics step, as the
world-frame velocities of its planar slides and yaw hinge, within the base's limits."""

from __future__ import annotations

import numpy as np

from control.ground_drive import GROUND_KINDS, GroundLimits


class GroundBases:
    """G ground bases, one slot each. A slot holds a world-frame velocity setpoint (what a law gives: the unicycle
    turns it into (v, omega) by control.ground_drive.unicycle_twist at every physics step, from its heading then) or
    a body twist (what a robot's cmd_vel gives: forward, lateral, yaw rate); a unicycle never moves sideways."""

    def __init__(self, kinds: list[str], limits: GroundLimits = GroundLimits()) -> None:
        for kind in kinds:
            if kind not in GROUND_KINDS:
                raise ValueError(f"ground kind must be one of {GROUND_KINDS}: got {kind!r}")
        self.limits = limits
        self.unicycle = np.array([kind == "unicycle" for kind in kinds], dtype=bool)
        self.body_frame = np.ones(len(kinds), dtype=bool)  # spawn: a zero body twist (standing still)
        self.command = np.zeros((len(kinds), 3))           # world (ux, uy, yaw rate) | body (forward, lateral, yaw rate)

    def __len__(self) -> int:
        return len(self.unicycle)

    def command_world(self, slot, velocity_xy_mps, yaw_rate_rps) -> None:
        """World-frame planar velocity setpoints (K, 2) and yaw rates (K,) for slots (K,) (or one slot)."""
        self.body_frame[slot] = False
        self.command[slot, :2] = velocity_xy_mps
        self.command[slot, 2] = yaw_rate_rps

    def command_body(self, slot: int, forward_mps: float, lateral_mps: float, yaw_rate_rps: float) -> None:
        """A body twist (a ROS robot's cmd_vel: linear.x, linear.y, angular.z) for one slot."""
        self.body_frame[slot] = True
        self.command[slot] = (forward_mps, lateral_mps, yaw_rate_rps)

    def stop(self, slot) -> None:
        """Stand still: a ground base holds where it is with zero velocity."""
        self.command_body(slot, 0.0, 0.0, 0.0)

    def controls(self, yaws_rad: np.ndarray) -> np.ndarray:
        """(G,) headings -> (G, 4) slide and hinge velocities [vx, vy, vz = 0 world m/s, yaw rate rad/s].

        Body twist (f, l, w): kept as is (a unicycle's l is 0). World setpoint (u, w): an omni base drives R^T u and w;
        a unicycle drives (v, omega) = unicycle_twist(u, theta, lookahead) (its w is ignored: the look-ahead rule
        sets the turn). Then limits (speed scaled, yaw rate clipped; non-finite gives zero) and back to the world.
        """
        lim = self.limits
        c, s = np.cos(yaws_rad), np.sin(yaws_rad)
        cmd = self.command
        forward = np.where(self.body_frame, cmd[:, 0], c * cmd[:, 0] + s * cmd[:, 1])
        lateral = np.where(self.body_frame, cmd[:, 1], -s * cmd[:, 0] + c * cmd[:, 1])
        rate = cmd[:, 2].copy()
        world_unicycle = self.unicycle & ~self.body_frame
        rate[world_unicycle] = lateral[world_unicycle] / lim.lookahead_m
        lateral[self.unicycle] = 0.0
        bad = ~(np.isfinite(forward) & np.isfinite(lateral) & np.isfinite(rate))
        forward[bad] = lateral[bad] = rate[bad] = 0.0
        speed = np.hypot(forward, lateral)
        scale = np.minimum(1.0, lim.max_speed_mps / np.maximum(speed, 1e-300))
        forward, lateral = forward * scale, lateral * scale
        out = np.zeros((len(self), 4))
        out[:, 0] = c * forward - s * lateral
        out[:, 1] = s * forward + c * lateral
        out[:, 3] = np.clip(rate, -lim.max_yaw_rate_rps, lim.max_yaw_rate_rps)
        return out
