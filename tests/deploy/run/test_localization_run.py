"""Tron's acceptance figures live: 10 robots on knn:4 in 3-D, each in its own odometry frame, 0.5 deg bearing noise
and 30 % share loss, estimate their rotations (eq. 13/15) and positions (eq. 16 + 22, ranges on every edge) in a
common frame; the summary compares them with the truth and with a centralized least-squares solution of the same
measurements (the agents' last shares, kept by the supervisor)."""

import pytest

from tests.deploy.conftest import summary, zenflock

pytestmark = pytest.mark.processes

SCENARIO = """
name = "localize10"
seed = 2
duration_s = 15.0
dimension = 3
mode = "lockstep"
[agents]
count = 10
vehicle = "point"
initial = "random"
initial_spread_m = 4.0
per_process = 10
static = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
[graph]
edges = "knn:4"
[formation]
shape = "polygon"
scale_m = 3.0
[sensing]
bearing_noise_deg = 0.5
range_edges = "all"
[network]
loss = 0.3
[estimation]
frame = "local"
rotation = "consensus"
position = "bearing_distance"
[world]
record = false
"""


def test_rotations_and_bearing_distance_positions_in_a_common_frame(tmp_path):
    path = tmp_path / "localize10.toml"
    path.write_text(SCENARIO)
    done = zenflock("run", str(path), "--out", str(tmp_path / "run"), "--quiet", timeout_s=150)
    assert done.returncode == 0, done.stderr[-2000:]
    estimation = summary(tmp_path / "run")["estimation"]
    assert estimation["agents"] == 10
    assert estimation["rotation_error_deg"]["median"] <= 1.0
    assert estimation["rotation_error_deg"]["max"] <= 3.0
    position = estimation["position_error_m"]
    assert position["centralized_rmse"] > 0
    assert position["rmse"] <= 1.2 * position["centralized_rmse"]
