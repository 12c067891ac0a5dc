"""Whole runs as real processes: convergence, reproducibility, quadrotors in realtime, what a run writes."""

import json
import re

import pytest
from mcap.reader import make_reader

from tests.deploy.conftest import SCENARIOS, kept_pace, summary, zenflock
from tests.deploy.mcap_schemas import assert_channels, assert_log_validates

pytestmark = pytest.mark.processes



def run_swarm(topics: set[str]) -> str:
    """The swarm id a run of bearing7 used: its name and a random 6-hex-digit suffix (zf/bearing7-1a2b3c/...)."""
    swarms = {t.split("/")[1] for t in topics}
    assert len(swarms) == 1 and re.fullmatch(r"bearing7-[0-9a-f]{6}", next(iter(swarms))), swarms
    return next(iter(swarms))


def test_lockstep_bearing_run_converges_and_writes_its_record(tmp_path):
    """One lockstep bearing7 run and what it writes. That two runs of a seed agree bit for bit is checked against
    stored summaries by tests/deploy/test_reference_summaries.py (and with two runs on one router in
    test_input_errors.py), so one run suffices here."""
    out = tmp_path / "run0"
    result = zenflock("run", str(SCENARIOS / "bearing7.toml"), "--out", str(out), "--quiet",
                      "--set", "duration_s=20")  # converged at 5.7 s; 0.022 deg at 20 s
    assert result.returncode == 0, result.stderr[-2000:]
    first = summary(out)
    assert first["status"] == "completed" and first["converged"] is True
    assert first["final_bearing_error_deg"]["max"] < 0.05
    assert first["alive_at_end"] == 7 and first["agents"] == 7
    assert first["messages"]["decode_errors"] == 0 and first["messages"]["received"] > 0
    # lockstep: every agent acted on all its inputs and the world had every command in time, however busy the machine
    assert first["reproducible"] is True and first["not_reproducible_because"] == [] and first["kept_pace"] is None
    # what a run writes: plots and an MCAP log of the traffic with JSON-schema channels
    for name in ("trajectories_xy.png", "bearing_error.png", "distance_error.png"):
        assert (out / "plots" / name).stat().st_size > 1000
    with open(out / "log.mcap", "rb") as f:
        reader = make_reader(f)
        topics = {ch.topic for ch in reader.get_summary().channels.values()}
        first_share = next(m for _, ch, m in reader.iter_messages() if ch.topic.endswith("agent/0/share"))
    swarm = run_swarm(topics)
    assert f"zf/{swarm}/world/truth" in topics and f"zf/{swarm}/vehicle/3/cmd" in topics
    assert json.loads(first_share.data)["agent"] == 0
    # every message valid against its channel's schema (jsonschema); lockstep: the log's timeline is sim time
    check = assert_log_validates(out, keep=("agent/0/share",))
    assert_channels(check, "share", "sense", "cmd", "state", "truth", "clock", "status")
    log_ns = [log for times in check.times_ns.values() for log, _ in times]
    assert (max(log_ns) - min(log_ns)) / 1e9 == pytest.approx(20.0, abs=0.1)  # the run's duration_s of sim
    share_times = check.times_ns[f"zf/{swarm}/agent/0/share"]
    stamps_ns = [round(share["time_s"] * 1e9) for share in check.payloads[f"zf/{swarm}/agent/0/share"]]
    assert [publish for _, publish in share_times] == stamps_ns and len(stamps_ns) >= 380  # 20 Hz for 20 s
    assert all(log >= publish for log, publish in share_times)  # received no earlier than sent


def test_quadrotors_converge_in_3d_realtime(tmp_path):
    out = tmp_path / "quad3"
    result = zenflock("run", str(SCENARIOS / "quad3.toml"), "--out", str(out), "--quiet", "--set", "duration_s=12")
    assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    assert s["alive_at_end"] == 3 and s["deaths_seen"] == [] and s["messages"]["decode_errors"] == 0
    # converged at 3.9 s to 0.028 deg (12 s, realtime); its realtime factor is `zenflock bench scale`'s figure
    if kept_pace(s):
        assert s["converged"] is True and s["final_bearing_error_deg"]["max"] < 0.1, s


def test_several_agents_per_process_share_a_session(tmp_path):
    out = tmp_path / "packed"
    result = zenflock("run", str(SCENARIOS / "bearing7.toml"), "--out", str(out), "--quiet",
                      "--set", "agents.per_process=4", "--set", "duration_s=15")
    assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    assert len(list((out / "logs").glob("agents-*.log"))) == 2
    assert s["converged"] is True and s["alive_at_end"] == 7


def test_several_agents_per_process_in_realtime_batch_their_traffic_and_converge(tmp_path):
    """Realtime, 4 agents to a process: one timer per process ticks them, traffic travels in batch/* messages."""
    out = tmp_path / "packed-realtime"
    result = zenflock("run", str(SCENARIOS / "bearing7.toml"), "--out", str(out), "--quiet",
                      "--set", "agents.per_process=4", "--set", "mode=\"realtime\"", "--set", "duration_s=15",
                      "--set", "graph.edges=\"knn:4\"")  # knn:3 from a random start can need longer than this
    assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    why = {k: s.get(k) for k in ("status", "time_to_converge_s", "final_bearing_error_deg", "realtime_factor",
                                 "world_step_overruns", "world_stall_s", "loop_deadline_miss_ratio", "watchdog_holds",
                                 "deaths_seen", "messages")}  # a miss under load says why
    assert s["alive_at_end"] == 7 and s["deaths_seen"] == [], why
    if kept_pace(s):
        assert s["converged"] is True, why
    assert s["messages"]["decode_errors"] == 0 and s["messages"]["received"] > 7 * 3 * 100
    keys = set()
    from mcap.reader import make_reader
    with open(out / "log.mcap", "rb") as f:
        for _, channel, _ in make_reader(f).iter_messages():
            keys.add(channel.topic)
    swarm = run_swarm(keys)
    assert {f"zf/{swarm}/batch/0-3/state", f"zf/{swarm}/batch/4-6/share", f"zf/{swarm}/batch/0-3/cmd"} <= keys
    assert not any(k.endswith("/share") and "/agent/" in k for k in keys)  # no per-agent shares any more
    # the realtime world plays the hardware: its loop in the realtime class where the OS allows it, and the run says
    import json
    scheduling = json.loads((out / "resources.json").read_text())["scheduling"]
    assert scheduling["router"] == "normal"
    assert scheduling["world"] == "SCHED_RR 10" or scheduling["world"].startswith("normal (SCHED_RR 10 refused: ")


def test_kill_fault_removes_the_agent_and_the_rest_converge(tmp_path):
    out = tmp_path / "kill"
    result = zenflock("run", str(SCENARIOS / "bearing7.toml"), "--out", str(out), "--quiet",
                      "--set", 'faults=[{"at_s": 3.0, "kind": "kill", "agent": 3}]', "--set", "graph.edges=\"knn:4\"",
                      "--set", "duration_s=12")
    assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    assert s["alive_at_end"] == 6
    assert [f["agent"] for f in s["faults_applied"]] == [3]
    assert any(d["agent"] == 3 for d in s["deaths_seen"])
    assert s["converged"] is True and s["final_bearing_error_deg"]["max"] < 0.05  # 0.0017 measured at 12 s
    assert s["watchdog_holds"] >= 1  # the dead agent's vehicle held position
    assert 3 not in s["live_graph"]["agents"] and s["live_graph"]["bearing_rigid"] is True
