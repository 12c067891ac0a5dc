"""Vectorised single-integrator batch simulation of the bearing formation laws, for tests, reproductions and benches."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from control.bearing_formation import (
    _unit_rows,
    bearing_gradient_mutual,
    bearing_gradient_own,
    distance_gradient_mutual,
    distance_gradient_own,
)
from control.formation_metrics import bearing_errors_deg, distance_errors_m, formation_scale_m
from control.leader import leader_velocity
from control.saturation import saturate_speeds

LAWS = ("bearing", "bearing_distance")
LeaderCommand = np.ndarray | Callable[[float], np.ndarray]


def perturb_bearings(bearings: np.ndarray, noise_rad: float, dimension: int, rng: np.random.Generator) -> np.ndarray:
    """R^{K x 3} -> R^{K x 3}: each unit bearing tilted by an N(0, noise_rad^2) angle about a random perpendicular axis."""
    if noise_rad == 0.0:
        return bearings
    if dimension == 2:
        perpendicular = np.stack([-bearings[:, 1], bearings[:, 0], np.zeros(len(bearings))], axis=1)
        perpendicular *= rng.choice([-1.0, 1.0], size=(len(bearings), 1))
    else:
        random = rng.standard_normal(bearings.shape)
        perpendicular = random - np.sum(random * bearings, axis=1, keepdims=True) * bearings
    perpendicular /= np.linalg.norm(perpendicular, axis=1, keepdims=True)
    angle_rad = noise_rad * rng.standard_normal((len(bearings), 1))
    return np.cos(angle_rad) * bearings + np.sin(angle_rad) * perpendicular


def _directed(edges: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source, destination and reverse-edge index of both directions of each undirected edge."""
    count = len(edges)
    index = np.asarray(edges, dtype=int).reshape(-1, 2)
    source = np.concatenate([index[:, 0], index[:, 1]])
    destination = np.concatenate([index[:, 1], index[:, 0]])
    reverse = np.concatenate([np.arange(count) + count, np.arange(count)])
    return source, destination, reverse


def formation_velocities(
    positions_m: np.ndarray,
    desired_m: np.ndarray,
    edges: list[tuple[int, int]],
    *,
    law: str,
    gain: float,
    dimension: int,
    range_edges=(),
    distance_gain: float = 1.0,
    bearing_noise_rad: float = 0.0,
    range_noise_m: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """R^{N x 3} x R^{N x 3} x E -> R^{N x 3}: every agent's Tron eq. 7 / 18-20 (/ 23) velocity, before saturation.

    Equals calling bearing_formation_velocity (or bearing_distance_velocity) at each agent with its
    neighbours' measured and mutual bearings; each directed edge measures its own noisy bearing.
    """
    source, destination, reverse = _directed(edges)
    positions = np.asarray(positions_m, dtype=float)
    desired_positions = np.asarray(desired_m, dtype=float)
    measured = _unit_rows(positions[destination] - positions[source], dimension, "bearings")
    desired = _unit_rows(desired_positions[destination] - desired_positions[source], dimension, "desired")
    if bearing_noise_rad > 0.0:
        measured = perturb_bearings(measured, bearing_noise_rad, dimension, rng)
    valid = np.all(np.isfinite(measured), axis=1) & np.all(np.isfinite(desired), axis=1)
    mutual = measured[reverse]
    terms = np.zeros_like(measured)
    terms[valid] = bearing_gradient_own(measured[valid], desired[valid]) + bearing_gradient_mutual(
        mutual[valid], desired[valid]
    )
    if law == "bearing_distance" and len(range_edges):
        count = len(positions)
        pairs = np.sort(np.asarray(range_edges, dtype=int).reshape(-1, 2), axis=1)
        keys = np.minimum(source, destination) * count + np.maximum(source, destination)
        ranged = np.isin(keys, pairs[:, 0] * count + pairs[:, 1]) & valid
        offsets = positions[destination[ranged]] - positions[source[ranged]]
        planar = offsets.copy()
        if dimension == 2:
            planar[:, 2] = 0.0
        ranges_m = np.linalg.norm(planar, axis=1)
        if range_noise_m > 0.0:
            # One range per undirected edge: both directions see the same noisy value.
            noise = range_noise_m * rng.standard_normal(len(edges))
            ranges_m = ranges_m + np.concatenate([noise, noise])[ranged]
        target = desired_positions[destination[ranged]] - desired_positions[source[ranged]]
        if dimension == 2:
            target[:, 2] = 0.0
        targets_m = np.linalg.norm(target, axis=1)
        terms[ranged] += distance_gradient_own(
            measured[ranged], desired[ranged], ranges_m, targets_m, distance_gain
        ) + distance_gradient_mutual(mutual[ranged], desired[ranged], ranges_m, targets_m, distance_gain)
    velocities = np.zeros_like(positions)
    for axis in range(3):
        velocities[:, axis] = -gain * np.bincount(source, weights=terms[:, axis], minlength=len(positions))
    if dimension == 2:
        velocities[:, 2] = 0.0
    return velocities


def simulate_bearing_formation(
    initial_m: np.ndarray,
    desired_m: np.ndarray,
    edges: list[tuple[int, int]],
    *,
    law: str = "bearing",
    gain: float = 1.0,
    max_speed_mps: float = 1.0,
    dt_s: float = 0.05,
    steps: int = 600,
    dimension: int = 3,
    range_edges=(),
    bearing_noise_rad: float = 0.0,
    range_noise_m: float = 0.0,
    distance_gain: float = 1.0,
    leaders: dict[int, LeaderCommand] | None = None,
    rng: np.random.Generator | None = None,
) -> dict:
    """(R^{N x 3}, R^{N x 3}, E) -> trajectory dict: forward-Euler T_i += dt sat(v_i), v_i from Tron eq. 7 / 18-20 / 23.

    leaders maps an agent id to a commanded velocity (m/s, constant or a function of time in s);
    leaders follow it instead of the law. Returns 'time_s' (steps+1,), 'positions' (steps+1, N, 3),
    'velocities' (steps, N, 3), 'bearing_error_deg' (steps+1, E), 'distance_error_m' (steps+1, E)
    without scale alignment, 'shape_distance_error_m' (steps+1, E) after translation + scale
    alignment, 'range_edge_error_m' (steps+1, len(range_edges)), 'scale_m' (steps+1,), 'edges'.
    """
    if law not in LAWS:
        raise ValueError(f"law must be one of {', '.join(LAWS)}: got {law!r}")
    for name, value in (("gain", gain), ("max_speed_mps", max_speed_mps), ("dt_s", dt_s), ("distance_gain", distance_gain)):
        if not np.isfinite(value) or value <= 0.0:
            raise ValueError(f"{name} must be > 0: got {value!r}")
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3: got {dimension!r}")
    if steps < 0:
        raise ValueError(f"steps must be >= 0: got {steps}")
    if bearing_noise_rad < 0.0 or range_noise_m < 0.0:
        raise ValueError(f"noise must be >= 0: got {bearing_noise_rad!r} rad, {range_noise_m!r} m")
    if (bearing_noise_rad > 0.0 or range_noise_m > 0.0) and rng is None:
        raise ValueError("a noisy simulation needs rng (np.random.Generator)")
    positions = np.array(initial_m, dtype=float, copy=True)
    desired = np.asarray(desired_m, dtype=float)
    if positions.shape != desired.shape or positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"initial_m and desired_m must both be (N, 3): got {positions.shape} and {desired.shape}")
    edges = [(int(i), int(j)) for i, j in edges]
    range_edges = [(min(int(i), int(j)), max(int(i), int(j))) for i, j in range_edges]
    edge_set = set(edges)
    missing = [e for e in range_edges if e not in edge_set]
    if missing:
        raise ValueError(f"range edges {missing} are not edges of the graph")
    leaders = dict(leaders or {})
    trajectory = np.zeros((steps + 1, *positions.shape))
    velocity_log = np.zeros((steps, *positions.shape))
    trajectory[0] = positions
    for step in range(steps):
        velocities = formation_velocities(
            positions, desired, edges, law=law, gain=gain, dimension=dimension, range_edges=range_edges,
            distance_gain=distance_gain, bearing_noise_rad=bearing_noise_rad, range_noise_m=range_noise_m, rng=rng,
        )
        velocities = saturate_speeds(velocities, max_speed_mps)
        for agent, command in leaders.items():
            value = command(step * dt_s) if callable(command) else command
            velocities[agent] = leader_velocity(value, dimension)
        positions = positions + dt_s * velocities
        trajectory[step + 1] = positions
        velocity_log[step] = velocities
    return _trajectory_metrics(trajectory, velocity_log, desired, edges, range_edges, dt_s)


def _trajectory_metrics(trajectory, velocity_log, desired, edges, range_edges, dt_s) -> dict:
    steps = trajectory.shape[0] - 1
    bearing_error = bearing_errors_deg(trajectory, desired, edges)
    distance_error = distance_errors_m(trajectory, desired, edges, allow_scale=False)
    shape_error = distance_errors_m(trajectory, desired, edges, allow_scale=True)
    position = {edge: k for k, edge in enumerate(edges)}
    range_index = [position[e] for e in range_edges]
    return {
        "time_s": dt_s * np.arange(steps + 1),
        "positions": trajectory,
        "velocities": velocity_log,
        "bearing_error_deg": bearing_error,
        "distance_error_m": distance_error,
        "shape_distance_error_m": shape_error,
        "range_edge_error_m": distance_error[:, range_index],
        "scale_m": formation_scale_m(trajectory),
        "edges": edges,
        "range_edges": range_edges,
    }
