"""README features run in their smallest form: `zenflock demo`, `zenflock push`, `run --agents/--seed` with a partition
of batched agents, and a swarm on the PX4 profile."""

import asyncio
import json

import pytest

from deploy.run.plan import make_plan
from deploy.scenario import load_scenario
from tests.deploy.conftest import SCENARIOS, kept_pace, summary, zenflock
from transport.carry_messages import PushMsg
from transport.keys import Keys
from transport.messages import decode
from transport.session import SessionConfig, Transport

pytestmark = pytest.mark.processes


def test_demo_in_a_short_lockstep_form_converges(tmp_path):
    """`zenflock demo`'s scenario (quadrotors, 3-D, bearings + range edges): 4 of them (ranges on two pairs), lockstep,
    14 s of sim (the demo exits 1 when its formation has not converged)."""
    out = tmp_path / "demo"
    result = zenflock("demo", "--set", "mode=lockstep", "--set", "agents.count=4", "--set", "duration_s=14",
                      "--set", "sensing.range_edges=[[0,1],[2,3]]",
                      "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    assert (s["scenario"], s["vehicle"], s["dimension"], s["mode"], s["agents"]) == ("demo", "quadrotor", 3,
                                                                                     "lockstep", 4)
    assert s["converged"] is True and s["alive_at_end"] == 4
    assert s["final_distance_error_m"]["max"] < 0.2  # the range edge held the scale (spread 5 m at the start)


def test_push_reaches_a_subscriber_on_the_router(loopback_router):
    """`zenflock push --dx --dy --hold` puts one PushMsg on zf/<swarm>/ops/push through the given router."""
    key = Keys("pushtest").ops("push")

    async def main():
        with Transport(SessionConfig(connect=(loopback_router,))) as listener:
            inbox = listener.subscribe(key)
            result = await asyncio.to_thread(zenflock, "push", "--dx", "0.05", "--dy", "-0.02", "--hold", "2.5",
                                             "--router", loopback_router, "--swarm", "pushtest", timeout_s=60)
            assert result.returncode == 0, result.stderr[-2000:]
            return await inbox.wait(5.0)
    got = asyncio.run(asyncio.wait_for(main(), 90))
    assert [decode(r.payload, PushMsg) for r in got] == [PushMsg(dx_m=0.05, dy_m=-0.02, hold_s=2.5)]


def test_agents_and_seed_overrides_with_a_partition_across_batches(tmp_path):
    """`run --agents 6 --seed 5`, three agents to a process, and partition.toml's cut, shorter, its groups splitting
batch 0-2 (this is the suite's partition test)."""
    out = tmp_path / "partition"
    fault = '[{"at_s": 1.0, "kind": "partition", "for_s": 3.0, "groups": [[0, 1], [2, 3, 4, 5]]}]'
    result = zenflock("run", str(SCENARIOS / "faults" / "partition.toml"), "--agents", "6", "--seed", "5",
                      "--set", "agents.per_process=3", "--set", "duration_s=8", "--set", f"faults={fault}",
                      "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    assert (s["agents"], s["seed"], s["alive_at_end"]) == (6, 5, 6)
    assert sorted(p.name for p in (out / "logs").glob("agents-*.log")) == ["agents-0.log", "agents-3.log"]
    assert [f["kind"] for f in s["faults_applied"]] == ["partition", "heal"]
    # every share across the cut dropped for its 3 s (60 ticks at 20 Hz, each way), none inside a group: 61.3 measured
    groups = ({0, 1}, {2, 3, 4, 5})
    cross = [e for e in s["edges"] if not any(set(e) <= g for g in groups)]
    assert 55 <= s["messages"]["dropped_partition"] / (2 * len(cross)) <= 65, (s["messages"], cross)
    assert s["converged"] is True  # and the formation closed after the heal (at 4.8 s)


def test_a_swarm_flies_on_the_px4_profile(tmp_path):
    """mavlink3 with `agents.autopilot = "px4"`: every simulated autopilot and every agent speaks PX4 (OFFBOARD)."""
    overrides = {"agents.autopilot": "px4", "agents.mavproxy": [], "duration_s": 8.0}  # converged at 4.0 s
    plan = make_plan(load_scenario(SCENARIOS / "mavlink3.toml", overrides), SessionConfig())
    assert plan.world.autopilot == "px4" and {a.autopilot for a in plan.agents} == {"px4"}
    out = tmp_path / "px4"
    sets = [x for key, value in overrides.items() for x in ("--set", f"{key}={json.dumps(value)}")]
    result = zenflock("run", str(SCENARIOS / "mavlink3.toml"), *sets, "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    assert s["alive_at_end"] == 3 and s["messages"]["rejected"] == 0
    if kept_pace(s):  # realtime (autopilots keep wall time): converged where the CPU kept up
        assert s["converged"] is True and s["final_bearing_error_deg"]["max"] < 0.2, s  # 0.07 measured
