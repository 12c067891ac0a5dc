"""What changes in the loop when the robot sees its neighbours: the lost-contact halt, centre steering, the IBVR law."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from agent.vehicle import Measurement
from control.ibvr import IbvrParams, SphereCamera, apparent_area_px2, ibvr_velocity
from perception.steering import SteeringParams, centre_steering_yaw_rate


class VisualContact:
    """Which live graph neighbours the newest frame missed, and the yaw rate that keeps them in view.

    IBVR's fail-safe: a robot that lost sight of a neighbour halts until it sees it again. Steering (IBVR centre
    steering P law) aims the forward camera at the centre of the neighbours: those seen now, and the last seen
    direction of the lost ones, so the robot turns back toward what it lost.
    """

    def __init__(self, desired_bearing: Mapping[int, np.ndarray], steer: bool, max_yaw_rate_rps: float) -> None:
        self._graph = frozenset(desired_bearing)
        self._steer = steer
        self._params = SteeringParams(max_yaw_rate_rps=max_yaw_rate_rps)
        self.last_seen_world: dict[int, np.ndarray] = {}  # last bearing to each neighbour, world frame

    def update(self, rows: Sequence[Measurement], bearings_world: np.ndarray, live: set[int],
               rotation_world_body: np.ndarray) -> tuple[list[int], float]:
        """(live graph neighbours not in `rows`, centre-steering yaw rate in rad/s; 0 when not steering)."""
        for m, b in zip(rows, bearings_world):
            self.last_seen_world[m.neighbour] = b
        required = sorted(live & self._graph)
        seen = {m.neighbour for m in rows}
        missing = [j for j in required if j not in seen]
        if not self._steer:
            return missing, 0.0
        directions = [self.last_seen_world[j] for j in required if j in self.last_seen_world]
        if not directions:
            return missing, 0.0
        body = np.array(directions) @ rotation_world_body  # world -> body: R^T b for each row
        return missing, centre_steering_yaw_rate(body, self._params)


def ibvr_velocity_from_vision(rows: Sequence[Measurement], bearings_world: np.ndarray,
                              desired_distance_m: Mapping[int, float], focal_px: float, marker_radius_m: float,
                              gain: float, dimension: int) -> np.ndarray:
    """IBVR eq. 13 on apparent areas (eq. 4: s = pi r^2 f^2 / d^2), summed over the measured edges (world frame).

    `gain` is the linearised gain (1/s) at the desired distance: per edge kappa = gain d*^7 / (2 A^2), A = pi r^2 f^2,
    since near d* eq. 13 gives |u| ~ 2 kappa A^2 (d - d*) / d*^7. The relative position z of eq. 5 is the measured
    bearing times the measured range.
    """
    camera = SphereCamera(marker_radius_m, focal_px)
    strength = (camera.true_area_m2 * camera.focal_px ** 2) ** 2
    velocity = np.zeros(3)
    for m, b in zip(rows, bearings_world):
        d_star = desired_distance_m[m.neighbour]
        kappa = gain * d_star ** 7 / (2.0 * strength)
        z = (np.asarray(b) * m.range_m)[None, :]
        velocity += ibvr_velocity(z, np.array([m.apparent_area_px2]), np.atleast_1d(apparent_area_px2(d_star, camera)),
                                  IbvrParams(kappa, camera, dimension))
    return velocity
