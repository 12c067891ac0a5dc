"""What changes in the loop when the robot sees its neighbours: the lost-contact halt and centre steering."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from agent.algorithm import Measurement
from perception.steering import SteeringParams, centre_steering_yaw_rate


class VisualContact:
    """Which live graph neighbours the newest frame missed, and the yaw rate that keeps them in view.

    IBVR's fail-safe: a robot that lost sight of a neighbour halts until it sees it again. Steering (IBVR centre
    steering P law) aims the forward camera at the centre of the neighbours: those seen now, and the last seen
    direction of the lost ones, so the robot turns back toward what it lost.
    """

    def __init__(self, neighbours: Iterable[int], steer: bool, max_yaw_rate_rps: float) -> None:
        self._graph = frozenset(neighbours)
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
