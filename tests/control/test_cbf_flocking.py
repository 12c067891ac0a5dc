"""Tests for control.cbf_flocking and control.flocking_sim (poster; Ibuki et al. 2020)."""

import numpy as np
import pytest

from control.cbf_flocking import (
    FlockingParams,
    SafetyParams,
    attitude_sync_rate,
    barrier_constraints,
    beacon_velocity,
    cbf_safety_filter,
    pose_sync_qp,
)
from control.flocking_sim import simulate_filtered, simulate_flocking
from control.so3 import exp_so3, perturb_rotations

SAFETY = SafetyParams(barrier_gain=1.0, safety_distance_m=0.5)


def test_inactive_constraints_return_the_nominal_velocity():
    nominal = np.array([0.3, -0.2, 0.1])
    far = np.array([[5.0, 0.0, 0.0], [0.0, -4.0, 1.0]])
    np.testing.assert_allclose(cbf_safety_filter(nominal, far, SAFETY), nominal, atol=1e-6)
    np.testing.assert_array_equal(cbf_safety_filter(nominal, np.zeros((0, 3)), SAFETY), nominal)


def test_active_constraint_gives_the_euclidean_projection():
    nominal = np.array([1.0, 0.3, 0.0])
    neighbour = np.array([[0.8, 0.0, 0.0]])
    g, h = barrier_constraints(neighbour, SAFETY)
    expected = nominal - (g[0] @ nominal - h[0]) / (g[0] @ g[0]) * g[0]
    np.testing.assert_allclose(cbf_safety_filter(nominal, neighbour, SAFETY), expected, atol=1e-6)


@pytest.mark.slow
def test_two_agents_head_on_never_closer_than_safety_distance():
    start = np.array([[-2.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    goals = start[::-1].copy()

    def nominal(positions, i):
        return beacon_velocity(positions[i], goals[i], gain=2.0, max_speed_mps=1.0)

    out = simulate_filtered(start, nominal, SAFETY, dt_s=0.01, steps=800)
    assert out["min_distance_m"].min() >= SAFETY.safety_distance_m - 1e-3
    assert out["min_distance_m"][0] == pytest.approx(4.0)
    assert out["min_distance_m"].min() < 0.6  # they did get close
    # the control experiment: with a barrier of 1 cm instead of 50 cm the same two pass well inside 0.5 m
    loose = simulate_filtered(start, nominal, SafetyParams(barrier_gain=1.0, safety_distance_m=0.01), dt_s=0.01, steps=250)
    assert loose["min_distance_m"].min() < SAFETY.safety_distance_m / 2


def test_pose_sync_qp_moves_toward_neighbours_and_aligns_attitude():
    params = FlockingParams(position_gain=0.5, attitude_gain=0.5, safety=SAFETY)
    neighbours = np.array([[2.0, 0.0, 0.0]])
    rotations = exp_so3(np.array([[0.0, 0.0, 0.4]]))
    velocity = pose_sync_qp(neighbours, rotations, neighbours, params)
    assert velocity[0] > 0.0 and abs(velocity[1]) < 1e-6
    assert velocity[5] > 0.0  # yaw toward the neighbour's attitude
    assert neighbours[0] @ velocity[:3] <= SAFETY.barrier_gain * (4.0 - 0.25) + 1e-6


@pytest.mark.slow
def test_flock_synchronises_attitude_without_collisions_and_follows_beacon():
    rng = np.random.default_rng(0)
    count = 5
    positions = rng.uniform(-2.0, 2.0, (count, 3))
    rotations = perturb_rotations(np.tile(np.eye(3), (count, 1, 1)), 0.8, rng)  # inside the sync basin
    ring = [[(i - 1) % count, (i + 1) % count] for i in range(count)]
    params = FlockingParams(position_gain=0.5, attitude_gain=1.0, beacon_weight=1.0, safety=SafetyParams(1.0, 0.6))
    beacon = np.array([3.0, 1.0, 0.0])
    out = simulate_flocking(positions, rotations, ring, params, dt_s=0.02, steps=400, detection_radius_m=3.0, beacon_m=beacon)
    assert out["min_distance_m"].min() >= 0.6 - 1e-3
    assert out["attitude_spread_deg"][-1] < 1.0 < out["attitude_spread_deg"][0]
    assert np.linalg.norm(out["positions"][-1].mean(axis=0) - beacon) < np.linalg.norm(positions.mean(axis=0) - beacon) / 2


def test_attitude_rate_closed_form_solves_its_qp():
    params = FlockingParams(attitude_slack_weight=3.0)
    s = np.array([0.2, -0.1, 0.4])
    w = attitude_sync_rate(s, params)
    best = min(
        (float(c @ c) + 3.0 * max(params.attitude_gain * s @ s - s @ c, 0.0) ** 2, tuple(c))
        for c in (w * f for f in np.linspace(0.5, 1.5, 201))
    )
    np.testing.assert_allclose(best[1], w, rtol=6e-3)
    assert np.allclose(attitude_sync_rate(s, FlockingParams(attitude_slack_weight=1e8)), params.attitude_gain * s, rtol=1e-6)


def test_params_are_validated():
    with pytest.raises(ValueError, match="safety_distance_m must be > 0"):
        SafetyParams(safety_distance_m=0.0)
    with pytest.raises(ValueError, match="position_gain must be > 0"):
        FlockingParams(position_gain=-1.0)
