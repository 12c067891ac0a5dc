"""A lockstep process stepping its agents as arrays (agent.array_team) runs the run each agent's own path runs: the
same setpoints and summary, also when it hands over to the agents' own paths part way."""

from pathlib import Path

import pytest

from agent.array_team import HAND_OVER_AFTER_ENV
from tests.deploy.conftest import SCENARIOS, summary, zenflock
from tests.deploy.run.test_lockstep_batch_run import commands_by_agent_step
from tests.deploy.test_reference_summaries import reproduction_differences

pytestmark = pytest.mark.processes


def _run(out: Path, *sets: str, env: dict | None = None) -> dict:
    done = zenflock("run", str(SCENARIOS / "bearing7.toml"), "--out", str(out), "--quiet", "--set", "duration_s=8",
                    "--set", "agents.per_process=4", *(a for s in sets for a in ("--set", s)), env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    return summary(out)


def _paths(out: Path) -> str:
    return "".join(p.read_text() for p in sorted((out / "logs").glob("agents-*.log")))


def _same_run(run: Path, reference: Path) -> None:
    """Every agent's setpoint at every step, and the summary (counts included) but for process resources and what
    went on the wire in batches (`messages.sent`), equal."""
    alone, together = commands_by_agent_step(reference), commands_by_agent_step(run)
    assert len(alone) > 7 * 150  # 8 s at 20 Hz for each of 7 agents, about
    assert together == alone
    differences = reproduction_differences(summary(reference), summary(run), frozenset({"resources"}))
    assert [d for d in differences if not d.startswith(".messages.sent:")] == []


@pytest.mark.parametrize("array_ticks, hand_over_after", [(False, None), (True, 37)])
def test_a_process_commands_what_one_agent_per_process_does_on_each_path_and_across_the_hand_over(
        tmp_path, bearing7_8s_run, array_ticks, hand_over_after):
    """bearing7 in two lockstep processes (4 + 3) against one agent per process: on each agent's own path
    (`agents.array_ticks = false`), and stepped as arrays until step 38's inputs are in, then handed over (the
    agents' clocks, share tables, queued shares and newest readings written into each agent, which goes on from
    there). The whole run on the array path: tests/deploy/run/test_lockstep_batch_run.py; which processes step as
    arrays at all: tests/agent/test_array_team_eligible.py."""
    out = tmp_path / "run"
    env = {HAND_OVER_AFTER_ENV: str(hand_over_after)} if hand_over_after else None
    s = _run(out, f"agents.array_ticks={str(array_ticks).lower()}", env=env)
    assert s["reproducible"] is True, s["not_reproducible_because"]
    logs = _paths(out)
    if array_ticks:
        assert logs.count("step as arrays") == 2 and logs.count(f"own path from step {hand_over_after} on") == 2, logs
    else:
        assert "step as arrays" not in logs, logs
    _same_run(out, bearing7_8s_run)


def test_wall_clock_array_team_ticks_until_a_fault_then_each_agent_goes_on_its_own_path(tmp_path):
    """20 agents in 2 realtime processes of 10 (the bench's grid on knn:6): each process ticks its agents as arrays
    on the wall clock (agent.array_team_wall) until agent 8 is killed; its process hands over to each agent's own
    path, which goes on: 19 alive at the end, 8's death seen. The other process, whose agent 13 follows 8, ticks
    as arrays until the stop and takes 8's death in its table: 13 drops 8 from its live neighbours and does not
    hold for want of 8's shares (as a table that missed the death would: `stale neighbours [8]`)."""
    from deploy.bench.scale import scale_scenario_text
    from tests.deploy.conftest import kept_pace
    from tests.deploy.mcap_schemas import assert_log_validates
    path = tmp_path / "wall.toml"
    path.write_text(scale_scenario_text(20, 10, 6.0).replace("record = false", "record = true"))
    out = tmp_path / "wall"
    done = zenflock("run", str(path), "--out", str(out), "--quiet", "--set",
                    'faults=[{"at_s": 2.0, "kind": "kill", "agent": 8}]', timeout_s=300)
    assert done.returncode == 0, done.stderr[-2000:]
    s = summary(out)
    logs = {p.name: p.read_text() for p in (out / "logs").glob("agents-*.log")}
    assert all("tick as arrays on the wall clock" in text for text in logs.values()), logs
    assert "own path from tick" in logs["agents-0.log"] and "ops/stop or ops/fault" in logs["agents-0.log"]
    assert "ops/stop or ops/fault" in logs["agents-10.log"] or "ops that change" in logs["agents-10.log"]  # the stop
    assert s["status"] == "completed" and s["alive_at_end"] == 19
    assert [d["agent"] for d in s["deaths_seen"]] == [8]
    statuses = assert_log_validates(out, keep=("status",)).payloads
    thirteen = next(p for topic, p in statuses.items() if topic.endswith("/agent/13/status"))
    assert 8 in thirteen[0]["live_neighbours"]  # it follows 8 ...
    late = thirteen[-3:]  # the last second of the run, 3 s after the kill (wall-clock statuses: 2 Hz)
    assert len(thirteen) > 6 and all(8 not in p["live_neighbours"] for p in late)  # ... gone after the kill
    assert not any("stale neighbours" in p["reason"] and "8" in p["reason"] for p in late), late
    if kept_pace(s):
        assert s["converged"] is True and s["final_bearing_error_deg"]["max"] < 1.0
