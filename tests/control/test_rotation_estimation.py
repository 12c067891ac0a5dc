"""Tests for control.rotation_estimation (Tron eq. 13-15)."""

import numpy as np
import pytest

from control.distributed_gradient import directed_edges
from control.graphs import edges_from_spec
from control.reshaping import Reshaping
from control.rotation_estimation import (estimate_rotations, in_convergence_set, relative_rotations,
                                         relative_yaw_from_mutual_bearings, rotation_errors_rad, rotation_node_step)
from control.so3 import perturb_rotations, random_rotations


def _network(count, rng):
    edges = edges_from_spec("knn:5", rng.uniform(0.0, 1.0, (count, 3)))
    return edges, directed_edges(edges)


def test_noiseless_start_inside_set_x_converges_below_1e_6_rad():
    rng = np.random.default_rng(0)
    edges, directed = _network(30, rng)
    truth = random_rotations(30, rng)
    measured = relative_rotations(truth, directed)
    start = perturb_rotations(truth, 0.3, rng)
    assert in_convergence_set(start, measured, directed)
    estimate, history = estimate_rotations(directed, measured, start, dt=0.01, iterations=500)
    assert rotation_errors_rad(estimate, truth).max() < 1e-6
    assert history[-1] < 1e-9 * history[0]


@pytest.mark.slow
def test_three_degree_noise_on_50_nodes_gives_mean_error_below_noise():
    rng = np.random.default_rng(1)
    edges, directed = _network(50, rng)
    truth = random_rotations(50, rng)
    noisy = perturb_rotations(relative_rotations(truth, directed)[: len(edges)], np.radians(3.0), rng)
    measured = np.concatenate([noisy, np.swapaxes(noisy, 1, 2)])  # R~_ji = R~_ij^T
    start = random_rotations(50, rng)
    estimate, _ = estimate_rotations(directed, measured, start, reshaping=Reshaping("tron", 2.0), dt=0.01, iterations=800)
    errors_deg = np.degrees(rotation_errors_rad(estimate, truth))
    assert errors_deg.mean() < 3.0
    assert np.degrees(rotation_errors_rad(start, truth)).mean() > 30.0


def test_gauge_alignment_removes_a_global_rotation():
    rng = np.random.default_rng(2)
    truth = random_rotations(5, rng)
    gauge = random_rotations(1, rng)[0]
    np.testing.assert_allclose(rotation_errors_rad(truth @ gauge, truth), 0.0, atol=1e-7)


def _levelled_setup(count, rng):
    """Random 3-D positions and yaw-only rotations R_i (world -> levelled frame i), knn:4 edges."""
    from control.so3 import rotation_z
    positions = rng.uniform(-3.0, 3.0, (count, 3))
    rotations = rotation_z(rng.uniform(-np.pi, np.pi, count))
    return positions, rotations, edges_from_spec("knn:4", positions)


def _bearing(positions, rotations, i, j):
    d = positions[j] - positions[i]
    return rotations[i] @ (d / np.linalg.norm(d))


def test_relative_yaw_from_mutual_bearings_is_r_i_r_j_transposed():
    """Tron Fig. 6: the two levelled bearings of an edge give R_ij = R_i R_j^T (eq. 2) whatever the yaws."""
    rng = np.random.default_rng(3)
    positions, rotations, edges = _levelled_setup(12, rng)
    for i, j in edges:
        measured = relative_yaw_from_mutual_bearings(_bearing(positions, rotations, i, j),
                                                     _bearing(positions, rotations, j, i))
        assert np.allclose(measured, rotations[i] @ rotations[j].T, atol=1e-12)
    assert relative_yaw_from_mutual_bearings(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])) is None


def test_node_steps_are_the_network_gradient_step():
    """Every node's own step (its edges, neighbours' rotations) together = one step of eq. 7 over the network."""
    from control.distributed_gradient import gradient_step
    from control.pairwise_costs import RotationCost
    rng = np.random.default_rng(4)
    edges, directed = _network(15, rng)
    truth = random_rotations(15, rng)
    measured = relative_rotations(truth, directed)
    state = perturb_rotations(truth, 1.0, rng)
    reshaping = Reshaping("tron", 2.0)
    network, _ = gradient_step(RotationCost(measured, reshaping), state, None, directed, gain=0.7, dt=0.05)
    for i in range(15):
        rows = np.flatnonzero(directed[:, 0] == i)
        own = rotation_node_step(state[i], state[directed[rows, 1]], measured[rows], reshaping=reshaping,
                                 gain=0.7, dt=0.05)
        assert np.allclose(own, network[i], atol=1e-12)


def test_node_steps_from_identity_find_random_yaws():
    """No common frame: every node starts at I, yaws anywhere in +-180 deg; eq. 13 with f_R of eq. 15 run node by
    node on Fig. 6 relative yaws reaches the truth up to one global rotation."""
    rng = np.random.default_rng(5)
    positions, rotations, edges = _levelled_setup(10, rng)
    pairs = [(i, j) for i, j in edges] + [(j, i) for i, j in edges]
    measured = {(i, j): relative_yaw_from_mutual_bearings(_bearing(positions, rotations, i, j),
                                                          _bearing(positions, rotations, j, i)) for i, j in pairs}
    estimate = np.repeat(np.eye(3)[None], 10, axis=0)
    reshaping = Reshaping("tron", 2.0)
    for _ in range(300):
        estimate = np.array([rotation_node_step(estimate[i], estimate[[j for a, j in pairs if a == i]],
                                                np.array([measured[(a, j)] for a, j in pairs if a == i]),
                                                reshaping=reshaping, gain=0.4, dt=0.05) for i in range(10)])
    assert np.degrees(rotation_errors_rad(estimate, rotations).max()) < 1e-3
