"""The built-in `flocking` law (agent.flocking_law): robots whose straight paths cross, run tick by tick on their own
measured relative positions, keep the safety distance D_c; with a negligible D_c the same run brings them together
(the control experiment); a graph edge without a range is refused at setup."""

import math

import numpy as np
import pytest

from agent.algorithm import Measurement, Observation
from agent.flocking_law import FlockingLaw

DT_S = 0.05


def _closest_approach_m(safety_distance_m: float) -> float:
    # 0 and 1 swap sides (a head-on crossing, slightly off-axis), 2 and 3 cross their paths at right angles
    start = np.array([[-2.0, 0.05, 0.0], [2.0, -0.05, 0.0], [0.0, -2.0, 0.0], [0.05, 2.0, 0.0]])
    desired = np.array([[1.5, 0.0, 0.0], [-1.5, 0.0, 0.0], [0.0, 1.5, 0.0], [0.0, -1.5, 0.0]])
    params = {"gain": 0.5, "cbf_gain": 1.0, "safety_distance_m": safety_distance_m, "range_neighbours": (0, 1, 2, 3)}
    laws = [FlockingLaw(agent_id=i, neighbours=tuple(j for j in range(4) if j != i), desired_positions_m=desired,
                        params=params, dimension=2) for i in range(4)]
    x, closest = start.copy(), math.inf
    for step in range(300):
        velocities = []
        for i, law in enumerate(laws):
            rows = []
            for j in law.neighbours:
                delta = x[j] - x[i]
                r = float(np.linalg.norm(delta))
                rows.append(Measurement(j, tuple(delta / r), r))
            obs = Observation(step * DT_S, step, tuple(x[i]), (0.0, 0.0, 0.0), np.eye(3), tuple(rows), {})
            velocities.append(np.clip(law.velocity(obs), -1.0, 1.0))
        x = x + DT_S * np.array(velocities)
        closest = min(closest, min(np.linalg.norm(x[i] - x[j]) for i in range(4) for j in range(i + 1, 4)))
    assert laws[0].solver.solves == 300
    return closest


def test_crossing_robots_keep_the_safety_distance_and_collide_without_it():
    assert _closest_approach_m(0.5) >= 0.5 - 0.02
    assert _closest_approach_m(0.01) < 0.2


def test_a_neighbour_without_a_range_is_refused():
    with pytest.raises(ValueError, match="needs a range to every neighbour"):
        FlockingLaw(agent_id=0, neighbours=(1,), desired_positions_m=np.zeros((2, 3)),
                    params={"gain": 1.0, "range_neighbours": ()}, dimension=2)
