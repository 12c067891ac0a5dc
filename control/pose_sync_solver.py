"""The poster's barrier QPs as warm-started OSQP problems, one per agent: the translational pose-sync QP with
zeroing-CBF rows (control/cbf_flocking.py) and the CBF safety filter around any nominal velocity. Each has a fixed
sparsity pattern (one barrier row per possible nearby robot, unused rows switched off with infinite bounds) updated in
place each tick, so OSQP's factorisation is set up once (again when more robots come near than it has rows for) and
each solve starts from the previous solution."""

from __future__ import annotations

import collections
import time

import numpy as np
import osqp
from scipy import sparse

from control.cbf_flocking import OSQP_SETTINGS, SafetyParams, barrier_constraints

SOLVE_TIMES_KEPT = 2000  # the newest solve times (s) a solver keeps for its median and p99


class _BarrierQP:
    """min x^T diag(hessian) x / 2 + q^T x s.t. l <= A x <= u over x = [v (3), extra], the first `capacity` rows of A
    barrier rows p_ij^T v <= h_ij, the rest fixed by the subclass; solve times kept in `solve_times_s`."""

    def __init__(self, capacity: int, hessian_diag: list[float], tail_pattern: np.ndarray, safety: SafetyParams) -> None:
        if capacity < 0:
            raise ValueError(f"capacity must be >= 0: got {capacity}")
        self.safety = safety
        self._hessian_diag, self._tail_pattern = list(hessian_diag), np.asarray(tail_pattern, dtype=float)
        self.setups = 0
        self._setup(capacity)
        self.solves = 0
        self.solve_times_s: collections.deque[float] = collections.deque(maxlen=SOLVE_TIMES_KEPT)

    def _setup(self, capacity: int) -> None:
        """OSQP's problem with `capacity` barrier rows (set up again, cold, when a tick brings more)."""
        self.capacity = capacity
        width = len(self._hessian_diag)
        pattern = np.zeros((capacity + len(self._tail_pattern), width))
        pattern[:capacity, :3] = 1.0
        pattern[capacity:] = self._tail_pattern
        self._rows = len(pattern)
        self._a = sparse.csc_matrix(pattern)
        self._entry_rows = self._a.indices.copy()
        self._entry_cols = np.repeat(np.arange(width), np.diff(self._a.indptr))
        self._solver = osqp.OSQP()
        self._solver.setup(P=sparse.csc_matrix(np.diag(self._hessian_diag)), q=np.zeros(width), A=self._a,
                           l=np.full(self._rows, -np.inf), u=np.full(self._rows, np.inf), **OSQP_SETTINGS)
        self.setups += 1

    def _barrier(self, nearby_positions_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(dense A, lower, upper) with the barrier rows of the nearby p_ij filled in, and G. More nearby robots than
        rows (proximity sensing sees whoever comes close): the problem grows to twice the rows, or as many as needed."""
        g, h = barrier_constraints(nearby_positions_m, self.safety)
        if len(g) > self.capacity:
            self._setup(max(len(g), 2 * self.capacity))
        dense = np.zeros((self._rows, self._a.shape[1]))
        dense[:len(g), :3] = g
        upper, lower = np.full(self._rows, np.inf), np.full(self._rows, -np.inf)
        upper[:len(g)] = h
        return dense, lower, upper, g

    def _solve(self, dense: np.ndarray, lower: np.ndarray, upper: np.ndarray, q: np.ndarray | None) -> np.ndarray:
        started = time.perf_counter()
        if q is not None:
            self._solver.update(q=q)
        self._solver.update(Ax=dense[self._entry_rows, self._entry_cols], l=lower, u=upper)
        result = self._solver.solve(raise_error=False)
        self.solve_times_s.append(time.perf_counter() - started)
        if result.info.status not in ("solved", "solved inaccurate"):
            raise ValueError(f"OSQP could not solve the {type(self).__name__} QP: {result.info.status}")
        self.solves += 1
        return np.asarray(result.x[:3])


class PoseSyncSolver(_BarrierQP):
    """min_{v, delta >= 0} v^T v + rho delta^2 s.t. p_ij^T v <= k_c (||p_ij||^2 - D_c^2) (nearby j),
    s^T v >= k_p ||s||^2 - delta, s = sum_j (p_ij - p*_ij) (poster; Ibuki 2020): pose_sync_qp's translational part.

    capacity: the barrier rows set up at first (more are added when a tick brings more nearby robots).
    """

    def __init__(self, capacity: int, position_gain: float, safety: SafetyParams, slack_weight: float = 1.0) -> None:
        if not position_gain > 0 or not slack_weight > 0:
            raise ValueError(f"position_gain > 0, slack_weight > 0: got {position_gain}, {slack_weight}")
        self.position_gain = position_gain
        super().__init__(capacity, [2.0, 2.0, 2.0, 2.0 * slack_weight], np.array([[1.0, 1.0, 1.0, 1.0],
                                                                                 [0.0, 0.0, 0.0, 1.0]]), safety)

    def solve(self, position_sum: np.ndarray, nearby_positions_m: np.ndarray) -> np.ndarray:
        """(s in R^3, nearby p_ij in R^{M x 3}, M <= capacity) -> v in R^3, warm-started from the last solve."""
        dense, lower, upper, _ = self._barrier(nearby_positions_m)
        s = np.asarray(position_sum, dtype=float).reshape(3)
        sync, slack = self.capacity, self.capacity + 1
        dense[sync, :3], dense[sync, 3] = -s, -1.0
        dense[slack, 3] = 1.0
        upper[sync] = -self.position_gain * float(s @ s)
        lower[slack] = 0.0
        return self._solve(dense, lower, upper, None)


class SafetyFilterSolver(_BarrierQP):
    """v = argmin ||v - v_nom||^2 s.t. p_ij^T v <= k_c (||p_ij||^2 - D_c^2) for the nearby j (the poster's zeroing
    CBF as a safety filter, Ames et al. 2017): cbf_safety_filter, warm-started. A nominal velocity that already keeps
    every barrier row is returned as it is, with no solve (it is the QP's solution)."""

    def __init__(self, capacity: int, safety: SafetyParams) -> None:
        super().__init__(capacity, [2.0, 2.0, 2.0], np.zeros((0, 3)), safety)

    def filter(self, nominal_velocity_mps: np.ndarray, nearby_positions_m: np.ndarray) -> np.ndarray:
        """(v_nom in R^3, nearby p_ij in R^{M x 3}) -> the safe v in R^3 closest to v_nom."""
        nominal = np.asarray(nominal_velocity_mps, dtype=float).reshape(3)
        dense, lower, upper, g = self._barrier(nearby_positions_m)
        if len(g) == 0 or np.all(g @ nominal <= upper[:len(g)]):
            return nominal.copy()
        return self._solve(dense, lower, upper, -2.0 * nominal)
