"""Proximity sensing (sim.proximity): the k-d tree's lists against a brute-force O(N^2) reference, in the body frame,
with the graph sensing's noise model, seeded; and the world's sense carries them beside the graph measurements."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.proximity import proximity_pairs, proximity_rows
from sim.sensing import relative_measurement_rows


def _brute_force(positions, rotations, radius_m):
    """Row i: [(j, body bearing, range)] for every j != i within radius_m, by looking at every pair."""
    rows = []
    for i, p in enumerate(positions):
        row = []
        for j, q in enumerate(positions):
            d = float(np.linalg.norm(q - p))
            if j != i and d <= radius_m:
                row.append((j, rotations[i].T @ ((q - p) / d), d))
        rows.append(row)
    return rows


def _scene(count, seed, spread_m=10.0):
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-spread_m, spread_m, (count, 3))
    rotations = Rotation.random(count, random_state=seed).as_matrix()
    return positions, rotations


@pytest.mark.parametrize("count, radius_m", [(2, 30.0), (60, 3.0), (200, 2.5), (40, 4.0)])
def test_the_k_d_tree_finds_the_pairs_and_measures_them_as_brute_force_does(count, radius_m):
    positions, rotations = _scene(count, seed=count)
    got = proximity_rows(positions, rotations, radius_m, 0.0, 0.0, np.random.default_rng(0))
    want = _brute_force(positions, rotations, radius_m)
    assert [[j for j, _, _ in row] for row in got] == [[j for j, _, _ in row] for row in want]
    for row_got, row_want in zip(got, want):
        for (_, b, r), (_, b_ref, r_ref) in zip(row_got, row_want):
            assert np.allclose(b, b_ref, atol=1e-12) and r == pytest.approx(r_ref, rel=1e-12)
    assert sum(map(len, got)) > 0  # the scenes do have pairs in range


def test_every_pair_is_sensed_from_both_sides_and_nobody_without_a_radius():
    positions, rotations = _scene(50, seed=4)
    observers, targets = proximity_pairs(positions, 4.0)
    pairs = set(zip(observers.tolist(), targets.tolist()))
    assert pairs and all((j, i) in pairs for i, j in pairs)
    assert proximity_rows(positions, rotations, 0.0, 0.0, 0.0, np.random.default_rng(0)) == [[] for _ in range(50)]


def test_noise_is_the_graph_sensings_and_seeded():
    positions, rotations = _scene(30, seed=7, spread_m=2.0)
    noisy = proximity_rows(positions, rotations, 100.0, 0.05, 0.1, np.random.default_rng(3))
    again = proximity_rows(positions, rotations, 100.0, 0.05, 0.1, np.random.default_rng(3))
    assert noisy == again
    clean = proximity_rows(positions, rotations, 100.0, 0.0, 0.0, np.random.default_rng(3))
    angles = [np.arccos(np.clip(np.dot(b, c), -1, 1)) for rn, rc in zip(noisy, clean)
              for (_, b, _), (_, c, _) in zip(rn, rc)]
    rel = [r / c - 1.0 for rn, rc in zip(noisy, clean) for (_, _, r), (_, _, c) in zip(rn, rc)]
    assert np.allclose([np.linalg.norm(b) for row in noisy for _, b, _ in row], 1.0)
    # bearing angle error ~ |N(0, 0.05)| (mean 0.05 sqrt(2/pi)), range error ~ N(0, 0.1), as along graph edges
    assert np.mean(angles) == pytest.approx(0.05 * np.sqrt(2 / np.pi), rel=0.1)
    assert np.std(rel) == pytest.approx(0.1, rel=0.1)
    # the graph sensing of the same pairs, same noise parameters: the same spread
    everyone = [(i, j) for i in range(30) for j in range(30) if i != j]
    graph = relative_measurement_rows(positions, rotations, everyone, frozenset(), 0.05, 0.0, np.random.default_rng(3))
    graph_angles = [np.arccos(np.clip(np.dot(b, c), -1, 1)) for rg, rc in zip(graph, clean)
                    for (_, b, _), (_, c, _) in zip(rg, rc)]
    assert np.mean(graph_angles) == pytest.approx(np.mean(angles), rel=0.1)
