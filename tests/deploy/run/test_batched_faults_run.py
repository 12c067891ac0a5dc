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
    # (statuses are paced by wall time: a fast lockstep run may publish none between readiness and the kill)
    assert statuses[3] and statuses[3][-1]["time_s"] <= 2.1 and not any(p["final"] for p in statuses[3])
    assert all(any(p["final"] for p in statuses[i]) for i in range(20) if i != 3)  # its process went on
    assert sorted(p.name for p in (out / "logs").glob("agents-*.log")) == ["agents-0.log", "agents-10.log"]


def test_a_frozen_agent_of_a_batched_process_is_silent_then_goes_on_and_a_restarted_one_starts_fresh(tmp_path):
    faults = [{"at_s": 2.0, "kind": "freeze", "agent": 12, "for_s": 2.0},
              {"at_s": 2.0, "kind": "kill", "agent": 4}, {"at_s": 3.0, "kind": "restart", "agent": 4}]
    # a frozen agent holds the lockstep world up to its deadline (0.2 s wall) each step, as a stopped process does,
    # until its liveliness lease (2 s wall) runs out: well before its 2 s of sim time (40 steps) are over
    s, statuses, _ = _run(tmp_path, "freeze-restart", faults, duration_s=9.0, extra="lockstep_deadline_s = 0.2\n")
    assert s["status"] == "completed" and s["alive_at_end"] == 20 and s["converged"] is True
    assert [(f["kind"], f["agent"]) for f in s["faults_applied"]] == [("freeze", 12), ("kill", 4), ("restart", 4),
                                                                      ("thaw", 12)]
    # the frozen one: its lease ran out (a death) and it came back at the thaw (a rejoin), as a stopped process
    assert sorted(d["agent"] for d in s["deaths_seen"]) == [4, 12]
    assert sorted(r["agent"] for r in s["rejoins_seen"]) == [4, 12]
    frozen = sorted(p["time_s"] for p in statuses[12] if p["time_s"] > 0)
    gaps = [b - a for a, b in zip(frozen, frozen[1:])]
    assert max(gaps) >= 1.9 and any(p["final"] for p in statuses[12])  # silent for its freeze, then on to the end
    ticks_before = [p["counters"]["ticks"] for p in statuses[12] if 0 < p["time_s"] < 2.0 and p["step"] > 0]
    ticks_after = [p["counters"]["ticks"] for p in statuses[12] if p["time_s"] >= 4.0 and p["step"] > 0]
    # its own state goes on, without the ~40 ticks it slept (statuses are paced by wall time: a fast lockstep run
    # may have published none of agent 12's before the freeze)
    assert (ticks_before or [0])[-1] < ticks_after[0] < 80 - 30
    assert s["loop_deadline_miss_ratio"] > 0  # the steps it missed
    restarted = [p for p in statuses[4] if p["time_s"] >= 3.0 and p["step"] > 0]
    # fresh: its counters from zero at the restart (3 s), not the ~20 a second since 0 s it would have had ...
    assert restarted and restarted[0]["counters"]["ticks"] <= 20 * (restarted[0]["time_s"] - 3.0) + 5
    before = [p for p in statuses[4] if 0 < p["time_s"] < 2.0]
    # (one from before the kill, when the wall-paced statuses caught one, shows the old count)
    assert all(p["counters"]["ticks"] >= 20 * p["time_s"] - 5 for p in before) and any(p["final"] for p in statuses[4])
