"""Tests for control.batch_sim: the vectorised simulator against the per-agent laws, and convergence (Tron Fig. 11)."""

import numpy as np
import pytest

from control.batch_sim import formation_velocities, perturb_bearings, simulate_bearing_formation
from control.bearing_formation import (
    BearingDistanceParams,
    BearingFormationParams,
    bearing_distance_velocity,
    bearing_formation_velocity,
)
from control.formation_shapes import formation_points
from control.graphs import edges_from_spec, neighbour_lists
from control.rigidity import bearing_rigidity


def _reference_velocities(positions, desired, edges, dimension, range_edges=()):
    """Plain per-agent loop over bearing_formation_velocity / bearing_distance_velocity."""
    velocities = np.zeros_like(positions)
    for i, neighbours in enumerate(neighbour_lists(edges, len(positions))):
        offsets = positions[neighbours] - positions[i]
        bearings = offsets / np.linalg.norm(offsets, axis=1, keepdims=True)
        goal = desired[neighbours] - desired[i]
        desired_bearings = goal / np.linalg.norm(goal, axis=1, keepdims=True)
        ranged = [(min(i, j), max(i, j)) in range_edges for j in neighbours]
        ranges = np.where(ranged, np.linalg.norm(offsets, axis=1), np.nan)
        targets = np.linalg.norm(goal, axis=1)
        if range_edges:
            params = BearingDistanceParams(gain=1.3, dimension=dimension)
            velocities[i] = bearing_distance_velocity(bearings, desired_bearings, -bearings, ranges, targets, params)
        else:
            params = BearingFormationParams(gain=1.3, dimension=dimension)
            velocities[i] = bearing_formation_velocity(bearings, desired_bearings, -bearings, params)
    return velocities


@pytest.mark.parametrize("dimension, range_edges", [(2, ()), (3, ()), (3, ((0, 1),)), (2, ((1, 2),))])
def test_vectorised_velocities_match_per_agent_laws(dimension, range_edges):
    rng = np.random.default_rng(3)
    desired = formation_points("polygon", 6, dimension, 1.0)
    positions = rng.standard_normal((6, 3))
    if dimension == 2:
        positions[:, 2] = rng.standard_normal(6) * 0.1  # z is ignored in 2-D
    edges = edges_from_spec("knn:3", desired)
    law = "bearing_distance" if range_edges else "bearing"
    fast = formation_velocities(positions, desired, edges, law=law, gain=1.3, dimension=dimension, range_edges=range_edges)
    np.testing.assert_allclose(fast, _reference_velocities(positions, desired, edges, dimension, set(range_edges)), atol=1e-12)


def _random_start(rng, desired, dimension, spread_m=3.0):
    start = rng.uniform(-spread_m, spread_m, desired.shape)
    if dimension == 2:
        start[:, 2] = 0.0
    return start - start.mean(axis=0) + desired.mean(axis=0)


def test_unsaturated_bearing_law_keeps_centroid_fixed():
    desired = formation_points("polygon", 5, 3, 1.0)
    edges = edges_from_spec("knn:3", desired)
    start = _random_start(np.random.default_rng(9), desired, 3) + np.array([1.0, 2.0, 3.0])
    out = simulate_bearing_formation(start, desired, edges, max_speed_mps=1e3, dt_s=0.005, steps=400, dimension=3)
    assert np.abs(out["velocities"]).max() > 0.5
    np.testing.assert_allclose(out["positions"][-1].mean(axis=0), start.mean(axis=0), atol=1e-12)


def test_seven_agents_2d_bearing_only_converges_and_keeps_scale():
    desired = formation_points("polygon", 7, 2, 2.0)
    edges = edges_from_spec("knn:4", desired)
    assert bearing_rigidity(desired, edges, 2).rigid
    for seed in range(4):
        start = _random_start(np.random.default_rng(seed), desired, 2)
        out = simulate_bearing_formation(start, desired, edges, gain=1.0, max_speed_mps=1.0, dt_s=0.05, steps=600, dimension=2)
        assert out["bearing_error_deg"][0].max() > 30.0
        assert out["bearing_error_deg"][-1].max() < 0.05
        assert np.linalg.norm(out["positions"][-1].mean(axis=0) - start.mean(axis=0)) < 0.5  # saturation breaks symmetry
        assert out["scale_m"][-1] > 0.15 * out["scale_m"][0]
        assert np.all(out["positions"][:, :, 2] == 0.0)


def test_seven_agents_2d_knn3_is_rigid_but_slower():
    desired = formation_points("polygon", 7, 2, 2.0)
    edges = edges_from_spec("knn:3", desired)
    assert bearing_rigidity(desired, edges, 2).rigid
    start = _random_start(np.random.default_rng(0), desired, 2)
    out = simulate_bearing_formation(start, desired, edges, dt_s=0.05, steps=3000, dimension=2)
    errors = out["bearing_error_deg"].max(axis=1)
    assert errors[600] > 0.05 and errors[-1] < 0.05


@pytest.mark.parametrize("count, k", [(7, 3), (11, 4)])
def test_3d_crown_converges(count, k):
    desired = formation_points("polygon", count, 3, 2.0)
    edges = edges_from_spec(f"knn:{k}", desired)
    assert bearing_rigidity(desired, edges, 3).rigid
    start = _random_start(np.random.default_rng(5), desired, 3)
    out = simulate_bearing_formation(start, desired, edges, dt_s=0.05, steps=1500, dimension=3)
    assert out["bearing_error_deg"][-1].max() < 0.05


def test_range_edge_fixes_the_scale():
    desired = formation_points("polygon", 5, 2, 1.5)
    edges = edges_from_spec("knn:3", desired)
    start = _random_start(np.random.default_rng(1), desired, 2)
    out = simulate_bearing_formation(
        start, desired, edges, law="bearing_distance", range_edges=[edges[0]], dt_s=0.05, steps=1500, dimension=2
    )
    assert out["bearing_error_deg"][-1].max() < 0.01
    assert out["range_edge_error_m"][-1, 0] < 1e-3
    assert out["distance_error_m"][-1].max() < 1e-3


def test_leader_moves_and_followers_keep_formation():
    desired = formation_points("polygon", 3, 3, 1.0)
    edges = edges_from_spec("complete", desired)
    out = simulate_bearing_formation(
        desired.copy(), desired, edges, law="bearing_distance", range_edges=edges, steps=400, dimension=3,
        leaders={0: np.array([0.1, 0.0, 0.05])},
    )
    np.testing.assert_allclose(out["positions"][-1, 0] - desired[0], [2.0, 0.0, 1.0], atol=1e-9)
    assert out["bearing_error_deg"][-1].max() < 2.0
    assert out["distance_error_m"][-1].max() < 0.05


def test_noise_needs_rng_and_perturbation_has_requested_size():
    desired = formation_points("polygon", 4, 2, 1.0)
    with pytest.raises(ValueError, match="needs rng"):
        simulate_bearing_formation(desired, desired, [(0, 1)], bearing_noise_rad=0.01, steps=1)
    rng = np.random.default_rng(0)
    bearings = np.tile([1.0, 0.0, 0.0], (20000, 1))
    noisy = perturb_bearings(bearings, 0.02, 3, rng)
    angles = np.arccos(np.clip(noisy @ [1.0, 0.0, 0.0], -1, 1))
    np.testing.assert_allclose(np.sqrt(np.mean(angles**2)), 0.02, rtol=0.03)
    np.testing.assert_allclose(np.linalg.norm(noisy, axis=1), 1.0)
    with pytest.raises(ValueError, match="law must be"):
        simulate_bearing_formation(desired, desired, [(0, 1)], law="distance", steps=1)
