"""Synthetic bearings and ranges: exact without noise, the configured spread with it."""

import math

import numpy as np
import pytest

from sim.sensing import perturb_bearings, relative_measurement_rows, relative_measurements


def _rotation_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rotation_x(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _reference_perturb_bearings(bearings, noise_rad, rng):
    """The plain perturb_bearings (numpy row reductions) that the optimised one must match bit for bit."""
    count = bearings.shape[0]
    if noise_rad == 0.0 or count == 0:
        return bearings.copy()
    angles_rad = rng.normal(0.0, noise_rad, size=count)
    random_vectors = rng.normal(size=(count, 3))
    perpendicular = random_vectors - (random_vectors * bearings).sum(axis=1, keepdims=True) * bearings
    perpendicular /= np.linalg.norm(perpendicular, axis=1, keepdims=True)
    return np.cos(angles_rad)[:, None] * bearings + np.sin(angles_rad)[:, None] * perpendicular


def _reference_relative_measurements(positions_m, rotations_world_body, edges_directed, range_pairs,
                                     bearing_noise_rad, range_noise_rel, rng):
    """The plain per-edge implementation that relative_measurement_rows and relative_measurements replace."""
    positions = np.asarray(positions_m, dtype=float)
    rotations = np.asarray(rotations_world_body, dtype=float)
    count = positions.shape[0] if positions.ndim == 2 else -1
    if positions.shape != (count, 3):
        raise ValueError(f"positions_m must have shape (N, 3): got {positions.shape}")
    if rotations.shape != (count, 3, 3):
        raise ValueError(f"rotations_world_body must have shape ({count}, 3, 3): got {rotations.shape}")
    if not (math.isfinite(bearing_noise_rad) and bearing_noise_rad >= 0.0):
        raise ValueError(f"bearing_noise_rad must be finite and >= 0: got {bearing_noise_rad}")
    if not (math.isfinite(range_noise_rel) and range_noise_rel >= 0.0):
        raise ValueError(f"range_noise_rel must be finite and >= 0: got {range_noise_rel}")
    edges = np.asarray(edges_directed, dtype=np.int64).reshape(-1, 2)
    if edges.size and (edges.min() < 0 or edges.max() >= count or np.any(edges[:, 0] == edges[:, 1])):
        bad = [(int(i), int(j)) for i, j in edges if not (0 <= i < count and 0 <= j < count and i != j)]
        raise ValueError(f"edges must join two different vehicles in 0..{count - 1}: got {bad}")
    observers, targets = edges[:, 0], edges[:, 1]
    offsets_world_m = positions[targets] - positions[observers]
    distances_m = np.linalg.norm(offsets_world_m, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        bearings_world = offsets_world_m / distances_m[:, None]
    bearings_world[distances_m < 1e-9] = np.nan
    bearings_body = np.einsum("eji,ej->ei", rotations[observers], bearings_world)
    bearings_body = _reference_perturb_bearings(bearings_body, bearing_noise_rad, rng)
    has_range = np.array(
        [(min(i, j), max(i, j)) in range_pairs for i, j in edges.tolist()], dtype=bool
    ).reshape(-1)
    range_noise = rng.normal(0.0, range_noise_rel, size=len(edges)) if range_noise_rel > 0.0 else 0.0
    ranges_m = np.where(has_range, distances_m * (1.0 + range_noise), np.nan)
    measurements = {i: [] for i in range(count)}
    for edge, (i, j) in enumerate(edges.tolist()):
        measurements[i].append((j, bearings_body[edge], float(ranges_m[edge])))
    return measurements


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


def _random_rotations(count: int, rng: np.random.Generator) -> np.ndarray:
    quaternions = rng.normal(size=(count, 4))
    w, x, y, z = (quaternions / np.linalg.norm(quaternions, axis=1, keepdims=True)).T
    return np.stack((
        np.stack((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)), axis=-1),
        np.stack((2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)), axis=-1),
        np.stack((2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)), axis=-1),
    ), axis=1)


def _random_scene(count: int, dimension: int, seed: int, shuffled: bool):
    rng = np.random.default_rng(seed)
    positions_m = np.zeros((count, 3))
    positions_m[:, :dimension] = rng.uniform(-5.0, 5.0, (count, dimension))
    positions_m[1] = positions_m[0]  # a coincident pair: its bearings are NaN
    if dimension == 2:
        rotations = np.stack([_rotation_z(a) for a in rng.uniform(-math.pi, math.pi, count)])
    else:
        rotations = _random_rotations(count, rng)
    edges = [(i, j) for i in range(count) for j in rng.choice(count, 3, replace=False).tolist() if j != i]
    edges += [(0, 1), (1, 0)]
    if shuffled:  # observers not grouped, some repeated edges
        edges = [edges[k] for k in rng.permutation(len(edges))] + edges[:3]
    return positions_m, rotations, edges


def _assert_rows_equal(rows, reference, count):
    assert len(rows) == count and sorted(reference) == list(range(count))
    for i in range(count):
        assert [j for j, _, _ in rows[i]] == [j for j, _, _ in reference[i]]
        for (_, bearing, range_m), (_, bearing_ref, range_ref) in zip(rows[i], reference[i]):
            assert all(type(v) is float for v in bearing) and type(range_m) is float
            np.testing.assert_array_equal(np.array(bearing), bearing_ref)
            np.testing.assert_array_equal(range_m, range_ref)


@pytest.mark.parametrize("dimension", [2, 3])
@pytest.mark.parametrize("ranged", [False, True])
@pytest.mark.parametrize("shuffled", [False, True])
def test_rows_equal_the_reference_implementation_draw_for_draw(dimension, ranged, shuffled):
    count = 40
    positions_m, rotations, edges = _random_scene(count, dimension, seed=dimension + 2 * ranged, shuffled=shuffled)
    undirected = sorted({(min(i, j), max(i, j)) for i, j in edges})
    range_pairs = frozenset(undirected[::2]) if ranged else frozenset()
    for noise in ((0.0, 0.0), (0.03, 0.05)):
        rng_new, rng_old, rng_wrapped = (np.random.default_rng(11) for _ in range(3))
        for step in range(3):  # later steps use the cached edge plan
            moved_m = positions_m + 0.1 * step
            rows = relative_measurement_rows(moved_m, rotations, edges, range_pairs, *noise, rng_new)
            reference = _reference_relative_measurements(moved_m, rotations, edges, set(range_pairs), *noise, rng_old)
            _assert_rows_equal(rows, reference, count)
            wrapped = relative_measurements(moved_m, rotations, edges, set(range_pairs), *noise, rng_wrapped)
            assert sorted(wrapped) == list(range(count))
            for i in range(count):
                assert [j for j, _, _ in wrapped[i]] == [j for j, _, _ in reference[i]]
                for (_, b, r), (_, b_ref, r_ref) in zip(wrapped[i], reference[i]):
                    assert isinstance(b, np.ndarray) and type(r) is float
                    np.testing.assert_array_equal(b, b_ref)
                    np.testing.assert_array_equal(r, r_ref)
        # the generators stayed in step: the same draws were made
        assert rng_new.random() == rng_old.random() == rng_wrapped.random()


def test_perturb_bearings_matches_the_reference_bit_for_bit():
    for count in (1, 2, 3, 7, 500):
        rng = np.random.default_rng(count)
        bearings = rng.normal(size=(count, 3)) * 10.0 ** rng.uniform(-3, 3, size=(count, 1))
        bearings /= np.linalg.norm(bearings, axis=1, keepdims=True)
        for noise_rad in (0.0, 0.01, 0.5):
            first, second = np.random.default_rng(3), np.random.default_rng(3)
            np.testing.assert_array_equal(
                perturb_bearings(bearings, noise_rad, first), _reference_perturb_bearings(bearings, noise_rad, second)
            )


def test_a_changed_edge_list_or_range_set_is_noticed():
    count = 12
    positions_m, rotations, edges = _random_scene(count, 3, seed=5, shuffled=False)
    range_pairs = {(min(i, j), max(i, j)) for i, j in edges[:4]}
    args = (0.0, 0.0, np.random.default_rng(0))

    def check():
        rows = relative_measurement_rows(positions_m, rotations, edges, range_pairs, *args)
        reference = _reference_relative_measurements(positions_m, rotations, edges, range_pairs, *args)
        _assert_rows_equal(rows, reference, count)

    check()
    edges.append((5, 3))
    check()
    edges[0] = (edges[0][1], edges[0][0])
    check()
    range_pairs.add((min(edges[-1]), max(edges[-1])))
    check()
    range_pairs.clear()
    check()
    with pytest.raises(ValueError, match="edges"):  # a cached list is validated again once it changes
        edges.append((2, 2))
        relative_measurement_rows(positions_m, rotations, edges, range_pairs, *args)
    with pytest.raises(ValueError, match="edges"):  # and against a different vehicle count
        relative_measurement_rows(positions_m[:5], rotations[:5], edges[:-1], range_pairs, *args)


def test_rows_reject_bad_inputs_like_the_reference():
    rng = np.random.default_rng(0)
    bad_calls = [
        (POSITIONS_M, ROTATIONS, [(0, 0)], set(), 0.0, 0.0),
        (POSITIONS_M, ROTATIONS, [(0, 3)], set(), 0.0, 0.0),
        (POSITIONS_M, ROTATIONS[:2], [(0, 1)], set(), 0.0, 0.0),
        (POSITIONS_M[:, :2], ROTATIONS, [(0, 1)], set(), 0.0, 0.0),
        (POSITIONS_M, ROTATIONS, [(0, 1)], set(), -1.0, 0.0),
        (POSITIONS_M, ROTATIONS, [(0, 1)], set(), 0.0, math.nan),
    ]
    for call in bad_calls:
        with pytest.raises(ValueError) as expected:
            _reference_relative_measurements(*call, rng)
        with pytest.raises(ValueError) as got:
            relative_measurement_rows(*call, rng)
        assert str(got.value) == str(expected.value)
    assert relative_measurement_rows(POSITIONS_M, ROTATIONS, [], set(), 0.1, 0.1, rng) == [[], [], []]
