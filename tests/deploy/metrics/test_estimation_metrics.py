"""The summary's `estimation` block: reported rotations against the local frames' truth, up to one global rotation."""

from types import SimpleNamespace

import numpy as np

from control.so3 import rotation_z
from deploy.metrics.estimation import estimation_summary, true_rotations
from deploy.scenario import parse_scenario


def _record(estimates, alive):
    scenario = parse_scenario({"seed": 4, "agents": {"count": 4}, "estimation": {"frame": "local"}})
    plan = SimpleNamespace(scenario=scenario)
    return SimpleNamespace(plan=plan, estimates=estimates, alive_at_end=alive, times_s=[], positions_m=[],
                           last_shares={})


def test_a_gauge_rotated_truth_has_no_error_and_an_off_agent_is_measured():
    truth = true_rotations(_record([], []).plan)
    assert not np.allclose(truth[0], truth[1])  # the seeded odometry yaws differ
    gauge = rotation_z(0.7)
    exact = [(1.0, i, (truth[i] @ gauge).ravel().tolist(), []) for i in range(4)]
    block, series = estimation_summary(_record(exact, [0, 1, 2, 3]))
    assert block["agents"] == 4 and block["rotation_error_deg"]["max"] < 1e-9
    off = exact + [(2.0, 2, (truth[2] @ rotation_z(np.radians(12.0)) @ gauge).ravel().tolist(), [])]
    block, series = estimation_summary(_record(off, [0, 1, 2, 3]))
    assert 6.0 < block["rotation_error_deg"]["max"] < 12.0  # the best gauge shares the 12 deg among the agents
    assert len(series["times_s"]) == 2
    # an agent dead at the end does not count
    block, _ = estimation_summary(_record(off, [0, 1, 3]))
    assert block["agents"] == 3 and block["rotation_error_deg"]["max"] < 1e-9


def test_no_estimates_no_block():
    assert estimation_summary(_record([], [0, 1]))[0] is None


def test_bad_estimation_values_are_one_line_errors_naming_the_key():
    import pytest

    from deploy.scenario import ScenarioError
    for estimation, key in (({"frame": "global"}, "estimation.frame"), ({"rotation": "compass"}, "estimation.rotation"),
                            ({"position": "gps"}, "estimation.position"), ({"local_offset_m": -1}, "estimation.local_offset_m"),
                            ({"rotation_gain": 0}, "estimation.rotation_gain")):
        with pytest.raises(ScenarioError, match=key) as caught:
            parse_scenario({"estimation": estimation})
        assert "\n" not in str(caught.value)
    with pytest.raises(ScenarioError, match="needs sensing.range_edges"):
        parse_scenario({"estimation": {"position": "bearing_distance"}})
