"""A swarm through real MAVLink packets: every quadrotor behind its own simulated ArduPilot, one via MAVProxy."""

import pytest

from tests.deploy.conftest import SCENARIOS, summary, zenflock

pytest.importorskip("MAVProxy", reason="MAVProxy not installed: pip install --no-deps mavproxy pyserial")

pytestmark = pytest.mark.processes


def test_three_quadrotors_over_mavlink_converge(tmp_path):
    out = tmp_path / "mav3"
    result = zenflock("run", str(SCENARIOS / "mavlink3.toml"), "--out", str(out), "--quiet", "--set", "duration_s=12")
    assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    assert s["converged"] is True and s["final_bearing_error_deg"]["max"] < 0.2  # at 3.8 s, 0.035 deg at 12 s
    assert s["alive_at_end"] == 3
    assert (out / "logs" / "mavproxy-2.log").exists()  # agent 2's link went through a real MAVProxy


def test_mavlink_link_needs_realtime_quadrotors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("mode = 'lockstep'\n[agents]\ncount = 3\nvehicle = 'quadrotor'\nlink = 'mavlink'\n")
    result = zenflock("check", str(bad), timeout_s=60)
    assert result.returncode == 2 and "mode = realtime" in result.stderr
