"""The point vehicles' autopilot: guidance setpoints straight to velocity actuators, and landing bookkeeping."""

from __future__ import annotations

import numpy as np

from sim.quadrotor_autopilot import FlightMode, Guidance, GuidanceParams

_IDLE, _LAND = int(FlightMode.IDLE), int(FlightMode.LAND)


class PointAutopilot:
    """Velocity actuator setpoints for N point vehicles: guidance straight to slide and yaw-hinge velocities."""

    def __init__(self, count: int, rest_height_m: float, guidance_params: GuidanceParams = GuidanceParams()) -> None:
        self.guidance = Guidance(count, guidance_params)
        self.rest_height_m = rest_height_m
        self.armed = np.ones(count, dtype=bool)
        self.landed = np.zeros(count, dtype=bool)

    def velocity_controls(
        self,
        position_m: np.ndarray,
        yaw_rad: np.ndarray,
        out: np.ndarray | None = None,
        rows: np.ndarray | None = None,
    ) -> np.ndarray:
        """(N, 4) actuator setpoints [vx, vy, vz world m/s, yaw rate rad/s]; ends finished landings.

        `out`, an (N, 4) float array (e.g. a view of the actuators' controls), receives them if given. With
        `rows` (K,), only those vehicles, from their (K, 3) positions and (K,) yaws: (K, 4), equal to those
        rows of the full call.
        """
        guidance = self.guidance
        velocity_mps, yaw_rate_rps, mode_counts = guidance.setpoints_and_mode_counts(position_m, yaw_rad, rows)
        if mode_counts[_LAND]:
            landing = guidance.mode == _LAND if rows is None else guidance.mode[rows] == _LAND
            down = landing & (position_m[:, 2] <= self.rest_height_m)
            if rows is not None:
                down = rows[down]
            guidance.mode[down] = _IDLE
            self.landed[down] = True
            self.armed[down] = False
        if out is None:
            out = np.empty((velocity_mps.shape[0], 4))
        out[:, :3] = velocity_mps
        out[:, 3] = yaw_rate_rps
        return out
