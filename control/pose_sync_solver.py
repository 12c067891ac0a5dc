"""The poster's translational pose-sync QP with zeroing-CBF rows (control/cbf_flocking.py) as one warm-started OSQP
problem per agent: a fixed sparsity pattern (one barrier row per possible neighbour), updated in place each tick."""

from __future__ import annotations

import numpy as np
import osqp
from scipy import sparse

from control.cbf_flocking import OSQP_SETTINGS, SafetyParams, barrier_constraints


class PoseSyncSolver:
    """min_{v, delta >= 0} v^T v + rho delta^2 s.t. p_ij^T v <= k_c (||p_ij||^2 - D_c^2) (nearby j),
    s^T v >= k_p ||s||^2 - delta, s = sum_j (p_ij - p*_ij) (poster; Ibuki 2020): pose_sync_qp's translational part.

    capacity: the most barrier rows a tick can bring (unused rows are switched off with infinite bounds), so OSQP's
    factorisation is set up once and each solve starts from the previous solution.
    """

    def __init__(self, capacity: int, position_gain: float, safety: SafetyParams, slack_weight: float = 1.0) -> None:
        if capacity < 0 or not position_gain > 0 or not slack_weight > 0:
            raise ValueError(f"capacity >= 0, position_gain > 0, slack_weight > 0: got {capacity}, {position_gain}, "
                             f"{slack_weight}")
        self.capacity, self.position_gain, self.safety = capacity, position_gain, safety
        rows = capacity + 2
        pattern = np.zeros((rows, 4))
        pattern[:capacity, :3] = 1.0
        pattern[capacity, :] = 1.0
        pattern[capacity + 1, 3] = 1.0
        self._a = sparse.csc_matrix(pattern)
        self._entry_rows = self._a.indices.copy()
        self._entry_cols = np.repeat(np.arange(4), np.diff(self._a.indptr))
        self._solver = osqp.OSQP()
        hessian = sparse.csc_matrix(2.0 * np.diag([1.0, 1.0, 1.0, slack_weight]))
        lower, upper = np.full(rows, -np.inf), np.full(rows, np.inf)
        lower[-1] = 0.0
        self._solver.setup(P=hessian, q=np.zeros(4), A=self._a, l=lower, u=upper, **OSQP_SETTINGS)
        self.solves = 0

    def solve(self, position_sum: np.ndarray, nearby_positions_m: np.ndarray) -> np.ndarray:
        """(s in R^3, nearby p_ij in R^{M x 3}, M <= capacity) -> v in R^3, warm-started from the last solve."""
        g, h = barrier_constraints(nearby_positions_m, self.safety)
        if len(g) > self.capacity:
            raise ValueError(f"{len(g)} nearby neighbours, capacity {self.capacity}")
        s = np.asarray(position_sum, dtype=float).reshape(3)
        dense = np.zeros((self.capacity + 2, 4))
        dense[:len(g), :3] = g
        dense[self.capacity, :3], dense[self.capacity, 3] = -s, -1.0
        dense[self.capacity + 1, 3] = 1.0
        upper = np.full(self.capacity + 2, np.inf)
        upper[:len(g)] = h
        upper[self.capacity] = -self.position_gain * float(s @ s)
        lower = np.full(self.capacity + 2, -np.inf)
        lower[-1] = 0.0
        self._solver.update(Ax=dense[self._entry_rows, self._entry_cols], l=lower, u=upper)
        result = self._solver.solve(raise_error=False)
        if result.info.status not in ("solved", "solved inaccurate"):
            raise ValueError(f"OSQP could not solve the pose-sync QP: {result.info.status}")
        self.solves += 1
        return np.asarray(result.x[:3])
