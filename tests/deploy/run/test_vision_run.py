"""Vision in the loop as real processes: the world renders cameras, each agent process runs perception on them."""

import json

import pytest
from mcap.reader import make_reader

from tests.deploy.conftest import SCENARIOS, kept_pace, summary, zenflock
from tests.deploy.mcap_schemas import assert_channels, assert_log_validates

pytestmark = pytest.mark.processes

TRIANGLE = """
name = "hide3"
seed = 2
duration_s = 9.0
dimension = 2
mode = "lockstep"
[agents]
count = 3
vehicle = "point"
initial = "perturbed"
initial_spread_m = 0.8
[graph]
edges = "complete"
[formation]
shape = "polygon"
scale_m = 1.5
[sensing]
mode = "vision"
camera_hz = 10.0
fov_deg = 100.0
[control]
law = "bearing"
gain = 1.0
rate_hz = 20.0
max_speed_mps = 0.3
[[faults]]
at_s = 3.0
kind = "hide"
agent = 2
for_s = 2.5
"""


def _messages(path):
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if not channel.topic.endswith("#raw"):
                yield channel.topic, json.loads(message.data)


VISION7_S = 15  # it converges in about 8 s (README); `converged` needs 2 s below the threshold at the end


def test_vision7_closes_the_formation_on_camera_measurements(tmp_path):
    out = tmp_path / "vision7"
    result = zenflock("run", str(SCENARIOS / "vision7.toml"), "--out", str(out), "--quiet",
                      "--set", f"duration_s={VISION7_S}")
    assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    assert s["alive_at_end"] == 7
    vision = s["vision"]
    assert vision["camera_frames"] > 0 and vision["perception_ms_per_frame_mean"] > 0
    assert vision["perception_errors"] == 0
    if kept_pace(s):  # realtime: rendering and perception keep up only where the CPU does
        assert s["converged"] is True and s["final_bearing_error_deg"]["max"] < 0.5, s  # `converged`: < 2 deg; 0.018
        # 7 robots x 10 Hz x VISION7_S of exposures, all rendered, and perception kept up with nearly all of them
        assert vision["camera_frames"] >= 0.95 * 7 * 10 * VISION7_S
        assert vision["frames_skipped"] <= 0.05 * vision["camera_frames"]
    check = assert_log_validates(out)  # every message valid against its channel's schema (jsonschema)
    assert_channels(check, "share", "cmd", "state", "truth", "clock", "status", "detections")
    print(f"vision7: max bearing error {s['final_bearing_error_deg']['max']:.3f} deg, realtime factor "
          f"{s['realtime_factor']}, render {vision['render_ms_per_frame']} ms/frame, perception "
          f"{vision['perception_ms_per_frame_mean']} ms/frame")


def test_a_hidden_neighbour_halts_its_observers_within_one_control_period_and_they_resume(tmp_path):
    scenario = tmp_path / "hide3.toml"
    scenario.write_text(TRIANGLE)
    out = tmp_path / "hide3"
    result = zenflock("run", str(scenario), "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr[-2000:]
    hidden_from = shown_from = None
    changes = {0: [], 1: []}  # observer -> [(step, state, reason)]
    commands = {0: {}, 1: {}}
    for topic, msg in _messages(out / "log.mcap"):
        if topic.endswith("world/status"):
            if msg["hidden"] == [2] and hidden_from is None:
                hidden_from = msg["step"] + 1  # exposures after this status no longer show the marker
            if hidden_from is not None and not msg["hidden"] and shown_from is None and msg["step"] > hidden_from:
                shown_from = msg["step"] + 1
        elif topic.endswith("/status") and "/agent/" in topic and msg["agent"] in changes:
            changes[msg["agent"]].append((msg["step"], msg["state"], msg["reason"]))
        elif topic.endswith("/cmd") and msg["agent"] in commands:
            commands[msg["agent"]][msg["step"]] = msg
    assert hidden_from is not None and shown_from is not None
    every = 2  # 20 Hz control, 10 Hz camera: observer i exposes at steps k with (k + i) % 2 == 0
    for observer in (0, 1):
        exposure = next(k for k in range(hidden_from, hidden_from + every) if (k + observer) % every == 0)
        halts = [k for k, state, reason in changes[observer]
                 if k >= hidden_from and state == "holding" and "lost visual contact with [2]" in reason]
        assert halts, changes[observer]
        assert halts[0] - exposure <= 1  # within one control period of the first frame without the marker
        halted = commands[observer][halts[0]]
        assert halted["velocity_world_mps"] == [0.0, 0.0, 0.0]
        back = next(k for k in range(shown_from, shown_from + every) if (k + observer) % every == 0)
        resumes = [k for k, state, _ in changes[observer] if k >= shown_from and state == "running"]
        assert resumes and resumes[0] - back <= 1
        # while it was hidden the observer never moved
        during = [commands[observer][k] for k in range(halts[0], resumes[0]) if k in commands[observer]]
        assert during and all(c["velocity_world_mps"] == [0.0, 0.0, 0.0] for c in during)
    s = summary(out)
    assert [f["kind"] for f in s["faults_applied"]] == ["hide", "show"]
    assert s["converged"] is True


# ibvr-equal converged at 6.9 s, 0.70 % at 12 s (0.57 % at its own 20 s); ibvr-hold converged at 9.3 s: its own 20 s
IBVR_DURATION_S = {"ibvr-equal": 12.0, "ibvr-hold": 20.0}


@pytest.mark.parametrize("name", sorted(IBVR_DURATION_S))
def test_ibvr_regulates_apparent_size_to_the_desired_distances(tmp_path, name):
    out = tmp_path / name
    result = zenflock("run", str(SCENARIOS / f"{name}.toml"), "--out", str(out), "--quiet",
                      "--set", f"duration_s={IBVR_DURATION_S[name]}")
    assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    assert s["converged"] is True  # every edge within converge_distance_rel (5 %) for the last 2 s or more
    assert s["final_distance_error_rel"]["max"] < 0.02  # below 5 % is `converged`; README: 0.57 % and 0.60 %
    assert s["vision"]["perception_errors"] == 0


def test_cameras_around_the_body_see_a_complete_graph_one_camera_could_not(tmp_path):
    out = tmp_path / "allround"
    result = zenflock("run", str(SCENARIOS / "vision7.toml"), "--out", str(out), "--quiet",
                      "--set", "mode=lockstep", "--set", "agents.count=5", "--set", "graph.edges=complete",
                      "--set", "sensing.cameras=3", "--set", "sensing.fov_deg=125", "--set", "duration_s=6")
    assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    # converged at 2.25 s (below 2 deg from then on: 2 s of it are needed), 0.039 deg at 8 s
    assert s["converged"] is True and s["final_bearing_error_deg"]["max"] < 2.0
    assert s["vision"]["camera_frames"] == 3 * 5 * 10 * 6  # three cameras per robot, each at 10 Hz
