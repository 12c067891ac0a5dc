"""Synthetic bearings and ranges: exact without noise, the configured spread with it."""

import math

import numpy as np
import pytest

from sim.sensing import relative_measurements


def _rotation_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rotation_x(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


POSITIONS_M = np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [0.0, 3.0, 2.0]])
ROTATIONS = np.stack((_rotation_z(math.pi / 2), _rotation_x(0.3) @ _rotation_z(-0.4), np.eye(3)))


def test_noiseless_bearings_are_exact_in_body_frame_and_ranges_follow_pairs():
    edges = [(0, 1), (1, 0), (0, 2), (2, 1)]
    result = relative_measurements(
        POSITIONS_M, ROTATIONS, edges, {(0, 1), (1, 2)}, 0.0, 0.0, np.random.default_rng(0)
    )
    assert sorted(result) == [0, 1, 2]
    assert [j for j, _, _ in result[0]] == [1, 2]
    j, bearing_body, range_m = result[0][0]
    # Vehicle 0 faces +y, so a neighbour at +x world lies on its right: body -y.
    np.testing.assert_allclose(bearing_body, [0.0, -1.0, 0.0], atol=1e-12)
    assert range_m == pytest.approx(2.0)
    for i, entries in result.items():
        for j, bearing_body, range_m in entries:
            truth_world = (POSITIONS_M[j] - POSITIONS_M[i]) / np.linalg.norm(POSITIONS_M[j] - POSITIONS_M[i])
            np.testing.assert_allclose(ROTATIONS[i] @ bearing_body, truth_world, atol=1e-12)
            if (min(i, j), max(i, j)) in {(0, 1), (1, 2)}:
                assert range_m == pytest.approx(np.linalg.norm(POSITIONS_M[j] - POSITIONS_M[i]))
            else:
                assert math.isnan(range_m)


def test_noise_spreads_match_the_configured_sigmas():
    sigma_rad, sigma_rel = 0.02, 0.05
    edges = [(0, 1), (1, 0), (0, 2), (2, 1)] * 500
    rng = np.random.default_rng(42)
    result = relative_measurements(POSITIONS_M, ROTATIONS, edges, {(0, 1)}, sigma_rad, sigma_rel, rng)
    angles_rad, range_errors = [], []
    for i, entries in result.items():
        for j, bearing_body, range_m in entries:
            truth_body = ROTATIONS[i].T @ (POSITIONS_M[j] - POSITIONS_M[i])
            distance_m = np.linalg.norm(truth_body)
            assert np.linalg.norm(bearing_body) == pytest.approx(1.0)
            angles_rad.append(math.acos(min(1.0, float(bearing_body @ truth_body / distance_m))))
            if not math.isnan(range_m):
                range_errors.append(range_m / distance_m - 1.0)
    # The angle to truth is |N(0, sigma)|: its RMS is sigma.
    assert math.sqrt(np.mean(np.square(angles_rad))) == pytest.approx(sigma_rad, rel=0.1)
    assert len(range_errors) == 1000
    assert np.std(range_errors) == pytest.approx(sigma_rel, rel=0.1)
    assert abs(np.mean(range_errors)) < 3 * sigma_rel / math.sqrt(1000)


def test_seeded_runs_repeat_and_bad_inputs_are_rejected():
    args = (POSITIONS_M, ROTATIONS, [(0, 1), (2, 0)], set(), 0.1, 0.1)
    first = relative_measurements(*args, np.random.default_rng(7))
    second = relative_measurements(*args, np.random.default_rng(7))
    np.testing.assert_array_equal(first[0][0][1], second[0][0][1])
    with pytest.raises(ValueError, match="edges"):
        relative_measurements(POSITIONS_M, ROTATIONS, [(0, 0)], set(), 0.0, 0.0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rotations_world_body"):
        relative_measurements(POSITIONS_M, ROTATIONS[:2], [(0, 1)], set(), 0.0, 0.0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="bearing_noise_rad"):
        relative_measurements(POSITIONS_M, ROTATIONS, [(0, 1)], set(), -1.0, 0.0, np.random.default_rng(0))
