"""`[leader]` in a running swarm: the leader moves at leader.velocity_mps and the formation follows it (lockstep)."""

import numpy as np
import pytest

from tests.deploy.conftest import summary, zenflock
from tests.deploy.run.run_log import at, truth_positions

pytestmark = pytest.mark.processes

LEADER_VELOCITY_MPS = (0.15, 0.05)
DURATION_S = 10.0

SCENARIO = f"""
name = "leader3"
seed = 4
duration_s = {DURATION_S}
dimension = 2
mode = "lockstep"
[agents]
count = 3
vehicle = "point"
initial = [[0.0, 0.0], [-1.732, 1.0], [-1.732, -1.0]]  # the formation already: only the leader moves it
[graph]
edges = "complete"
[formation]
shape = "points"
points = [[0.0, 0.0], [-1.732, 1.0], [-1.732, -1.0]]
[sensing]
range_edges = [[0, 1], [1, 2], [0, 2]]
[control]
law = "bearing_distance"
rate_hz = 20.0
max_speed_mps = 1.0
"""


def test_the_formation_follows_a_leader_moving_at_its_velocity(tmp_path):
    """The swarm starts in its 2 m triangle; agent 0 moves at 0.15, 0.05 m/s for 10 s (1.58 m); agents 1 and 2 keep
    the triangle, so they move with it (without [leader] nobody moves: it is the formation already)."""
    path = tmp_path / "leader3.toml"
    path.write_text(SCENARIO + f"[leader]\nagent = 0\nvelocity_mps = {list(LEADER_VELOCITY_MPS)}\n")
    out = tmp_path / "run"
    result = zenflock("run", str(path), "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr[-2000:]
    times, positions = truth_positions(out)
    assert times[-1] == pytest.approx(DURATION_S, abs=0.1)
    start, end = at(times, positions, 0.0)[:, :2], at(times, positions, DURATION_S)[:, :2]
    leader_moved = end[0] - start[0]
    expected = np.array(LEADER_VELOCITY_MPS) * (times[-1] - times[0])
    assert leader_moved == pytest.approx(expected, abs=0.05)  # lockstep: the velocity, one step of delay at most
    for follower in (1, 2):  # each follower travelled with the leader: its offset from the leader kept its length
        moved = end[follower] - start[follower]
        assert np.dot(moved, expected) / np.dot(expected, expected) > 0.7, (follower, moved, expected)
    sides = [np.linalg.norm(end[i] - end[j]) for i, j in ((0, 1), (1, 2), (0, 2))]
    assert sides == pytest.approx([2.0, 2.0, 2.0], abs=0.15), sides  # still the 2 m triangle while moving
    s = summary(out)
    assert s["alive_at_end"] == 3
    # a proportional law following a ramp lags by a constant: measured 1.8 deg, 0.05 m (not `converged`, 1 deg)
    assert s["final_bearing_error_deg"]["max"] < 4.0 and s["final_distance_error_m"]["max"] < 0.12
