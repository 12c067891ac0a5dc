"""`zenflock bench qp`: wall time per call of the OSQP pose-sync QP and the safety filter: K neighbours, cold, warm."""

from __future__ import annotations

import numpy as np

from control.cbf_flocking import FlockingParams, SafetyParams, cbf_safety_filter, pose_sync_qp
from control.pose_sync_solver import PoseSyncSolver, SafetyFilterSolver
from control.so3 import perturb_rotations
from deploy.bench.dispatch import BenchOptions
from deploy.bench.timing import call_durations_s


def bench_qp(neighbour_counts=range(1, 21), repeats: int = 200, seed: int = 0) -> dict:
    """Wall time per call (setup + OSQP solve) of pose_sync_qp and of an active cbf_safety_filter, for K neighbours.

    Keys: pose_sync_qp_median_s_k{K}, pose_sync_qp_p95_s_k{K}, safety_filter_median_s_k{K}, plus
    pose_sync_qp_median_s_at_10 (goal < 1e-3 s) and repeats; and the warm-started solvers an agent runs
    (control.pose_sync_solver), one tick after another while the K robots drift 1 cm per tick:
    warm_pose_sync_median_s_k{K}, warm_pose_sync_p99_s_k{K}, warm_safety_filter_median_s_k{K} (p99 likewise).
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
        for name, solve in _warm_solves(count, neighbours, nominal, params, rng):
            times = call_durations_s(solve, repeats)
            figures[f"warm_{name}_median_s_k{count}"] = float(np.median(times))
            figures[f"warm_{name}_p99_s_k{count}"] = float(np.percentile(times, 99))
    if "pose_sync_qp_median_s_k10" in figures:
        figures["pose_sync_qp_median_s_at_10"] = figures["pose_sync_qp_median_s_k10"]
    return figures


def _warm_solves(count, neighbours, nominal, params, rng):
    """(name, call) for the warm-started pose-sync QP and safety filter: each call is the next tick, the K robots a
    centimetre on (a random walk), so each solve starts from the previous tick's solution as in an agent."""
    sync_solver = PoseSyncSolver(count, params.position_gain, params.safety)
    filter_solver = SafetyFilterSolver(count, params.safety)
    moving = {"sync": neighbours.copy(), "filter": neighbours.copy()}

    def tick(key):
        moving[key] = moving[key] + rng.normal(0.0, 0.01, moving[key].shape)
        return moving[key]

    def sync():
        p = tick("sync")
        sync_solver.solve(p.sum(axis=0), p)

    def filtered():
        filter_solver.filter(nominal, tick("filter"))
    return [("pose_sync", sync), ("safety_filter", filtered)]


def run(options: BenchOptions) -> dict:
    """`zenflock bench qp`: 1..20 neighbours, 200 repeats each."""
    return bench_qp()
