"""Tests for control.rotation_estimation (Tron eq. 13-15)."""

import numpy as np
import pytest

from control.distributed_gradient import directed_edges
from control.graphs import edges_from_spec
from control.reshaping import Reshaping
from control.rotation_estimation import estimate_rotations, in_convergence_set, relative_rotations, rotation_errors_rad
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
