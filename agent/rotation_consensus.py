"""The built-in rotation estimator ([estimation] rotation = "consensus"): this robot's rotation in a frame common to
the team, by Tron eq. 13 with f_R of eq. 15, from relative yaws of levelled mutual bearings (Fig. 6)."""

from __future__ import annotations

import numpy as np

from agent.algorithm import Estimator, Measurement, Observation, Share
from control.formation_metrics import gauge_yaw_rad
from control.reshaping import Reshaping
from control.rotation_estimation import relative_yaw_from_mutual_bearings, rotation_node_step
from control.so3 import geodesic_distance, rotation_z

ROTATION_SHARE = "rotation"  # R_i row-major (9 floats): neighbours need it for eq. 13 and to read my bearings
HEADING_SHARE = "heading"    # psi_i, the formation's heading in the common frame (once settled)
SETTLED_RAD = 0.087          # 5 deg: every relative rotation of this robot's edges agrees this well: settled


def _wrap(angle_rad: float) -> float:
    return float(np.remainder(angle_rad + np.pi, 2.0 * np.pi) - np.pi)


def _rotated(rotation: np.ndarray, v) -> tuple[float, float, float]:
    x, y, z = rotation @ np.asarray(v, dtype=float)
    return float(x), float(y), float(z)


class RotationConsensus(Estimator):
    """R_i (common frame -> this robot's levelled odometry frame), starting at I; each tick one node step of eq. 7.

    Sees the observation in the odometry frame (bearings levelled with roll and pitch, which gravity makes true;
    yaw and origin the odometry's own) and returns it in the common frame: measured bearings R_i^T t_ij, the
    attitude R_i^T R_ob, the velocity and odometry position (axes only), and each neighbour's shared bearings R_j^T t_ji read with the R_j it shared.
    params: gain (k), reshaping_b (b of eq. 15), period_s (the Euler step).

    The common frame's heading is a gauge nobody can observe, so the desired formation's heading is free too:
    once `settled` (every edge's residual d(R_i R_j^T, R~_ij) below 5 deg, latched) the robot keeps psi_i, the yaw
    that turns the desired bearings onto its measured ones (control.formation_metrics.gauge_yaw_rad over its
    edges), in consensus with its neighbours' (shared), and hands the law the observation turned by -psi_i: the
    team closes the formation at the heading nearest where it stands. The runtime holds the law until settled.
    """

    def setup(self) -> None:
        self._gain = float(self.params["gain"])
        self._dt = float(self.params["period_s"])
        self._reshaping = Reshaping("tron", float(self.params["reshaping_b"]))
        if not (self._gain > 0 and self._dt > 0):
            raise ValueError(f"rotation consensus needs gain > 0 and period_s > 0: got {self._gain}, {self._dt}")
        self.rotation = np.eye(3)  # R_i: common -> odometry
        self.settled = False
        self.heading_rad = 0.0     # psi_i
        self._heading_started = False
        me = self.desired_positions_m[self.agent_id]
        self._desired = {j: self.desired_positions_m[j] - me for j in self.neighbours}

    def estimate(self, obs: Observation) -> Observation:
        me = self.agent_id
        neighbour_rotations, relative, theirs = [], [], {}
        for j, share in obs.shares.items():
            flat = share.values.get(ROTATION_SHARE)
            if flat is None or len(flat) != 9:
                continue
            theirs[j] = np.asarray(flat, dtype=float).reshape(3, 3)
        for m in obs.measurements:
            r_j = theirs.get(m.neighbour)
            t_ji = None if r_j is None else obs.shares[m.neighbour].bearing_to(me)
            if t_ji is None:
                continue
            measured = relative_yaw_from_mutual_bearings(m.bearing_world, t_ji)
            if measured is not None:
                neighbour_rotations.append(r_j)
                relative.append(measured)
        if relative:
            neighbour_rotations, relative = np.array(neighbour_rotations), np.array(relative)
            self.rotation = rotation_node_step(self.rotation, neighbour_rotations, relative,
                                               reshaping=self._reshaping, gain=self._gain, dt=self._dt)
            residual = geodesic_distance(self.rotation @ np.swapaxes(neighbour_rotations, -1, -2), relative)
            self.settled = self.settled or bool(residual.max() < SETTLED_RAD)
        if self.settled:
            self._turn_heading(obs, theirs)
        to_common = rotation_z(-self.heading_rad) @ self.rotation.T
        measurements = tuple(m._replace(bearing_world=_rotated(to_common, m.bearing_world)) for m in obs.measurements)
        shares = {}
        for j, share in obs.shares.items():
            r_j = theirs.get(j)
            turn = rotation_z(-self.heading_rad) @ r_j.T if r_j is not None else None
            rows = () if r_j is None else tuple(  # without its rotation a neighbour's bearings cannot be read
                Measurement(row.neighbour, _rotated(turn, row.bearing_world), row.range_m) for row in share.bearings)
            shares[j] = Share(share.values, share.age_s, rows)
        return obs.replace(measurements=measurements, shares=shares,
                           rotation_world_body=to_common @ np.asarray(obs.rotation_world_body, dtype=float),
                           velocity_world_mps=_rotated(to_common, obs.velocity_world_mps),
                           position_m=_rotated(to_common, obs.position_m),  # odometry's origin: still its own
                           estimates={**obs.estimates, "rotation_common_odometry": self.rotation})

    def _turn_heading(self, obs: Observation, theirs: dict[int, np.ndarray]) -> None:
        """psi_i += dt k (wrap(fit_i - psi_i) + sum_j wrap(psi_j - psi_i)); the first time, psi_i = fit_i."""
        rows = [(m.neighbour, self.rotation.T @ np.asarray(m.bearing_world, dtype=float)) for m in obs.measurements
                if m.neighbour in self._desired]
        if not rows:
            return
        measured = np.zeros((len(rows) + 1, 3))
        desired = np.zeros((len(rows) + 1, 3))
        for k, (j, b) in enumerate(rows, start=1):
            measured[k], desired[k] = b, self._desired[j] / np.linalg.norm(self._desired[j])
        fit = gauge_yaw_rad(measured, desired, [(0, k) for k in range(1, len(rows) + 1)])
        if not self._heading_started:
            self.heading_rad, self._heading_started = fit, True
            return
        pull = _wrap(fit - self.heading_rad)
        for j, share in obs.shares.items():
            psi = share.values.get(HEADING_SHARE)
            if psi is not None and len(psi) == 1 and j in theirs:
                pull += _wrap(psi[0] - self.heading_rad)
        self.heading_rad = _wrap(self.heading_rad + self._dt * self._gain * pull)

    def share(self, obs: Observation) -> dict[str, list[float]]:
        out = {ROTATION_SHARE: self.rotation.ravel().tolist()}
        if self._heading_started:
            out[HEADING_SHARE] = [self.heading_rad]
        return out

    def to_odometry(self, velocity_mps) -> np.ndarray:
        """A velocity of the law's frame (the common frame turned by psi_i) as the vehicle takes it, in its
        odometry frame: R_i Rz(psi_i) v."""
        return self.rotation @ (rotation_z(self.heading_rad) @ np.asarray(velocity_mps, dtype=float))
