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
    done = zenflock("run", str(SCENARIOS / "bearing7.toml"), "--out", str(out), "--quiet", "--set", "duration_s=6",
                    "--set", "agents.per_process=4", *(a for s in sets for a in ("--set", s)), env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    return summary(out)


def _paths(out: Path) -> str:
    return "".join(p.read_text() for p in sorted((out / "logs").glob("agents-*.log")))


@pytest.fixture(scope="module")
def per_agent_run(tmp_path_factory) -> Path:
    """bearing7 in two lockstep processes (4 + 3) on each agent's own path: the reference."""
    out = tmp_path_factory.mktemp("array-team") / "per-agent"
    _run(out, "agents.array_ticks=false")
    assert "step as arrays" not in _paths(out)
    return out


@pytest.mark.parametrize("hand_over_after", [None, 1, 37])
def test_array_team_commands_what_each_agents_own_path_does(tmp_path, per_agent_run, hand_over_after):
    """Every setpoint at every step and the summary (counts included) equal the per-agent path's: stepped as arrays
    the whole run (handed over at the stop), or handed over after the first step or the 37th (the agents' clocks,
    share tables, queued shares and readings written into each agent, which goes on from there)."""
    out = tmp_path / "arrays"
    env = {HAND_OVER_AFTER_ENV: str(hand_over_after)} if hand_over_after else None
    arrays = _run(out, env=env)
    logs = _paths(out)
    assert logs.count("step as arrays") == 2, logs
    if hand_over_after:
        assert logs.count(f"own path from step {hand_over_after} on") == 2, logs
    else:
        assert logs.count("own path from step 120 on: ops/stop") == 2, logs  # 6 s at 20 Hz
    reference = summary(per_agent_run)
    assert arrays["reproducible"] is True, arrays["not_reproducible_because"]
    alone, together = commands_by_agent_step(per_agent_run), commands_by_agent_step(out)
    assert len(alone) >= 7 * 110
    assert together == alone
    assert reproduction_differences(reference, arrays, frozenset({"resources"})) == []


def test_array_team_is_not_used_where_an_agent_needs_its_own_path(tmp_path):
    """A link impairment (the fault layer's draws are each agent's), so each agent steps on its own path."""
    out = tmp_path / "impaired"
    _run(out, "network.loss=0.1")
    assert "step as arrays" not in _paths(out)


def test_wall_clock_array_team_ticks_until_a_fault_then_each_agent_goes_on_its_own_path(tmp_path):
    """20 agents in 2 realtime processes of 10 (the bench's grid on knn:6): each process ticks its agents as arrays
    on the wall clock (agent.array_team_wall) until agent 3 is killed; its process hands over to each agent's own
    path, which goes on: 19 alive at the end, 3's death seen, and every other agent ticked and shared to the end.
    The other process ticks as arrays until the stop."""
    from deploy.bench.scale import scale_scenario_text
    from tests.deploy.conftest import kept_pace
    path = tmp_path / "wall.toml"
    path.write_text(scale_scenario_text(20, 10, 6.0))
    out = tmp_path / "wall"
    done = zenflock("run", str(path), "--out", str(out), "--quiet", "--set",
                    'faults=[{"at_s": 2.0, "kind": "kill", "agent": 3}]', timeout_s=300)
    assert done.returncode == 0, done.stderr[-2000:]
    s = summary(out)
    logs = {p.name: p.read_text() for p in (out / "logs").glob("agents-*.log")}
    assert all("tick as arrays on the wall clock" in text for text in logs.values()), logs
    assert "own path from tick" in logs["agents-0.log"] and "ops/stop or ops/fault" in logs["agents-0.log"]
    assert s["status"] == "completed" and s["alive_at_end"] == 19
    assert [d["agent"] for d in s["deaths_seen"]] == [3]
    if kept_pace(s):
        assert s["converged"] is True and s["final_bearing_error_deg"]["max"] < 1.0
