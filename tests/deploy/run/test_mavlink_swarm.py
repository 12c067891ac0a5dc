"""A swarm through real MAVLink packets: every quadrotor behind its own simulated ArduPilot, one via MAVProxy."""

import pytest

from tests.deploy.conftest import SCENARIOS, kept_pace, summary, zenflock
from tests.deploy.mcap_schemas import assert_channels, assert_log_validates

pytest.importorskip("MAVProxy", reason="MAVProxy not installed: pip install --no-deps mavproxy pyserial")

pytestmark = pytest.mark.processes


def test_three_quadrotors_over_mavlink_converge(tmp_path):
    out = tmp_path / "mav3"
    result = zenflock("run", str(SCENARIOS / "mavlink3.toml"), "--out", str(out), "--quiet", "--set", "duration_s=12")
    assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    paced = kept_pace(s)
    if paced:  # realtime: autopilots keep wall time; the formation closes where the CPU keeps up
        assert s["converged"] is True and s["final_bearing_error_deg"]["max"] < 0.2, s  # at 3.8 s, 0.035 deg at 12 s
    assert s["alive_at_end"] == 3
    # every truth of the world's step k at k dt: served in 20 ms slices of whole physics steps (slices of 12.5 steps
    # rounded to 12 made the sim run 4 % slow, and the supervisor refused its truth from 0.58 s on)
    assert s["duration_sim_s"] == pytest.approx(12.0, abs=0.06) and "refused_by_supervisor" not in s
    assert s["messages"]["rejected"] == 0  # 29-145 before: telemetry that beat the first HEARTBEAT was counted
    assert (out / "logs" / "mavproxy-2.log").exists()  # agent 2's link went through a real MAVProxy
    # the record: every message valid against its schema (jsonschema), the setpoints each link sent its autopilot
    check = assert_log_validates(out, keep=("mavlink_cmd", "sense"))
    assert_channels(check, "share", "sense", "state", "mavlink_cmd")
    for i in range(3):
        commands = check.payloads[f"zf/{check.swarm}/vehicle/{i}/mavlink_cmd"]
        assert sum(c["mode"] == "velocity" for c in commands) > (100 if paced else 0)  # the 20 Hz loop's, of 12 s
        assert all(c["agent"] == i for c in commands)
        # each measurement stamped on its autopilot's clock (boot + offset): the agent rotates it by the attitude
        # of that instant (agent.links.attitude_history)
        senses = [m for m in check.payloads[f"zf/{check.swarm}/vehicle/{i}/sense"] if m["step"] > 0]  # the run's
        offsets = [m["vehicle_time_s"] - m["time_s"] for m in senses]
        assert len(senses) > 100 and min(m["vehicle_time_s"] for m in senses) >= 0.0
        assert max(offsets) - min(offsets) < 1e-6, (min(offsets), max(offsets))
    # realtime: publish_time is the sender's stamp on the log's (receipt) clock, never after receipt
    shares = [t for topic in check.topics_ending("share") for t in check.times_ns[topic]]
    assert all(publish <= log for log, publish in shares) and any(publish < log for log, publish in shares)


def test_mavlink_link_needs_realtime_quadrotors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("mode = 'lockstep'\n[agents]\ncount = 3\nvehicle = 'quadrotor'\nlink = 'mavlink'\n")
    result = zenflock("check", str(bad), timeout_s=60)
    assert result.returncode == 2 and "mode = realtime" in result.stderr
