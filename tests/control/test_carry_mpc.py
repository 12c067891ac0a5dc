"""Thesis eq. 4.8-4.18: each MPC solves, respects its bounds, QP and ipopt routes agree, warm starts, obstacle."""

import math

import numpy as np
import pytest

from control.carry_geometry import rotation_z
from control.carry_mpc import BasesMPCParams, BasesVelocityMPC, NavigationMPC, NavigationMPCParams, SolverOptions
from control.carry_velocity import DisplacementMPC, DisplacementMPCParams

IPOPT = SolverOptions(route="ipopt")
QP = SolverOptions(route="qp")
GRASP = np.array([[0.0, 0.14, 0.0], [-0.1212, -0.07, 0.0], [0.1212, -0.07, 0.0]])


def test_params_are_validated():
    with pytest.raises(ValueError, match="horizon"):
        NavigationMPCParams(horizon=0)
    with pytest.raises(ValueError, match="q must have 3"):
        BasesMPCParams(q=(1.0, 2.0))
    with pytest.raises(ValueError, match="v_max_mps"):
        DisplacementMPCParams(v_max_mps=-0.3)
    with pytest.raises(ValueError, match="route"):
        SolverOptions(route="magic")
    with pytest.raises(ValueError, match="influence_clearance_m"):
        NavigationMPCParams(influence_clearance_m=0.01)


def test_thesis_defaults():
    b, n, d = BasesMPCParams(), NavigationMPCParams(), DisplacementMPCParams()
    assert (b.horizon, b.dt_s, b.q, b.r, b.v_max_mps, b.w_max_radps) == (4, 0.1, (2000, 2000, 1000),
                                                                         (200, 200, 100), 0.1, 0.4)
    assert (n.horizon, n.q, n.r, n.delta_xy_max_m, n.q_obstacle) == (12, (1100, 1100, 550), (700, 700, 300), 0.06,
                                                                     1000.0)
    assert n.delta_theta_max_rad == pytest.approx(math.pi / 16)
    assert (d.horizon, d.dt_s, d.q, d.r, d.v_max_mps, d.w_max_radps) == (4, 0.01, (8, 8, 8, 2, 2, 2),
                                                                         (0.5, 0.5, 0.5, 4, 4, 4), 0.3, 0.1)


@pytest.mark.parametrize("route", [IPOPT, QP])
def test_navigation_respects_bounds_and_routes_agree(route):
    nav = NavigationMPC(NavigationMPCParams(solver=route, max_obstacles=0))
    sol = nav.solve(np.array([1.0, 1.0, 1.5]), np.array([-1.0, -1.5, 1.9]))
    assert sol.success
    assert np.all(np.abs(sol.inputs[:, :2]) <= 0.06 + 1e-7)
    assert np.all(np.abs(sol.inputs[:, 2]) <= math.pi / 16 + 1e-7)
    np.testing.assert_allclose(sol.first_input, [-0.06, -0.06, math.pi / 16], atol=1e-5)  # far away: saturated
    reference = NavigationMPC(NavigationMPCParams(solver=IPOPT, max_obstacles=0))
    x, ref = np.array([0.0, 0.0, 0.0]), np.array([0.01, -0.004, 0.01])
    np.testing.assert_allclose(nav.solve(x, ref).inputs, reference.solve(x, ref).inputs, atol=1e-5)
    np.testing.assert_allclose(sol.states[1], sol.states[0] + 0.1 * sol.inputs[0], atol=1e-12)  # RK4 of x' = u


@pytest.mark.slow
def test_navigation_goes_round_the_obstacle():
    nav = NavigationMPC(NavigationMPCParams(solver=QP))
    obstacle = (0.1, -0.3, 0.6)
    x, goal = np.array([1.0, 1.0, math.pi / 2]), np.array([-1.0, -1.5, math.pi / 2])
    closest = np.inf
    for _ in range(400):
        # the formation moves about 1.4 delta per second (bases MPC gain): a 10 Hz closed loop
        x = x + 0.5 * nav.solve(x, goal, [obstacle]).first_input
        closest = min(closest, float(np.hypot(x[0] - obstacle[0], x[1] - obstacle[1])))
    assert closest > obstacle[2]
    assert np.linalg.norm(x[:2] - goal[:2]) < 0.02


def test_bases_mpc_bounds_distance_term_and_routes():
    for route in (IPOPT, QP):
        mpc = BasesVelocityMPC(BasesMPCParams(solver=route))
        x = np.array([0.3, 0.2, 0.0])
        sol = mpc.solve(x, np.array([0.8, 0.2, 1.0]), np.array([0.0, 0.0]), 0.5)
        assert np.all(np.abs(sol.inputs[:, :2]) <= 0.1 + 1e-7) and np.all(np.abs(sol.inputs[:, 2]) <= 0.4 + 1e-7)
        assert sol.first_input[0] == pytest.approx(0.1, abs=1e-4)
    # J* (eq. 4.10): a heavy distance weight keeps the predicted base on the circle of radius d round the box
    box, d = np.array([0.0, 0.0]), 0.5
    loose = BasesVelocityMPC(BasesMPCParams(q_distance=0.0, solver=IPOPT))
    tight = BasesVelocityMPC(BasesMPCParams(q_distance=2e5, solver=IPOPT))
    x, target = np.array([0.5, 0.0, math.pi]), np.array([-0.5, 0.05, 0.0])
    radius = lambda s: np.linalg.norm(s.states[1:, :2] - box, axis=1)  # noqa: E731
    assert np.max(np.abs(radius(tight.solve(x, target, box, d)) - d)) < np.max(
        np.abs(radius(loose.solve(x, target, box, d)) - d))
    # body-frame model (eq. 4.9): a base at heading pi/2 moving along +x in the world commands -v_y in its frame
    mpc = BasesVelocityMPC(BasesMPCParams(q_distance=0.0, solver=QP))
    u = mpc.solve(np.array([0.0, 0.0, math.pi / 2]), np.array([0.05, 0.0, math.pi / 2]), box, 0.0).first_input
    assert u[1] < -1e-3 and abs(u[0]) < 1e-4


def test_displacement_mpc_arm_velocity_constraint():
    params = DisplacementMPCParams(arm_v_max_mps=0.05, r=(0.5, 0.5, 0.5, 0.1, 0.1, 0.1))
    theta = np.array([-math.pi / 2, math.pi / 6, 5 * math.pi / 6])
    for route in (IPOPT, QP):
        mpc = DisplacementMPC(DisplacementMPCParams(**{**params.__dict__, "solver": route}))
        sol = mpc.solve(np.zeros(6), np.array([0.06, 0.05, 0.1, 0.0, 0.0, 0.2]), GRASP, theta)
        assert sol.success
        for u in sol.inputs:
            assert np.all(np.abs(u[:3]) <= 0.3 + 1e-6) and np.all(np.abs(u[3:]) <= 0.1 + 1e-6)
            for i in range(3):
                v_arm = rotation_z(theta[i]).T @ (u[:3] + np.cross(u[3:], GRASP[i]))
                assert np.all(np.abs(v_arm) <= 0.05 + 1e-5)
        assert np.max(np.abs(sol.inputs[0][:3])) > 0.04  # the arm bound, not the object bound, is active


def test_displacement_routes_agree():
    a = DisplacementMPC(DisplacementMPCParams(solver=IPOPT))
    b = DisplacementMPC(DisplacementMPCParams(solver=QP))
    args = (np.array([0.01, -0.02, 0.44, 0.01, 0.0, 0.05]), np.array([0.03, 0.0, 0.45, 0.0, 0.0, 0.0]), GRASP,
            np.array([0.0, 2.0, -2.0]))
    np.testing.assert_allclose(a.solve(*args).first_input, b.solve(*args).first_input, atol=1e-5)


def test_warm_start_cuts_ipopt_iterations():
    warm, cold = NavigationMPC(NavigationMPCParams(solver=IPOPT)), NavigationMPC(NavigationMPCParams(solver=IPOPT))
    x, goal, obstacle = np.array([1.0, 1.0, 1.5]), np.array([-1.0, -1.5, 1.6]), (0.1, -0.3, 0.6)
    it_warm = it_cold = 0
    for _ in range(30):
        sw = warm.solve(x, goal, [obstacle])
        it_warm += sw.iterations
        it_cold += cold.solve(x, goal, [obstacle], warm_start=False).iterations
        x = x + 0.5 * sw.first_input
    assert it_warm < 0.7 * it_cold
