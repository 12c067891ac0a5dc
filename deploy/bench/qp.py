"""`zenflock bench qp`: wall time per call of the OSQP pose-synchronisation QP and safety filter for K neighbours."""

from __future__ import annotations

import numpy as np

from control.cbf_flocking import FlockingParams, SafetyParams, cbf_safety_filter, pose_sync_qp
from control.so3 import perturb_rotations
from deploy.bench.dispatch import BenchOptions
from deploy.bench.timing import call_durations_s


def bench_qp(neighbour_counts=range(1, 21), repeats: int = 200, seed: int = 0) -> dict:
    """Wall time per call (setup + OSQP solve) of pose_sync_qp and of an active cbf_safety_filter, for K neighbours.

    Keys: pose_sync_qp_median_s_k{K}, pose_sync_qp_p95_s_k{K}, safety_filter_median_s_k{K}, plus
    pose_sync_qp_median_s_at_10 (goal < 1e-3 s) and repeats.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1: got {repeats}")
    rng = np.random.default_rng(seed)
    safety = SafetyParams(barrier_gain=1.0, safety_distance_m=0.5)
    params = FlockingParams(safety=safety)
    figures: dict = {"repeats": repeats}
    for count in neighbour_counts:
        directions = rng.standard_normal((count, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        neighbours = directions * rng.uniform(0.7, 3.0, (count, 1))
        rotations = perturb_rotations(np.tile(np.eye(3), (count, 1, 1)), 0.5, rng)
        nominal = 2.0 * np.sum(neighbours, axis=0)  # heads into the crowd: some barrier rows are active
        sync = call_durations_s(lambda: pose_sync_qp(neighbours, rotations, neighbours, params), repeats)
        filtered = call_durations_s(lambda: cbf_safety_filter(nominal, neighbours, safety), repeats)
        figures[f"pose_sync_qp_median_s_k{count}"] = float(np.median(sync))
        figures[f"pose_sync_qp_p95_s_k{count}"] = float(np.percentile(sync, 95))
        figures[f"safety_filter_median_s_k{count}"] = float(np.median(filtered))
    if "pose_sync_qp_median_s_k10" in figures:
        figures["pose_sync_qp_median_s_at_10"] = figures["pose_sync_qp_median_s_k10"]
    return figures


def run(options: BenchOptions) -> dict:
    """`zenflock bench qp`: 1..20 neighbours, 200 repeats each."""
    return bench_qp()
