"""`zenflock run scenarios/sitl3.toml --sitl ARDUCOPTER`: three ArduCopter SITL copters (ArduPilot's own firmware, built
locally, ZENFLOCK_ARDUCOPTER) take off, fly a 3-D bearing formation with world.vehicles = external, land and are
reaped. About two minutes of wall time (each SITL needs ~45 s to an estimate it arms on)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from deploy.hosts.sitl import ARDUCOPTER_ENV, arducopter_binary
from tests.deploy.conftest import kept_pace

pytestmark = [pytest.mark.processes, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[3]


def _arducopters(binary: Path) -> list[int]:
    """pids of the processes running `binary`."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and os.path.realpath(proc / "exe") == os.path.realpath(binary):
                found.append(int(proc.name))
        except OSError:
            continue
    return found


def test_three_sitl_copters_fly_the_formation_land_and_are_reaped(tmp_path):
    binary = arducopter_binary()
    if binary is None:
        pytest.skip(f"{ARDUCOPTER_ENV} is unset: it names a locally built ArduCopter SITL binary")
    before = set(_arducopters(binary))
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "deploy.cli", "run", str(ROOT / "scenarios/sitl3.toml"), "--sitl",
                           str(binary), "--out", str(out), "--quiet", "--set", "duration_s=30.0"],
                          cwd=ROOT, capture_output=True, text=True, timeout=420)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    print({k: summary[k] for k in ("time_to_converge_s", "final_bearing_error_deg", "messages", "external_vehicles")})
    assert summary["status"] == "completed"
    if kept_pace(summary):  # realtime: SITL keeps wall time; converged where the CPU kept up
        assert summary["converged"] and summary["final_bearing_error_deg"]["max"] < 1.5, summary
    assert summary["external_vehicles"] == {"landed": [0, 1, 2], "not_landed": {}}
    assert summary["messages"]["rejected"] == 0
    assert all((out / "logs" / f"sitl-{i}.log").is_file() for i in range(3))  # kept; their folders are gone
    assert all(list((out / "logs" / f"sitl-{i}").glob("*.BIN")) for i in range(3))  # the firmware's own
    assert set(_arducopters(binary)) <= before  # every instance reaped


def test_three_sitl_copters_close_the_formation_on_camera_frames_and_land(tmp_path):
    """scenarios/sitl3-vision.toml: the world renders each copter's cameras from its reported pose; the agents find
    their neighbours in the frames and rotate the bearings with their autopilot's attitude of each exposure."""
    binary = arducopter_binary()
    if binary is None:
        pytest.skip(f"{ARDUCOPTER_ENV} is unset: it names a locally built ArduCopter SITL binary")
    before = set(_arducopters(binary))
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "deploy.cli", "run", str(ROOT / "scenarios/sitl3-vision.toml"),
                           "--sitl", str(binary), "--out", str(out), "--quiet"],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    print({k: summary[k] for k in ("time_to_converge_s", "final_bearing_error_deg", "messages", "external_vehicles")})
    assert summary["status"] == "completed" and summary["converged"]
    assert summary["final_bearing_error_deg"]["max"] < 2.0
    assert summary["external_vehicles"] == {"landed": [0, 1, 2], "not_landed": {}}
    assert summary["messages"]["rejected"] == 0
    assert set(_arducopters(binary)) <= before
