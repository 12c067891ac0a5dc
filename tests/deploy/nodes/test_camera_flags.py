"""`zenflock agent --camera`: the flags become the camera link's config; what cannot work is one line, exit 2."""

import sys
from pathlib import Path

import numpy as np
import pytest

from agent.links.camera_calibration import CameraCalibration, save_calibration
from deploy import cli
from deploy.nodes.camera_flags import camera_specs, parse_mount, with_cameras
from deploy.scenario import load_scenario
from deploy.user_errors import UsageError

SCENARIOS = Path(__file__).resolve().parents[3] / "scenarios"
REALTIME = SCENARIOS / "quad3.toml"


@pytest.fixture
def calibration(tmp_path):
    path = tmp_path / "cam.yaml"
    save_calibration(path, CameraCalibration(np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]]),
                                             np.zeros(5), 320, 240))
    return str(path)


def run_cli(monkeypatch, capsys, *args: str) -> tuple[int, str]:
    monkeypatch.setattr(sys, "argv", ["zenflock", *args])
    with pytest.raises(SystemExit) as exit_info:
        cli.main()
    return exit_info.value.code, capsys.readouterr().err


def test_mounts_come_from_the_flag_then_the_scenario_then_forward(tmp_path, calibration):
    video = tmp_path / "a.mp4"
    video.write_bytes(b"")
    scenario_file = tmp_path / "s.toml"
    scenario_file.write_text(REALTIME.read_text() + '\n[[sensing.camera_mounts]]\nname = "down"\n'
                             'position_body_m = [0.1, 0.0, -0.05]\nrpy_deg = [0.0, 90.0, 0.0]\n')
    scenario = load_scenario(scenario_file)
    flagged, from_scenario = (camera_specs([str(video)], [calibration], mounts, scenario, record=False,
                                           pace="realtime")[0] for mounts in (["0.2,0,0,0,0,90"], []))
    left = np.asarray(flagged.mount_rotation_body_camera).reshape(3, 3) @ (0, 0, 1)  # optical axis in the body
    down = np.asarray(from_scenario.mount_rotation_body_camera).reshape(3, 3) @ (0, 0, 1)
    assert np.allclose(left, (0, 1, 0)) and flagged.mount_position_body_m == (0.2, 0.0, 0.0)
    assert np.allclose(down, (0, 0, -1)) and from_scenario.name == "down"
    forward = camera_specs([str(video)] * 2, [calibration], [], scenario, record=True, pace="every_frame")[1]
    assert np.allclose(np.asarray(forward.mount_rotation_body_camera).reshape(3, 3) @ (0, 0, 1), (1, 0, 0))
    assert forward.record and forward.pace == "every_frame"


def test_the_camera_link_config_is_wall_clock_with_every_robots_colour(tmp_path, calibration):
    from deploy.run.plan import make_plan
    from transport.session import SessionConfig
    plan = make_plan(load_scenario(REALTIME), SessionConfig())
    spec = camera_specs([str(REALTIME)], [calibration], [], load_scenario(REALTIME), record=False,
                        pace="realtime")
    config = with_cameras(plan.agents[0], spec)
    assert config.sensing_link == "camera" and len(config.marker_colours) == config.count == 3
    lockstep = make_plan(load_scenario(SCENARIOS / "bearing7.toml"), SessionConfig())
    with pytest.raises(UsageError, match="realtime"):
        with_cameras(lockstep.agents[0], spec)


@pytest.mark.parametrize("mount", ["1,2", "a,b,c", "0,0,0,0,0", "0,0,0,0,0,1000"])
def test_a_bad_mount_is_refused(mount):
    with pytest.raises(UsageError, match="--mount expects"):
        parse_mount(mount)


def test_agent_camera_flags_refuse_what_cannot_work_in_one_line(tmp_path, calibration, monkeypatch, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("image_width: 320\n")
    base = ["agent", "--scenario", str(REALTIME), "--id", "0"]
    for args, expected in (
            (["--camera", str(tmp_path / "none.mp4"), "--calibration", calibration], "no such file"),
            (["--camera", "0"], "--camera needs --calibration"),
            (["--camera", "0", "--calibration", str(bad)], f"--calibration {bad}: no camera matrix"),
            (["--camera", "0", "--camera", "1", "--calibration", calibration, "--mount", "0,0,0"], "one per --camera"),
            (["--calibration", calibration], "go with --camera"),
            (["--camera", "0", "--calibration", calibration, "--camera-pace", "fast"], "--camera-pace must be")):
        code, err = run_cli(monkeypatch, capsys, *base, *args)
        assert code == 2 and err.startswith("error: ") and expected in err and err.count("\n") == 1, err
    code, err = run_cli(monkeypatch, capsys, "agent", "--scenario", str(SCENARIOS / "bearing7.toml"), "--id", "0",
                        "--camera", "0", "--calibration", calibration)
    assert code == 2 and "mode = \"realtime\"" in err
