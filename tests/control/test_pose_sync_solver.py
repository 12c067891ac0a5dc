"""The warm-started per-agent pose-sync QP (control.pose_sync_solver) is pose_sync_qp's translational part, tick after
tick, with the number of nearby neighbours changing."""

import numpy as np

from control.cbf_flocking import FlockingParams, SafetyParams, pose_sync_qp
from control.pose_sync_solver import PoseSyncSolver


def test_the_warm_started_solver_matches_the_reference_qp_as_neighbours_come_and_go():
    rng = np.random.default_rng(8)
    safety = SafetyParams(barrier_gain=1.0, safety_distance_m=0.5)
    params = FlockingParams(position_gain=0.7, safety=safety)
    solver = PoseSyncSolver(4, 0.7, safety)
    active = 0
    for _ in range(40):
        sync = rng.normal(0, 2.0, (3, 3))
        nearby = rng.normal(0, 1.0, (int(rng.integers(0, 5)), 3))
        reference = pose_sync_qp(sync, np.tile(np.eye(3), (3, 1, 1)), nearby, params)[:3]
        got = solver.solve(sync.sum(axis=0), nearby)
        np.testing.assert_allclose(got, reference, atol=1e-5)
        if len(nearby):
            active += bool(np.any(nearby @ got >= safety.barrier_gain * (np.sum(nearby ** 2, 1) - 0.25) - 1e-6))
    assert active > 5  # the barrier rows bind in many of these cases: the comparison exercises them


def test_the_warm_started_safety_filter_matches_the_reference_filter_and_binds():
    from control.cbf_flocking import cbf_safety_filter
    from control.pose_sync_solver import SafetyFilterSolver

    rng = np.random.default_rng(9)
    safety = SafetyParams(barrier_gain=2.0, safety_distance_m=0.6)
    solver = SafetyFilterSolver(5, safety)
    changed = 0
    for _ in range(60):
        nominal = rng.normal(0, 1.0, 3)
        nearby = rng.normal(0, 1.2, (int(rng.integers(0, 6)), 3))
        got = solver.filter(nominal, nearby)
        np.testing.assert_allclose(got, cbf_safety_filter(nominal, nearby, safety), atol=1e-5)
        g, h = nearby, safety.barrier_gain * (np.sum(nearby ** 2, 1) - 0.36)
        assert np.all(g @ got <= h + 1e-6)
        changed += not np.allclose(got, nominal)
    assert changed > 5 and solver.solves == changed  # it binds often, and solves only when it must
    assert len(solver.solve_times_s) == solver.solves
