"""Faults on one agent of a batched process (issue 30): 20 agents in 2 processes of 10, lockstep, the bench's grid on
knn:6 from a perturbed start. kill: that agent is gone (no commands, shares, statuses, liveliness: a death, 19 alive
at the end, the rest converged) while its process and the other nine go on; freeze: it stays alive but says nothing
for for_s, then goes on; restart: it comes back with fresh state (a rejoin, counters from zero)."""

import json

import pytest

from deploy.bench.scale import scale_scenario_text
from tests.deploy.conftest import summary, zenflock
from tests.deploy.mcap_schemas import assert_log_validates

pytestmark = pytest.mark.processes


def _run(tmp_path, name, faults, duration_s=8.0, extra=""):
    text = scale_scenario_text(20, 10, duration_s).replace('mode = "realtime"', 'mode = "lockstep"')
    text = text.replace("record = false", "record = true") + extra
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    out = tmp_path / name
    done = zenflock("run", str(path), "--out", str(out), "--quiet", "--set", f"faults={json.dumps(faults)}",
                    timeout_s=300)
    assert done.returncode == 0, done.stderr[-2000:]
    s = summary(out)
    statuses = assert_log_validates(out, keep=("status",)).payloads
    by_agent = {}
    for topic, payloads in statuses.items():
        parts = topic.split("/")
        if len(parts) >= 4 and parts[-3] == "agent":
            by_agent[int(parts[-2])] = payloads
    return s, by_agent, out


def test_a_killed_agent_of_a_batched_process_dies_alone_and_the_other_19_converge(tmp_path):
    s, statuses, out = _run(tmp_path, "kill", [{"at_s": 2.0, "kind": "kill", "agent": 3}])
    assert s["status"] == "completed" and s["alive_at_end"] == 19
    assert [d["agent"] for d in s["deaths_seen"]] == [3] and s["rejoins_seen"] == []
    assert [(f["kind"], f["agent"]) for f in s["faults_applied"]] == [("kill", 3)]
    assert s["converged"] is True and s["final_bearing_error_deg"]["max"] < 1.0
    assert s["watchdog_holds"] >= 1  # nobody commands its vehicle any more
    assert 3 not in s["live_graph"]["agents"] and len(s["live_graph"]["agents"]) == 19
    # its last word was before the kill (in the log's order: no readiness report, no final status after it)
    assert 1.5 < statuses[3][-1]["time_s"] <= 2.1 and not any(p["final"] for p in statuses[3])
    assert all(any(p["final"] for p in statuses[i]) for i in range(20) if i != 3)  # its process went on
    assert sorted(p.name for p in (out / "logs").glob("agents-*.log")) == ["agents-0.log", "agents-10.log"]


def test_a_frozen_agent_of_a_batched_process_is_silent_then_goes_on_and_a_restarted_one_starts_fresh(tmp_path):
    faults = [{"at_s": 2.0, "kind": "freeze", "agent": 12, "for_s": 0.5},
              {"at_s": 2.0, "kind": "kill", "agent": 4}, {"at_s": 3.0, "kind": "restart", "agent": 4}]
    # a frozen agent holds the lockstep world up to its deadline each step, as a stopped process does
    s, statuses, _ = _run(tmp_path, "freeze-restart", faults, extra="lockstep_deadline_s = 0.2\n")
    assert s["status"] == "completed" and s["alive_at_end"] == 20 and s["converged"] is True
    assert [(f["kind"], f["agent"]) for f in s["faults_applied"]] == [("freeze", 12), ("kill", 4), ("thaw", 12),
                                                                      ("restart", 4)]
    assert [d["agent"] for d in s["deaths_seen"]] == [4] and [r["agent"] for r in s["rejoins_seen"]] == [4]
    frozen = sorted(p["time_s"] for p in statuses[12] if p["time_s"] > 0)
    gaps = [b - a for a, b in zip(frozen, frozen[1:])]
    assert max(gaps) >= 0.45 and any(p["final"] for p in statuses[12])  # silent for its freeze, then on to the end
    assert s["loop_deadline_miss_ratio"] > 0  # the steps it missed
    restarted = [p for p in statuses[4] if p["time_s"] >= 3.0 and p["step"] > 0]
    assert restarted and restarted[0]["counters"]["ticks"] < 10  # fresh: its counters from zero ...
    before = [p for p in statuses[4] if 0 < p["time_s"] < 2.0]
    assert before[-1]["counters"]["ticks"] > 20 and any(p["final"] for p in statuses[4])  # ... and on to the end
