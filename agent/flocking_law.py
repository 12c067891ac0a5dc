"""The built-in law `flocking`: the poster's pose-synchronisation QP with zeroing-CBF collision avoidance (Ibuki et al.
2020), one warm-started OSQP problem per agent (control/pose_sync_solver.py), on measured relative positions."""

from __future__ import annotations

import math

import numpy as np

from agent.algorithm import Law, Observation
from agent.safety_filter import barrier_positions_m


class FlockingLaw(Law):
    """v_i = argmin v^T v + delta^2 s.t. sum_j (p_ij - p*_ij)^T v >= k_p ||sum_j (p_ij - p*_ij)||^2 - delta and
    p_ij^T v <= k_c (||p_ij||^2 - D_c^2) for every robot proximity sensing sees, graph neighbour or not, and every
    ranged graph neighbour it does not (agent.safety_filter.barrier_positions_m); the sum runs over the graph
    neighbours, p_ij = range x world bearing (measured now), p*_ij from the desired formation. params: gain (k_p,
    [control] gain), cbf_gain (k_c), safety_distance_m (D_c), range_neighbours (every graph neighbour: the sum needs
    their ranges, sensing.range_edges = "all")."""

    def setup(self) -> None:
        p = self.params
        missing = sorted(set(self.neighbours) - set(p.get("range_neighbours", ())))
        if missing:
            raise ValueError(f"flocking needs a range to every neighbour (sensing.range_edges): none to {missing}")
        from control.cbf_flocking import SafetyParams  # OSQP and scipy.sparse: only robots that flock pay for them
        from control.pose_sync_solver import PoseSyncSolver

        safety = SafetyParams(barrier_gain=float(p.get("cbf_gain", 1.0)),
                              safety_distance_m=float(p.get("safety_distance_m", 0.5)))
        self.solver = PoseSyncSolver(len(self.neighbours), float(p["gain"]), safety)
        me = self.desired_positions_m[self.agent_id]
        self._desired = {j: self.desired_positions_m[j] - me for j in self.neighbours}

    def velocity(self, obs: Observation) -> tuple[float, float, float]:
        relative, offsets = [], []
        for m in obs.measurements:
            if math.isfinite(m.range_m):
                relative.append(np.asarray(m.bearing_world, dtype=float) * m.range_m)
                offsets.append(self._desired[m.neighbour])
        if not relative:
            return (0.0, 0.0, 0.0)
        relative = np.array(relative)
        # sync on the formation graph; barrier rows on every robot proximity sensing sees (and the graph's rest)
        v = self.solver.solve((relative - np.array(offsets)).sum(axis=0), barrier_positions_m(obs))
        return float(v[0]), float(v[1]), float(v[2])
