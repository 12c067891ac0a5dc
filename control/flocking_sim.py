"""Batch simulation of N rigid bodies under the pose-sync CBF QP (poster; Ibuki et al. 2020) and of CBF-filtered nominal laws."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from control.cbf_flocking import FlockingParams, SafetyParams, cbf_safety_filter, pose_sync_qp
from control.formation_metrics import min_pairwise_distance_m
from control.so3 import exp_so3, geodesic_distance, project_to_so3


def simulate_flocking(
    positions_m: np.ndarray,
    rotations: np.ndarray,
    neighbours: list[list[int]],
    params: FlockingParams,
    *,
    dt_s: float = 0.02,
    steps: int = 500,
    detection_radius_m: float = 2.0,
    beacon_m: np.ndarray | Callable[[float], np.ndarray] | None = None,
) -> dict:
    """(p(0), R(0), graph) -> trajectory dict: p_i += dt R_i v_i, R_i <- R_i exp(dt hat(w_i)), V_i from pose_sync_qp.

    Relative quantities are expressed in each agent's body frame (p_ij = R_i^T (p_j - p_i), R_ij = R_i^T R_j);
    agents within detection_radius_m enter the collision constraints. Returns 'time_s', 'positions' (steps+1, N, 3),
    'rotations' (steps+1, N, 3, 3), 'min_distance_m' (steps+1,), 'attitude_spread_deg' (steps+1,) = the largest
    geodesic distance between any agent's attitude and agent 0's.
    """
    positions = np.array(positions_m, dtype=float, copy=True)
    attitudes = np.array(rotations, dtype=float, copy=True)
    count = len(positions)
    trajectory, attitude_log = [positions.copy()], [attitudes.copy()]
    for step in range(steps):
        velocities = np.zeros((count, 6))
        for i in range(count):
            offsets_world = positions - positions[i]
            body = offsets_world @ attitudes[i]  # rows R_i^T (p_j - p_i)
            sync = neighbours[i]
            gap = np.linalg.norm(offsets_world, axis=1)
            nearby = [j for j in range(count) if j != i and gap[j] <= detection_radius_m]
            beacon_body = None
            if beacon_m is not None:
                beacon = beacon_m(step * dt_s) if callable(beacon_m) else beacon_m
                beacon_body = (np.asarray(beacon, dtype=float) - positions[i]) @ attitudes[i]
            velocities[i] = pose_sync_qp(
                body[sync], np.swapaxes(attitudes[i], 0, 1)[None] @ attitudes[sync], body[nearby], params, beacon_body
            )
        positions = positions + dt_s * np.einsum("nij,nj->ni", attitudes, velocities[:, :3])
        attitudes = project_to_so3(attitudes @ exp_so3(dt_s * velocities[:, 3:]))
        trajectory.append(positions.copy())
        attitude_log.append(attitudes.copy())
    trajectory, attitude_log = np.array(trajectory), np.array(attitude_log)
    return {
        "time_s": dt_s * np.arange(steps + 1),
        "positions": trajectory,
        "rotations": attitude_log,
        "min_distance_m": np.array([min_pairwise_distance_m(p) for p in trajectory]),
        "attitude_spread_deg": np.degrees(
            np.array([np.max(geodesic_distance(r[0][None], r)) for r in attitude_log])
        ),
    }


def simulate_filtered(
    positions_m: np.ndarray,
    nominal: Callable[[np.ndarray, int], np.ndarray],
    params: SafetyParams,
    *,
    dt_s: float = 0.01,
    steps: int = 500,
) -> dict:
    """(p(0), nominal law) -> trajectory dict: every agent applies cbf_safety_filter to nominal(positions, i) (world frame)."""
    positions = np.array(positions_m, dtype=float, copy=True)
    trajectory = [positions.copy()]
    for _ in range(steps):
        velocities = np.array([
            cbf_safety_filter(nominal(positions, i), np.delete(positions - positions[i], i, axis=0), params)
            for i in range(len(positions))
        ])
        positions = positions + dt_s * velocities
        trajectory.append(positions.copy())
    trajectory = np.array(trajectory)
    return {
        "time_s": dt_s * np.arange(steps + 1),
        "positions": trajectory,
        "min_distance_m": np.array([min_pairwise_distance_m(p) for p in trajectory]),
    }
