"""The [target] of the world (sim.target): seeded paths, and measurements only within sensing range."""

import math

import numpy as np
import pytest

from sim.target import Target, TargetSpec


def test_random_walk_is_seeded_and_diffuses_at_q_m2_per_s():
    spec = TargetSpec(path="random_walk", process_noise=10.0)
    a, b = Target(spec, 0.05, seed=4), Target(spec, 0.05, seed=4)
    path = np.array([a.advance_to(k).copy() for k in range(2000)])
    np.testing.assert_array_equal(path[-1], b.advance_to(1999))
    steps = np.diff(path, axis=0)
    assert np.std(steps) == pytest.approx(math.sqrt(10.0 * 0.05), rel=0.05)  # w ~ N(0, q dt I2)
    assert not np.array_equal(path[-1], Target(spec, 0.05, seed=5).advance_to(1999))


def test_circle_and_line_move_at_their_speed():
    circle = Target(TargetSpec(path="circle", center_m=(1.0, 2.0), radius_m=4.0, speed_mps=2.0), 0.1, seed=0)
    points = np.array([circle.advance_to(k).copy() for k in range(50)])
    np.testing.assert_allclose(np.linalg.norm(points - [1.0, 2.0], axis=1), 4.0)
    assert np.linalg.norm(np.diff(points, axis=0), axis=1).mean() == pytest.approx(0.2, rel=0.01)
    line = Target(TargetSpec(path="line", speed_mps=0.5, every_steps=2), 0.1, seed=0)
    np.testing.assert_allclose(line.advance_to(10), [0.5 * 10 * 0.2, 0.0])
    assert line.iteration_at(4) == 2 and line.iteration_at(5) is None


def test_only_robots_within_sensing_range_measure_it_with_their_noise():
    target = Target(TargetSpec(sensing_range_m=3.0, measurement_noise_m=0.5), 0.05, seed=1)
    target.advance_to(0)
    rows = [target.measure(np.array([[1.0, 1.0, 0.0], [10.0, 0.0, 0.0]])) for _ in range(400)]
    assert all(r[1] == [] for r in rows)
    near = np.array([r[0] for r in rows])
    assert np.std(near) == pytest.approx(0.5, rel=0.1) and np.abs(near.mean(axis=0)).max() < 0.1
