"""Tests for control.graphs."""

import numpy as np
import pytest

from control.formation_shapes import formation_points
from control.graphs import connected_components, edges_from_spec, incidence_matrix, neighbour_lists


def test_complete_and_ring():
    positions = formation_points("polygon", 5, 2, 1.0)
    assert len(edges_from_spec("complete", positions)) == 10
    assert edges_from_spec("ring", positions) == [(0, 1), (0, 4), (1, 2), (2, 3), (3, 4)]


def test_knn_contains_each_agents_nearest_and_is_symmetric():
    rng = np.random.default_rng(0)
    positions = rng.standard_normal((9, 3))
    edges = edges_from_spec("knn:3", positions)
    assert edges == sorted(set(edges)) and all(i < j for i, j in edges)
    gap = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
    for i in range(9):
        nearest = [int(j) for j in np.argsort(gap[i])[1:4]]
        for j in nearest:
            assert (min(i, j), max(i, j)) in edges
    assert all(len(ids) >= 3 for ids in neighbour_lists(edges, 9))


def test_knn_on_regular_polygon_breaks_ties_by_index():
    edges = edges_from_spec("knn:2", formation_points("polygon", 6, 2, 1.0))
    assert edges == edges_from_spec("ring", formation_points("polygon", 6, 2, 1.0))


def test_explicit_edges_are_canonicalised():
    assert edges_from_spec([[2, 0], [0, 2], [1, 2]], np.zeros((3, 3))) == [(0, 2), (1, 2)]


@pytest.mark.parametrize(
    "spec, message",
    [("star", "graph spec must be"), ("knn:x", "integer K"), ("knn:9", "1 <= K"), ([[0, 5]], "outside"),
     ([[1, 1]], "self loop"), ([[0, 1, 2]], "pair"), ([[0.5, 1]], "integers")],
)
def test_bad_spec_raises(spec, message):
    with pytest.raises(ValueError, match=message):
        edges_from_spec(spec, np.eye(4, 3))


def test_neighbour_lists_and_incidence():
    edges = [(0, 1), (1, 2)]
    assert neighbour_lists(edges, 4) == [[1], [0, 2], [1], []]
    incidence = incidence_matrix(edges, 3)
    np.testing.assert_array_equal(incidence, [[-1, 1, 0], [0, -1, 1]])
    positions = np.array([[0.0, 0, 0], [1, 0, 0], [1, 2, 0]])
    np.testing.assert_allclose(incidence @ positions, [[1, 0, 0], [0, 2, 0]])
    assert connected_components(edges, 4) == [[0, 1, 2], [3]]
