"""Where a robot's relative measurement of the [target] puts it (built in before the target filter): p_i + R_i r b."""

from __future__ import annotations

import numpy as np

from agent.algorithm import Estimator, Observation


class TargetPlacement(Estimator):
    """x_i = p_i + R_i (r_i b_i): the target's measured body-frame bearing b_i and range r_i placed with the
    observation's own position and attitude, the frame the robot estimates in.

    It runs after the rotation consensus and the localization, so p_i and R_i are the vehicle's own (shared frame) or
    T_i of Tron eq. 16-17 / 22 and the attitude in the common frame of eq. 13 (R_i^T R_ob): the robots' measurements
    land in one frame without any robot knowing the world's. The noise of x_i is the measurement's, plus whatever
    error those estimates still have. No params.
    """

    def estimate(self, obs: Observation) -> Observation:
        target = obs.target
        if target is None or not target.bearing_body:
            return obs
        offset = float(target.range_m) * (np.asarray(obs.rotation_world_body, dtype=float)
                                          @ np.asarray(target.bearing_body, dtype=float))
        x, y, z = (np.asarray(obs.position_m, dtype=float) + offset).tolist()
        return obs.replace(target=target._replace(position_m=(x, y, z)))
