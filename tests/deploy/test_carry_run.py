"""One-process carry runs: scenario schema errors, a short push run with its result.json, the watchdog stop."""

import json

import pytest

from deploy.carry_run import load_carry_scenario, run_carry

CUT = """name = "carry-cut-test"
duration_s = 3.0
object_xy_m = [0.0, 0.0]
[reference]
kind = "goal"
goal_xy_m = [-1.0, 0.0]
[data_cut]
base = 1
at_s = 1.0
duration_s = 1.0
"""


def test_scenarios_load_and_errors_name_the_key(tmp_path):
    for name in ("carry-circle", "carry-obstacle", "carry-push"):
        assert load_carry_scenario(name).name == name
    bad = tmp_path / "bad.toml"
    bad.write_text(CUT + "colour = 'red'\n")
    with pytest.raises(ValueError, match="colour"):
        load_carry_scenario(bad)
    bad.write_text(CUT.replace('kind = "goal"', 'kind = "spiral"'))
    with pytest.raises(ValueError, match="reference"):
        load_carry_scenario(bad)
    with pytest.raises(ValueError, match="no carry scenario"):
        load_carry_scenario("carry-nothing")


def test_short_push_run_writes_result(tmp_path):
    result = run_carry("carry-push", tmp_path, duration_s=12.0)
    on_disk = json.loads((tmp_path / "result.json").read_text())
    assert on_disk["metrics"] == result["metrics"]
    m = result["metrics"]
    for key in ("rms_tracking_error_m", "box_dropped", "min_obstacle_clearance_m", "push_settle_s"):
        assert key in m
    assert m["box_dropped"] is False
    assert m["push_settle_s"] is not None and m["push_settle_s"] < 30.0
    assert m["formation_moved_along_push_m"] > 0.02
    assert {"pose_per_axis.png", "displacement.png", "path_xy.png", "box_height.png"} <= set(result["plots"])


def test_data_cut_stops_every_robot_and_resumes(tmp_path):
    path = tmp_path / "cut.toml"
    path.write_text(CUT)
    m = run_carry(str(path), tmp_path / "out")["metrics"]
    assert m["watchdog_trip_after_cut_s"] <= 0.5
    assert m["robots_stopped_after_cut_s"] <= 0.5  # issue 7: every robot stops within 0.5 s
    assert m["resumed_after_cut"] is True
    assert m["box_dropped"] is False


def test_processes_push_run_matches_one_process(tmp_path):
    from deploy.carry_run import run_carry_processes

    m = run_carry_processes("carry-push", tmp_path, duration_s=10.0, timeout_s=120.0)["metrics"]
    assert m["box_dropped"] is False
    assert m["push_settle_s"] is not None and m["push_settle_s"] < 30.0
    assert m["formation_moved_along_push_m"] > 0.02
    assert (tmp_path / "result.json").exists()
