"""Tests for control.bearing_formation: Tron eq. 7, 18-20, 23 against finite differences of the cost."""

import math

import numpy as np
import pytest

from control.bearing_formation import (
    BearingDistanceParams,
    BearingFormationParams,
    bearing_distance_velocity,
    bearing_formation_velocity,
)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _cost(positions, desired, edges, ranged=(), weight=1.0):
    """Tron eq. 5 with eq. 18 (f_C = 1 - c) over both directions, plus eq. 23 (f_D = w x^2) on ranged edges."""
    total = 0.0
    for i, j in edges:
        for a, b in ((i, j), (j, i)):
            offset = positions[b] - positions[a]
            length = np.linalg.norm(offset)
            t = _unit(desired[b] - desired[a])
            c = t @ offset / length
            total += length * (1.0 - c)
            if (min(a, b), max(a, b)) in ranged:
                total += weight * (length * c - np.linalg.norm(desired[b] - desired[a])) ** 2
    return total


def _agent_inputs(positions, desired, neighbours, i):
    bearings = _unit(positions[neighbours] - positions[i])
    desired_bearings = _unit(desired[neighbours] - desired[i])
    ranges = np.linalg.norm(positions[neighbours] - positions[i], axis=1)
    targets = np.linalg.norm(desired[neighbours] - desired[i], axis=1)
    return bearings, desired_bearings, -bearings, ranges, targets


def _numeric_gradient(function, x, step=1e-6):
    gradient = np.zeros_like(x)
    for index in np.ndindex(x.shape):
        plus, minus = x.copy(), x.copy()
        plus[index] += step
        minus[index] -= step
        gradient[index] = (function(plus) - function(minus)) / (2 * step)
    return gradient


@pytest.mark.parametrize("seed", range(3))
def test_bearing_velocity_is_minus_gain_times_cost_gradient(seed):
    rng = np.random.default_rng(seed)
    positions, desired = rng.standard_normal((5, 3)), rng.standard_normal((5, 3))
    edges = [(0, 1), (0, 2), (0, 3), (1, 2), (2, 4), (3, 4)]
    gradient = _numeric_gradient(lambda p: _cost(p, desired, edges), positions)
    params = BearingFormationParams(gain=0.7, dimension=3)
    for i in range(5):
        neighbours = [j for e in edges for j in e if i in e and j != i]
        bearings, desired_bearings, mutual, _, _ = _agent_inputs(positions, desired, neighbours, i)
        velocity = bearing_formation_velocity(bearings, desired_bearings, mutual, params)
        np.testing.assert_allclose(velocity, -0.7 * gradient[i], rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(bearing_formation_velocity(bearings, desired_bearings, None, params), velocity, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_bearing_distance_velocity_is_minus_gain_times_cost_gradient(seed):
    rng = np.random.default_rng(10 + seed)
    positions, desired = rng.standard_normal((4, 3)), rng.standard_normal((4, 3))
    edges = [(0, 1), (0, 2), (1, 2), (1, 3), (2, 3)]
    ranged = {(0, 1), (2, 3)}
    gradient = _numeric_gradient(lambda p: _cost(p, desired, edges, ranged, 0.5), positions)
    params = BearingDistanceParams(gain=2.0, distance_gain=0.5, dimension=3)
    for i in range(4):
        neighbours = [j for e in edges for j in e if i in e and j != i]
        bearings, desired_bearings, mutual, ranges, targets = _agent_inputs(positions, desired, neighbours, i)
        ranges = np.where([(min(i, j), max(i, j)) in ranged for j in neighbours], ranges, np.nan)
        velocity = bearing_distance_velocity(bearings, desired_bearings, mutual, ranges, targets, params)
        np.testing.assert_allclose(velocity, -2.0 * gradient[i], rtol=1e-6, atol=1e-8)


def test_each_term_is_desired_minus_measured_for_linear_reshaping():
    bearings = np.array([[1.0, 0.0, 0.0]])
    desired = np.array([[0.0, 1.0, 0.0]])
    velocity = bearing_formation_velocity(bearings, desired, None, BearingFormationParams(gain=1.0))
    np.testing.assert_allclose(velocity, -2.0 * (desired[0] - bearings[0]))


def test_mutual_bearing_enters_when_it_differs_from_own():
    bearings = np.array([[1.0, 0.0, 0.0]])
    desired = np.array([[1.0, 0.0, 0.0]])
    mutual = np.array([_unit(np.array([-1.0, 0.1, 0.0]))])
    params = BearingFormationParams()
    np.testing.assert_allclose(bearing_formation_velocity(bearings, desired, None, params), 0.0, atol=1e-15)
    velocity = bearing_formation_velocity(bearings, desired, mutual, params)
    np.testing.assert_allclose(velocity, -(desired[0] + mutual[0]))  # grad phi_ji = t_ij + t~_ji
    assert abs(velocity[1]) > 0.05


def test_nan_rows_are_skipped_and_2d_zeroes_z():
    bearings = np.array([[1.0, 0.0, 0.0], [np.nan, np.nan, np.nan], [0.0, 0.6, 0.8]])
    desired = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    params = BearingFormationParams(dimension=3)
    np.testing.assert_allclose(
        bearing_formation_velocity(bearings, desired, None, params),
        bearing_formation_velocity(bearings[[0, 2]], desired[[0, 2]], None, params),
    )
    planar = bearing_formation_velocity(bearings, desired, None, BearingFormationParams(dimension=2))
    assert planar[2] == 0.0
    np.testing.assert_allclose(planar, [2.0, -2.0, 0.0])  # row 2 projects onto the desired bearing
    assert np.all(bearing_formation_velocity(np.zeros((0, 3)), np.zeros((0, 3)), None, params) == 0.0)


def test_range_nan_falls_back_to_bearing_only():
    bearings = np.array([[1.0, 0.0, 0.0]])
    desired = np.array([[0.6, 0.8, 0.0]])
    bearing_only = bearing_formation_velocity(bearings, desired, None, BearingFormationParams())
    mixed = bearing_distance_velocity(bearings, desired, None, np.array([np.nan]), np.array([1.0]), BearingDistanceParams())
    np.testing.assert_allclose(mixed, bearing_only)
    too_far = bearing_distance_velocity(
        np.array([[1.0, 0, 0]]), np.array([[1.0, 0, 0]]), None, np.array([3.0]), np.array([1.0]), BearingDistanceParams()
    )
    np.testing.assert_allclose(too_far, [8.0, 0.0, 0.0])  # -2 * grad (3 - 1)^2 along -t: move toward j


@pytest.mark.parametrize("kwargs, message", [({"gain": -1.0}, "gain must be > 0: got -1.0"), ({"dimension": 4}, "dimension")])
def test_params_are_validated(kwargs, message):
    with pytest.raises(ValueError, match=message):
        BearingFormationParams(**kwargs)
    with pytest.raises(ValueError, match="distance_gain must be > 0"):
        BearingDistanceParams(distance_gain=0.0)


def test_shape_mismatch_raises():
    with pytest.raises(ValueError, match="2 rows"):
        bearing_formation_velocity(np.eye(3)[:2], np.eye(3), None, BearingFormationParams())


@pytest.mark.parametrize("dimension", [2, 3])
def test_bearing_formation_velocity_equals_the_numpy_reference(dimension):
    """The per-row float version a live agent calls agrees with the vectorised statement, NaN rows included."""
    from control.bearing_formation import bearing_formation_velocity_reference
    rng = np.random.default_rng(11)
    params = BearingFormationParams(gain=0.7, dimension=dimension)
    for trial in range(300):
        k = int(rng.integers(0, 7))
        bearings, desired, mutual = (rng.normal(size=(k, 3)) * rng.uniform(0.5, 2.0) for _ in range(3))
        if k and trial % 3 == 0:
            bearings[rng.integers(k)] = np.nan
            mutual[rng.integers(k)] = np.nan
        if k and trial % 5 == 0:
            desired[rng.integers(k)] = 0.0
        for m in (mutual, None):
            np.testing.assert_allclose(bearing_formation_velocity(bearings, desired, m, params),
                                       bearing_formation_velocity_reference(bearings, desired, m, params),
                                       rtol=1e-12, atol=1e-12)


def _kernel_with_calls(measured, desired_units, mutual, gain, planar):
    """bearing_velocity_rows as it was before its helpers were written out in its loop: the plain reference."""
    from control.bearing_formation import _gradient_own, _unit
    vx = vy = vz = 0.0
    for row_m, d, row_u in zip(measured, desired_units, mutual):
        m = _unit(row_m, planar)
        if m is None or d is None:
            continue
        own = _gradient_own(m, d)
        u = _unit(row_u, planar) if row_u is not None else None
        if u is None:
            other = own
        else:
            g = _gradient_own(u, (-d[0], -d[1], -d[2]))
            other = (-g[0], -g[1], -g[2])
        vx += own[0] + other[0]
        vy += own[1] + other[1]
        vz += own[2] + other[2]
    k = -gain
    return (k * vx, k * vy, 0.0 if planar else k * vz)


@pytest.mark.parametrize("planar", [True, False])
def test_the_written_out_kernel_equals_the_plain_one_bit_for_bit(planar):
    """Unusable rows (NaN, inf, zero), unshared mutual bearings and skipped desired rows included."""
    from control.bearing_formation import bearing_velocity_rows, unit_row
    rng = np.random.default_rng(5)
    for trial in range(2000):
        k = int(rng.integers(0, 7))
        rows = [tuple(float(c) for c in rng.normal(size=3) * rng.uniform(0.1, 3.0)) for _ in range(3 * k)]
        measured, desired, mutual = rows[:k], [unit_row(r, planar) for r in rows[k:2 * k]], rows[2 * k:]
        if k and trial % 3 == 0:
            measured[rng.integers(k)] = (math.nan, 0.0, 1.0)
            mutual[rng.integers(k)] = None
        if k and trial % 5 == 0:
            measured[rng.integers(k)] = (0.0, 0.0, 0.0) if planar else (math.inf, 0.0, 0.0)
            desired[rng.integers(k)] = None
        gain = float(rng.uniform(0.1, 3.0))
        assert bearing_velocity_rows(measured, desired, mutual, gain, planar) == \
            _kernel_with_calls(measured, desired, mutual, gain, planar)
