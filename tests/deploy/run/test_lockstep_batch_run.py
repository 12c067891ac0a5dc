"""A lockstep process of many agents (one wait per step for the whole batch) runs the same run as one agent each."""

import json
from pathlib import Path

import pytest

from tests.deploy.conftest import SCENARIOS, summary, zenflock
from tests.deploy.run.run_log import channel_messages
from tests.deploy.test_reference_summaries import reproduction_differences

pytestmark = pytest.mark.processes


def commands_by_agent_step(run_dir: Path) -> dict[tuple[int, int], tuple]:
    """(agent, step) -> (mode, velocity, yaw rate) of every setpoint the run's log holds, per vehicle or in batches."""
    out: dict[tuple[int, int], tuple] = {}
    for topic, _, _, data in channel_messages(run_dir, "/cmd"):
        message = json.loads(data)
        for c in message.get("commands", [message]):
            key = (c["agent"], c["step"])
            assert key not in out, f"two setpoints for agent {key[0]} at step {key[1]} ({topic})"
            out[key] = (c["mode"], tuple(c["velocity_world_mps"]), c["yaw_rate_rps"])
    return out


@pytest.mark.parametrize("per_process", [7, 4])
def test_seven_agents_in_one_lockstep_process_command_what_seven_processes_do(tmp_path, bearing7_8s_run, per_process):
    """bearing7 (lockstep, 8 s) with all seven agents in one process (or in two, 4 + 3: shares between a process's
    own agents stay in it, the others cross in batches), against the session's run of one agent per process: every
    agent's setpoint at every step, and the summary (final errors, counts, convergence), equal."""
    out = tmp_path / "batched"
    done = zenflock("run", str(SCENARIOS / "bearing7.toml"), "--out", str(out), "--quiet",
                    "--set", "duration_s=8", "--set", f"agents.per_process={per_process}")
    assert done.returncode == 0, done.stderr[-2000:]
    logs = list((out / "logs").glob("agents-*.log"))
    assert len(logs) == -(-7 // per_process)  # the batch path ran
    # ... stepped as arrays (agent.array_team) until the stop
    assert all("step as arrays" in p.read_text() and "own path from step 160 on: ops/stop" in p.read_text()
               for p in logs), [p.read_text() for p in logs]
    single, batched = summary(bearing7_8s_run), summary(out)
    assert single["reproducible"] is True and batched["reproducible"] is True, batched["not_reproducible_because"]
    alone, together = commands_by_agent_step(bearing7_8s_run), commands_by_agent_step(out)
    assert len(alone) > 7 * 100  # 8 s at 20 Hz for each of 7 agents, about
    assert together == alone
    # the whole summary apart from wall-time figures and process resources, and `messages.sent`, which counts what
    # went on the wire: a batched process sends its setpoints and shares in batches
    differences = reproduction_differences(single, batched, frozenset({"resources"}))
    assert [d for d in differences if not d.startswith(".messages.sent:")] == []
    assert batched["final_bearing_error_deg"] == single["final_bearing_error_deg"]


def test_lockstep_statuses_are_paced_by_sim_time(tmp_path):
    """A lockstep agent reports at status_hz of sim time (2 Hz: every 10 steps at 20 Hz), however fast or slow the
    machine runs the run; paced by wall time, a slow run published one nearly every tick."""
    out = tmp_path / "run"
    done = zenflock("run", str(SCENARIOS / "bearing7.toml"), "--out", str(out), "--quiet",
                    "--set", "duration_s=4", "--set", "agents.per_process=7")
    assert done.returncode == 0, done.stderr[-2000:]
    steps: dict[int, list[int]] = {}
    for topic, _, _, data in channel_messages(out, "/status"):
        status = json.loads(data)
        if "/agent/" in topic and not status["final"] and status["step"] > 0:
            steps.setdefault(status["agent"], []).append(status["step"])
    assert sorted(steps) == list(range(7))
    for agent, reported in steps.items():
        assert len(reported) >= 7, (agent, reported)  # 4 s at 2 Hz, less the first period's offset
        assert [b - a for a, b in zip(reported, reported[1:])] == [10] * (len(reported) - 1), (agent, reported)
