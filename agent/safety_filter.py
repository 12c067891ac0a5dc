"""What acts on the law's velocity before the vehicle takes it: the beacon following of the poster's future work
(control.follow = "target") and the zeroing-CBF safety filter (control.safety = "cbf"), and the QP times."""

from __future__ import annotations

import math

import numpy as np

from agent.algorithm import Observation
from agent.config import AgentConfig


class FollowTarget:
    """v += k (x_hat + o_i - p_i) in the horizontal plane: the desired formation, centred on the agent's own target
    estimate x_hat (obs.estimates["target_m"], from agent.target_tracking), o_i this agent's offset from the
    formation's centre; nothing while there is no estimate yet (the formation forms meanwhile)."""

    def __init__(self, config: AgentConfig) -> None:
        desired = np.asarray(config.desired_positions_m, dtype=float)
        self.offset_m = (desired[config.agent_id] - desired.mean(axis=0))[:2]
        self.gain = float(config.follow_gain)

    def velocity(self, obs: Observation) -> np.ndarray:
        target = obs.estimates.get("target_m")
        out = np.zeros(3)
        if target is not None:
            target_xy = np.asarray(target[:2], dtype=float)
            heading_rad = obs.estimates.get("formation_heading_rad")
            if heading_rad is not None:  # rotation = consensus: the estimate is in the common frame, the law's
                c, s = math.cos(heading_rad), math.sin(heading_rad)  # frame is that turned by the heading psi_i
                target_xy = np.array([c * target_xy[0] + s * target_xy[1], -s * target_xy[0] + c * target_xy[1]])
            out[:2] = self.gain * (target_xy + self.offset_m - np.asarray(obs.position_m[:2], dtype=float))
        return out


def barrier_positions_m(obs: Observation) -> np.ndarray:
    """(M, 3) relative positions p_ij = range x bearing, in the law's frame, of every robot the barrier keeps clear
    of: each robot proximity sensing saw (obs.nearby, R_wb b_body r: graph neighbour or not), and each ranged graph
    measurement of a robot it did not see (beyond its radius, or no proximity sensing at all, as with vision)."""
    rows = [(m.bearing_body, m.range_m) for m in obs.nearby]
    seen = {m.neighbour for m in obs.nearby}
    if rows:
        rotation = np.asarray(obs.rotation_world_body, dtype=float)
        bearings = np.array([b for b, _ in rows], dtype=float).reshape(-1, 3)
        proximity = (bearings * np.array([r for _, r in rows])[:, None]) @ rotation.T
    else:
        proximity = np.zeros((0, 3))
    graph = [np.asarray(m.bearing_world, dtype=float) * m.range_m for m in obs.measurements
             if m.neighbour not in seen and math.isfinite(m.range_m)]
    return np.vstack([proximity, np.array(graph).reshape(-1, 3)]) if graph else proximity


class SafetyFilter:
    """The poster's zeroing CBF p_ij^T v <= k_c (||p_ij||^2 - D_c^2) around any velocity (Ames et al. 2017's safety
    filter: the closest safe velocity), over every robot proximity sensing sees and every ranged graph neighbour
    (barrier_positions_m); a warm-started OSQP problem (control.pose_sync_solver.SafetyFilterSolver)."""

    def __init__(self, config: AgentConfig) -> None:
        from control.cbf_flocking import SafetyParams  # OSQP and scipy.sparse: only robots that filter pay for them
        from control.pose_sync_solver import SafetyFilterSolver

        self.solver = SafetyFilterSolver(len(config.neighbours),
                                         SafetyParams(barrier_gain=config.cbf_gain,
                                                      safety_distance_m=config.safety_distance_m))

    def filter(self, velocity: np.ndarray, obs: Observation) -> np.ndarray:
        return self.solver.filter(velocity, barrier_positions_m(obs))


def qp_times_ms(solvers) -> tuple[float, float, int]:
    """(median, p99, count) of the recent solve times of these QP solvers, in ms; (0, 0, 0) without any."""
    times = [t for s in solvers for t in s.solve_times_s]
    if not times:
        return 0.0, 0.0, 0
    ms = np.asarray(times) * 1e3
    return float(np.median(ms)), float(np.percentile(ms, 99)), sum(s.solves for s in solvers)
