"""The built-in localization ([estimation] position = "bearing" | "bearing_distance"): this robot's position in the
team's common frame by Tron eq. 16-17 (bearings, lambda_ij >= 1) or eq. 22 (with the measured ranges)."""

from __future__ import annotations

import math

import numpy as np

from agent.algorithm import Estimator, Observation
from control.bearing_localization import localization_node_step

POSITION_SHARE = "position"    # T_i, common frame (3 floats)
DISTANCES_SHARE = "distances"  # [j, lambda_ij, j', lambda_ij', ...]: neighbours need lambda_ji for phi_ji (eq. 7)


class BearingLocalization(Estimator):
    """T_i and lambda_ij, moved each tick by the robot's own odometry velocity, then one node step of eq. 7-8.

    Runs after the rotation consensus (bearings, velocity and shares already in the common frame) or alone, with
    the vehicle's attitude. Starts at the odometry position (axes of the common frame) with lambda_ij = 1, or the
    first range on a ranged edge. The law and the status see T_i as obs.position_m.
    params: gain (k), period_s, ranges (True: eq. 22 on the edges with a measured range).
    """

    def setup(self) -> None:
        self._gain = float(self.params["gain"])
        self._dt = float(self.params["period_s"])
        self._ranges = bool(self.params["ranges"])
        if not (self._gain > 0 and self._dt > 0):
            raise ValueError(f"localization needs gain > 0 and period_s > 0: got {self._gain}, {self._dt}")
        self.position_m: np.ndarray | None = None
        self.distances: dict[int, float] = {}

    def estimate(self, obs: Observation) -> Observation:
        if self.position_m is None:
            self.position_m = np.asarray(obs.position_m, dtype=float).copy()
        else:  # the robot moved: what its odometry says, in the common frame's axes
            self.position_m = self.position_m + self._dt * np.asarray(obs.velocity_world_mps, dtype=float)
        me, rows = self.agent_id, []
        nan3 = (math.nan, math.nan, math.nan)
        for m in obs.measurements:
            share = obs.shares.get(m.neighbour)
            position = None if share is None else share.values.get(POSITION_SHARE)
            if position is None or len(position) != 3:
                continue
            ranged = self._ranges and math.isfinite(m.range_m)
            lam = self.distances.setdefault(m.neighbour, m.range_m if ranged else 1.0)
            theirs = share.values.get(DISTANCES_SHARE, ())
            lambda_ji = next((theirs[k + 1] for k in range(0, len(theirs) - 1, 2) if int(theirs[k]) == me), math.nan)
            back = share.bearing_to(me)
            rows.append((m.neighbour, lam, position, m.bearing_world, nan3 if back is None else back, lambda_ji,
                         m.range_m if ranged else math.nan))
        if rows:
            js, lam, pos, b_ij, b_ji, l_ji, ranges = zip(*rows)
            self.position_m, updated = localization_node_step(
                self.position_m, np.array(lam), np.array(pos), np.array(b_ij), np.array(b_ji), np.array(l_ji),
                np.array(ranges), gain=self._gain, dt=self._dt)
            self.distances.update(zip(js, updated.tolist()))
        x, y, z = self.position_m.tolist()
        return obs.replace(position_m=(x, y, z), estimates={**obs.estimates, "position_common_m": (x, y, z)})

    def share(self, obs: Observation) -> dict[str, list[float]]:
        if self.position_m is None:
            return {}
        flat = [v for j, lam in sorted(self.distances.items())[:32] for v in (float(j), lam)]
        return {POSITION_SHARE: self.position_m.tolist(), DISTANCES_SHARE: flat}
