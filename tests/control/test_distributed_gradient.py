"""Tests for control.distributed_gradient: eq. 5-8 assembly; the priority bearing law is an instance of it."""

import numpy as np
import pytest

from control.batch_sim import formation_velocities
from control.distributed_gradient import directed_edges, global_cost, gradient_step, minimise, network_gradient, project_distances
from control.formation_shapes import formation_points
from control.graphs import edges_from_spec
from control.pairwise_costs import BearingFormationCost, DistanceFormationCost


def _desired_terms(desired, directed):
    offset = desired[directed[:, 1]] - desired[directed[:, 0]]
    return offset / np.linalg.norm(offset, axis=1, keepdims=True), np.linalg.norm(offset, axis=1)


@pytest.mark.parametrize("with_range", [False, True])
def test_bearing_formation_law_equals_framework_gradient(with_range):
    rng = np.random.default_rng(0)
    desired = formation_points("polygon", 6, 3, 1.5)
    edges = edges_from_spec("knn:3", desired)
    directed = directed_edges(edges)
    bearings, distances = _desired_terms(desired, directed)
    range_edges = [edges[0]] if with_range else []
    ranged = np.array([tuple(sorted(e)) in range_edges for e in directed.tolist()])
    cost = BearingFormationCost(bearings, desired_distances=np.where(ranged, distances, np.nan) if with_range else None)
    positions = rng.standard_normal((6, 3))
    gradient, _ = network_gradient(cost, positions, None, directed)
    law = "bearing_distance" if with_range else "bearing"
    velocities = formation_velocities(positions, desired, edges, law=law, gain=0.8, dimension=3, range_edges=range_edges)
    np.testing.assert_allclose(velocities, -0.8 * gradient, atol=1e-12)


def test_network_gradient_matches_finite_differences_of_global_cost():
    rng = np.random.default_rng(1)
    desired = rng.standard_normal((5, 3))
    directed = directed_edges(edges_from_spec("complete", desired))
    _, distances = _desired_terms(desired, directed)
    cost = DistanceFormationCost(distances)
    positions = rng.standard_normal((5, 3))
    gradient, _ = network_gradient(cost, positions, None, directed)
    numeric = np.zeros_like(positions)
    for index in np.ndindex(positions.shape):
        plus, minus = positions.copy(), positions.copy()
        plus[index] += 1e-6
        minus[index] -= 1e-6
        numeric[index] = (global_cost(cost, plus, None, directed) - global_cost(cost, minus, None, directed)) / 2e-6
    assert np.linalg.norm(gradient - numeric) / np.linalg.norm(numeric) < 1e-6


def test_distance_only_formation_converges_to_congruent_shape():
    rng = np.random.default_rng(2)
    desired = formation_points("polygon", 4, 3, 1.0)
    directed = directed_edges(edges_from_spec("complete", desired))
    _, distances = _desired_terms(desired, directed)
    final, _, history = minimise(
        DistanceFormationCost(distances), rng.standard_normal((4, 3)), None, directed, gain=1.0, dt=0.05, iterations=3000
    )
    achieved = np.linalg.norm(final[directed[:, 1]] - final[directed[:, 0]], axis=1)
    np.testing.assert_allclose(achieved, distances, atol=1e-6)
    assert np.all(np.diff(history) <= 1e-12)  # gradient descent never increases eq. 5


def test_projection_and_validation():
    np.testing.assert_array_equal(project_distances(np.array([0.5, 2.0, 0.2]), np.array([True, True, False])), [1.0, 2.0, 0.2])
    directed = directed_edges([(0, 1)])
    cost = DistanceFormationCost(np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="gain must be > 0"):
        gradient_step(cost, np.eye(2, 3), None, directed, -1.0, 0.1)
