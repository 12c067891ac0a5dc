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

    def velocity_controls(self, position_m: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
        """(N, 4) actuator setpoints [vx, vy, vz world m/s, yaw rate rad/s]; ends finished landings."""
        velocity_mps, yaw_rate_rps = self.guidance.setpoints(position_m, yaw_rad)
        landing = self.guidance.mode == _LAND
        if landing.any():
            down = landing & (position_m[:, 2] <= self.rest_height_m)
            self.guidance.mode[down] = _IDLE
            self.landed[down] = True
            self.armed[down] = False
        return np.concatenate((velocity_mps, yaw_rate_rps[:, None]), axis=1)
