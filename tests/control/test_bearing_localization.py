"""Tests for control.bearing_localization (Tron eq. 16, 17, 22) against the centralized least-squares solution."""

import numpy as np
import pytest

from control.batch_sim import perturb_bearings
from control.bearing_localization import (
    centralized_bearing_localization,
    distributed_bearing_localization,
    localization_rmse_m,
    measure_bearings,
    similarity_align,
)
from control.distributed_gradient import directed_edges
from control.graphs import edges_from_spec
from control.so3 import random_rotations


def _problem(seed, count=8):
    rng = np.random.default_rng(seed)
    truth = rng.uniform(-5.0, 5.0, (count, 3))
    rotations = random_rotations(count, rng)
    directed = directed_edges(edges_from_spec("knn:4", truth))
    return rng, truth, rotations, directed, measure_bearings(truth, rotations, directed)


def test_noiseless_recovers_positions_up_to_similarity():
    rng, truth, rotations, directed, bearings = _problem(0)
    estimate, lengths, history = distributed_bearing_localization(
        directed, rotations, bearings, rng.standard_normal((8, 3)), dt=0.05, iterations=3000
    )
    assert localization_rmse_m(estimate, truth) < 1e-6
    assert np.all(lengths >= 1.0) and history[-1] < 1e-12


def test_noisy_distributed_is_within_1_5x_of_centralized():
    rng, truth, rotations, directed, bearings = _problem(1)
    noisy = perturb_bearings(bearings, np.radians(2.0), 3, rng)
    estimate, _, _ = distributed_bearing_localization(directed, rotations, noisy, rng.standard_normal((8, 3)), dt=0.05, iterations=4000)
    world = np.einsum("eji,ej->ei", rotations[directed[:, 0]], noisy)
    central, central_lengths = centralized_bearing_localization(directed, world, 8)
    assert np.all(central_lengths >= 1.0 - 1e-9)
    ratio = localization_rmse_m(estimate, truth) / localization_rmse_m(central, truth)
    assert 0.67 < ratio < 1.5
    assert localization_rmse_m(central, truth) > 1e-3  # noise does cost accuracy


@pytest.mark.slow
def test_distance_measurements_fix_the_scale():
    rng, truth, rotations, directed, bearings = _problem(2)
    distances = np.linalg.norm(truth[directed[:, 1]] - truth[directed[:, 0]], axis=1)
    distances[2:] = np.nan
    estimate, _, _ = distributed_bearing_localization(
        directed, rotations, bearings, rng.standard_normal((8, 3)), measured_distances_m=distances, dt=0.05, iterations=6000
    )
    centred = estimate - estimate.mean(axis=0)
    np.testing.assert_allclose(centred, truth - truth.mean(axis=0), atol=1e-4)


def test_similarity_align_undoes_scale_rotation_translation():
    rng = np.random.default_rng(3)
    truth = rng.standard_normal((6, 3))
    rotation = random_rotations(1, rng)[0]
    moved = 2.5 * truth @ rotation.T + np.array([1.0, -2.0, 3.0])
    np.testing.assert_allclose(similarity_align(moved, truth), truth, atol=1e-12)
    assert localization_rmse_m(moved, truth, allow_rotation=False) > 0.1


def test_node_steps_are_the_network_gradient_step_of_eq_16_and_22():
    """Every node's own step (its edges, neighbours' T_j, t_ji, lambda_ji) together = one step of eq. 7-8 (+ eq. 17
    projection) over the network, with some edges ranged (eq. 22)."""
    from control.distributed_gradient import directed_edges, gradient_step
    from control.graphs import edges_from_spec
    from control.pairwise_costs import BearingLocalizationCost
    from control.bearing_localization import localization_node_step
    rng = np.random.default_rng(9)
    truth = rng.uniform(-3.0, 3.0, (9, 3))
    directed = directed_edges(edges_from_spec("knn:3", truth))
    offset = truth[directed[:, 1]] - truth[directed[:, 0]]
    bearings = offset / np.linalg.norm(offset, axis=1, keepdims=True) + rng.normal(0.0, 0.02, offset.shape)
    ranged = rng.uniform(size=len(directed)) < 0.3
    ranges = np.where(ranged, np.linalg.norm(offset, axis=1) * 1.05, np.nan)
    state = truth + rng.normal(0.0, 1.0, truth.shape)
    lambdas = rng.uniform(0.5, 4.0, len(directed))
    cost = BearingLocalizationCost(np.broadcast_to(np.eye(3), (len(directed), 3, 3)), bearings,
                                   measured_distances=ranges)
    network, network_lambdas = gradient_step(cost, state, lambdas, directed, gain=0.8, dt=0.05,
                                             y_constrained=~cost.ranged())
    back = {(int(i), int(j)): k for k, (i, j) in enumerate(directed)}
    for i in range(9):
        rows = np.flatnonzero(directed[:, 0] == i)
        js = directed[rows, 1]
        reverse = [back[(int(j), i)] for j in js]
        position, own = localization_node_step(state[i], lambdas[rows], state[js], bearings[rows], bearings[reverse],
                                               lambdas[reverse], ranges[rows], gain=0.8, dt=0.05)
        assert np.allclose(position, network[i], atol=1e-12)
        assert np.allclose(own, network_lambdas[rows], atol=1e-12)
