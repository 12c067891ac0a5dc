"""summary.json of a run with external vehicles: who landed, and what the autopilots refused to arm for."""

from __future__ import annotations

from pathlib import Path

from deploy.run.plan import make_plan
from deploy.scenario import load_scenario
from deploy.run.summary import RunRecord, compute_summary
from transport.messages import Counters, StatusMsg, TruthMsg
from transport.session import SessionConfig

ROOT = Path(__file__).resolve().parents[3]
URLS = ["tcp:127.0.0.1:5760", "tcp:127.0.0.1:5770", "tcp:127.0.0.1:5780"]


def _status(agent: int, reason: str, final: bool = False) -> StatusMsg:
    return StatusMsg(agent=agent, step=0, time_s=0.0, state="stopped" if final else "starting", counters=Counters(),
                     live_neighbours=[], final=final, reason=reason)


def test_summary_names_landings_and_prearm_refusals():
    plan = make_plan(load_scenario(ROOT / "scenarios/sitl3.toml", {"agents.mavlink_urls": URLS}), SessionConfig())
    assert plan.world.vehicles == "external" and [a.mavlink_url for a in plan.agents] == URLS
    assert [a.takeoff_altitude_m for a in plan.agents] == [3.0, 2.5, 4.0] and all(a.report_vehicle for a in plan.agents)
    record = RunRecord(plan)
    for k in range(3):
        record.add_truth(TruthMsg(step=k, time_s=0.05 * k, positions_m=plan.initial_m.tolist(),
                                  velocities_world_mps=[(0.0, 0.0, 0.0)] * 3,
                                  quaternions_wxyz=[(1.0, 0.0, 0.0, 0.0)] * 3, holding=[False] * 3))
    waiting = "waiting for a position estimate (EKF flags 0x00a7, need 0x10); PreArm: Need Position Estimate"
    for reason in (waiting, waiting, "Arm: Throttle too high"):
        record.add_prearm(_status(1, reason))
    record.add_prearm(_status(0, "taking off to 3.00 m"))
    record.statuses = {0: _status(0, "landed and disarmed", True), 1: _status(1, "landed and disarmed", True),
                       2: _status(2, "landing failed: no COMMAND_ACK", True)}
    summary, _ = compute_summary(record)
    assert summary["prearm_refusals"] == {"1": ["PreArm: Need Position Estimate", "Arm: Throttle too high"]}
    assert summary["external_vehicles"] == {"landed": [0, 1], "not_landed": {"2": "landing failed: no COMMAND_ACK"}}


def test_external_vehicles_refuse_what_they_cannot_fly():
    import pytest
    from deploy.scenario import ScenarioError
    path = ROOT / "scenarios/sitl3.toml"
    for override, words in (({"agents.link": "zenoh"}, "world.vehicles = external needs agents.link = mavlink"),
                            ({"agents.mavlink_urls": URLS[:2]}, "agents.mavlink_urls has 2 URLs for agents.count = 3"),
                            ({"world.origin": [95.0, 0.0, 0.0]}, "world.origin")):
        with pytest.raises(ScenarioError, match=words.replace(".", r"\.")):
            load_scenario(path, override)
    # local frames are each autopilot's own (its home the origin): the agents are told so, the world is not
    plan = make_plan(load_scenario(path, {"estimation.frame": "local", "estimation.rotation": "consensus",
                                          "estimation.position": "bearing", "agents.mavlink_urls": URLS}),
                     SessionConfig())
    assert all(a.local_frame and a.swarm_origin is not None for a in plan.agents)


def test_run_refuses_sitl_for_simulated_vehicles_and_external_without_urls(tmp_path):
    from typer.testing import CliRunner
    from deploy.cli import app
    from deploy.user_errors import UsageError  # main() prints it as one line, exit code 2
    runner = CliRunner()
    simulated = runner.invoke(app, ["run", str(ROOT / "scenarios/mavlink3.toml"), "--sitl", "/bin/true",
                                    "--out", str(tmp_path / "a")])
    assert isinstance(simulated.exception, UsageError)
    assert 'needs world.vehicles = "external"' in str(simulated.exception)
    no_urls = runner.invoke(app, ["run", str(ROOT / "scenarios/sitl3.toml"), "--out", str(tmp_path / "b")])
    assert isinstance(no_urls.exception, UsageError)
    assert "needs one MAVLink URL per agent" in str(no_urls.exception)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
