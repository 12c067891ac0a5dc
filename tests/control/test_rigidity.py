"""Tests for control.rigidity."""

import numpy as np
import pytest

from control.rigidity import (
    bearing_rigidity,
    bearing_rigidity_matrix,
    distance_rigidity,
    distance_rigidity_matrix,
    generic_rigidity,
)

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
CYCLE = [(0, 1), (1, 2), (2, 3), (0, 3)]


def test_square_with_one_diagonal_is_bearing_rigid_bare_cycle_is_not():
    report = bearing_rigidity(SQUARE, CYCLE + [(0, 2)], 2)
    assert report.rigid and report.rank == 5 and report.expected_rank == 5 and report.reason == ""
    bare = bearing_rigidity(SQUARE, CYCLE, 2)
    assert not bare.rigid and bare.rank == 4
    assert "rank 4, needs 5 = dn-d-1 (n=4, d=2)" in bare.reason and "agents {" in bare.reason


def test_triangle_distance_rigid_in_2d_and_k4_in_3d():
    triangle = np.array([[0.0, 0.0], [1.0, 0.0], [0.3, 0.8]])
    assert distance_rigidity(triangle, [(0, 1), (1, 2), (0, 2)], 2).rigid
    assert not distance_rigidity(triangle, [(0, 1), (1, 2)], 2).rigid
    k4 = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    k4_edges = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    report = distance_rigidity(k4, k4_edges, 3)
    assert report.rigid and report.rank == 6
    assert not distance_rigidity(k4, k4_edges[:-1], 3).rigid


def test_null_space_contains_translations_and_scaling_for_bearings():
    rng = np.random.default_rng(1)
    positions = rng.standard_normal((5, 3))
    edges = [(i, j) for i in range(5) for j in range(i + 1, 5)]
    bearing_matrix = bearing_rigidity_matrix(positions, edges, 3)
    distance_matrix = distance_rigidity_matrix(positions, edges, 3)
    for axis in range(3):
        translation = np.tile(np.eye(3)[axis], 5)
        np.testing.assert_allclose(bearing_matrix @ translation, 0.0, atol=1e-12)
        np.testing.assert_allclose(distance_matrix @ translation, 0.0, atol=1e-12)
    scaling = (positions - positions.mean(axis=0)).reshape(-1)
    np.testing.assert_allclose(bearing_matrix @ scaling, 0.0, atol=1e-12)
    assert np.linalg.norm(distance_matrix @ scaling) > 1e-3  # scaling changes lengths
    rotation = (positions @ np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 0]]).T).reshape(-1)
    np.testing.assert_allclose(distance_matrix @ rotation, 0.0, atol=1e-12)


def test_reason_names_the_flexing_agent_and_disconnection():
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 1.0], [3.0, 0.0]])
    dangling = bearing_rigidity(positions, [(0, 1), (1, 2), (0, 2), (1, 3)], 2)
    assert not dangling.rigid  # agent 3 slides along its only bearing
    assert "agents {3} can move relative to agents {0, 1, 2}" in dangling.reason
    braced = bearing_rigidity(positions, [(0, 1), (1, 2), (0, 2), (1, 3), (2, 3)], 2)
    assert braced.rigid
    hinge = distance_rigidity(positions, [(0, 1), (1, 2), (0, 2), (1, 3)], 2)
    assert not hinge.rigid and "agents {3} can move relative to agents {0, 1, 2}" in hinge.reason
    split = bearing_rigidity(positions, [(0, 1), (2, 3)], 2)
    assert "disconnected into {0, 1}, {2, 3}" in split.reason


def test_generic_rigidity_from_random_realisations():
    rng = np.random.default_rng(2)
    assert generic_rigidity(CYCLE + [(0, 2)], 4, 2, "bearing", rng).rigid
    assert not generic_rigidity(CYCLE, 4, 2, "distance", rng).rigid
    assert generic_rigidity(CYCLE + [(0, 2)], 4, 2, "distance", rng).rigid
    with pytest.raises(ValueError, match="kind must be"):
        generic_rigidity(CYCLE, 4, 2, "angle", rng)


def test_coincident_agents_raise():
    with pytest.raises(ValueError, match="coincide"):
        bearing_rigidity(np.zeros((2, 2)), [(0, 1)], 2)
