"""Safety on proximity, not only on the formation graph (issue 30): robots that are not graph neighbours, heading for
each other, run tick by tick on their own measurements through the flocking law and the CBF safety filter. With the
proximity list the barrier keeps them D_c apart; with graph-only rows (no proximity list) the same run brings them
closer (the control experiment). Plus what the barrier's rows are made of (agent.safety_filter.barrier_positions_m)."""

import math

import numpy as np
import pytest

from agent.algorithm import Measurement, Observation
from agent.config import AgentConfig
from agent.flocking_law import FlockingLaw
from agent.laws import BearingLaw
from agent.links.readings import Measurement as Sensed
from agent.safety_filter import SafetyFilter, barrier_positions_m
from control.formation_shapes import formation_points
from control.graphs import edges_from_spec, neighbour_lists
from control.saturation import saturate_speed
from scipy.spatial.transform import Rotation

DT_S = 0.05
TOLERANCE_M = 0.02


def _observation(x, i, neighbours, radius_m, step, rotation=np.eye(3)):
    """Agent i's observation: ranged bearings to its graph neighbours (world frame) and, within radius_m, everyone in
    its proximity list (body frame)."""
    rows = []
    for j in neighbours:
        d = x[j] - x[i]
        r = float(np.linalg.norm(d))
        rows.append(Measurement(j, tuple(d / r), r))
    nearby = []
    for j in range(len(x)):
        d = x[j] - x[i]
        r = float(np.linalg.norm(d))
        if j != i and r <= radius_m:
            nearby.append(Sensed(j, tuple(rotation.T @ (d / r)), r))
    return Observation(step * DT_S, step, tuple(x[i]), (0.0, 0.0, 0.0), rotation, tuple(rows), {},
                       nearby=tuple(nearby))


def _closest(x):
    return min(float(np.linalg.norm(x[i] - x[j])) for i in range(len(x)) for j in range(i + 1, len(x)))


def _flock(start, graph, radius_m, safety_m, steps=160):
    """The flocking law on `graph` (a polygon formation) from `start`: the closest pair over the run (m)."""
    n = len(start)
    desired = formation_points("polygon", n, 2, 3.0)
    neighbours = neighbour_lists(edges_from_spec(graph, desired), n)
    params = {"gain": 0.5, "cbf_gain": 1.0, "safety_distance_m": safety_m}
    laws = [FlockingLaw(agent_id=i, neighbours=tuple(neighbours[i]), desired_positions_m=desired,
                        params={**params, "range_neighbours": tuple(neighbours[i])}, dimension=2) for i in range(n)]
    x, closest = np.array(start, dtype=float), _closest(start)
    for step in range(steps):
        v = [saturate_speed(np.array(law.velocity(_observation(x, i, law.neighbours, radius_m, step))), 1.0)
             for i, law in enumerate(laws)]
        x = x + DT_S * np.array(v)
        closest = min(closest, _closest(x))
    return closest


# Robots 0 and 4 of an 8-robot octagon are opposite (not knn:3 or knn:4 neighbours); each starts on the other's
# side, so their sync terms drive them straight at each other; the rest start at their places.
def _swap_start(n=8, radius_m=3.0):
    desired = formation_points("polygon", n, 2, radius_m)
    start = desired.copy()
    start[0], start[4] = desired[4] + [0.0, 0.03, 0.0], desired[0] - [0.0, 0.03, 0.0]
    return start


@pytest.mark.slow
@pytest.mark.parametrize("graph", ["knn:3", "knn:4"])
def test_flocking_keeps_robots_that_are_not_graph_neighbours_apart_and_graph_rows_alone_do_not(graph):
    start = _swap_start()
    desired = formation_points("polygon", 8, 2, 3.0)
    assert 4 not in neighbour_lists(edges_from_spec(graph, desired), 8)[0]
    d_c = 0.6
    assert _flock(start, graph, 3.0, d_c) >= d_c - TOLERANCE_M
    assert _flock(start, graph, 0.0, d_c) < d_c - TOLERANCE_M  # graph-only rows: they meet


def _cross(radius_m, safety="cbf"):
    """scenarios/crossing.toml tick by tick: 0 and 1 swap sides under the bearing law, each seeing only the static
    anchors 2 and 3 (not each other); the CBF safety filter on every velocity. The closest pair (m)."""
    desired = np.array([[2.0, 0.0, 0.0], [-2.0, 0.0, 0.0], [0.0, -3.0, 0.0], [0.0, 3.0, 0.0]])
    x = np.array([[-2.0, 0.05, 0.0], [2.0, -0.05, 0.0], [0.0, -3.0, 0.0], [0.0, 3.0, 0.0]])
    neighbours = ((2, 3), (2, 3))
    laws = [BearingLaw(agent_id=i, neighbours=neighbours[i], desired_positions_m=desired, params={"gain": 1.0},
                       dimension=2) for i in range(2)]
    filters = [SafetyFilter(AgentConfig(agent_id=i, swarm="s", count=4, neighbours=neighbours[i],
                                        desired_positions_m=tuple(map(tuple, desired)), safety=safety,
                                        safety_distance_m=0.5)) for i in range(2)]
    closest = _closest(x)
    for step in range(200):
        v = []
        for i in range(2):
            obs = _observation(x, i, neighbours[i], radius_m, step)
            u = np.array(laws[i].velocity(obs), dtype=float)
            v.append(saturate_speed(filters[i].filter(u, obs), 1.0))
        x[:2] = x[:2] + DT_S * np.array(v)
        closest = min(closest, _closest(x))
    assert np.linalg.norm(x[0] - desired[0]) < 0.3  # and they still swap sides
    return closest


def test_the_crossing_robots_keep_apart_on_proximity_and_meet_on_graph_rows_alone():
    assert _cross(3.0) >= 0.5 - TOLERANCE_M
    assert _cross(0.0) < 0.5 - TOLERANCE_M


def test_the_barrier_takes_proximity_in_the_laws_frame_and_the_graph_only_for_whom_proximity_missed():
    yaw = Rotation.from_euler("z", 0.8).as_matrix()
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [5.0, 0.0, 0.0]])
    obs = _observation(x, 0, (1, 3), 2.5, 0, rotation=yaw)  # 1 is both; 2 proximity only; 3 graph only (5 m)
    p = barrier_positions_m(obs)
    assert p.shape == (3, 3)
    assert np.allclose(sorted(map(tuple, np.round(p, 9))), sorted(map(tuple, x[1:])))  # world frame, each once
    without_range = obs.replace(measurements=tuple(m._replace(range_m=math.nan) for m in obs.measurements))
    assert np.allclose(sorted(map(tuple, np.round(barrier_positions_m(without_range), 9))),
                       sorted(map(tuple, x[1:3])))
