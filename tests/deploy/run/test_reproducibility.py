"""deploy/run/reproducibility.py: a run's own timing figures say whether it is reproducible and kept its pace."""

from deploy.run.reproducibility import pace, reproducibility


def _summary(mode="lockstep", **changes) -> dict:
    s = {"mode": mode, "messages": {"late_commands": 0, "commands_missed": 0, "superseded": 0}, "faults_applied": [],
         "realtime_factor": 1.0, "world_stall_s": 0.0, "world_step_overruns": 0, "loop_deadline_miss_ratio": 0.0,
         "watchdog_holds": 0}
    for key, value in changes.items():
        (s["messages"] if key in s["messages"] else s)[key] = value
    return s


def test_a_lockstep_run_with_nothing_late_is_reproducible_and_each_lateness_says_why():
    assert reproducibility(_summary(), deadline_misses=0, lockstep_deadline_s=5.0) == {
        "reproducible": True, "not_reproducible_because": []}
    for changes, misses, words in (({"late_commands": 3}, 0, "3 commands came after their step"),
                                   ({"commands_missed": 2}, 0, "without 2 commands"),
                                   ({}, 4, "acted 4 times without all their inputs"),
                                   ({"faults_applied": [{"kind": "freeze"}]}, 0, "scheduled faults (freeze)")):
        got = reproducibility(_summary(**changes), deadline_misses=misses, lockstep_deadline_s=5.0)
        assert got["reproducible"] is False and len(got["not_reproducible_because"]) == 1
        assert words in got["not_reproducible_because"][0], got
    realtime = reproducibility(_summary("realtime"), deadline_misses=0, lockstep_deadline_s=5.0)
    assert realtime["reproducible"] is False and "realtime" in realtime["not_reproducible_because"][0]


def test_a_realtime_run_kept_its_pace_unless_one_of_its_figures_says_otherwise():
    assert pace(_summary("realtime"), world_steps=300, agent_ticks=2100) == {"kept_pace": True,
                                                                             "pace_missed_because": []}
    assert pace(_summary(), world_steps=300, agent_ticks=2100)["kept_pace"] is None  # lockstep keeps no pace
    for changes, words in (({"realtime_factor": 0.8}, "realtime factor 0.8"),
                           ({"world_stall_s": 2.5}, "stalled for 2.5 s"),
                           ({"world_step_overruns": 7}, "7 of 300 world steps"),
                           ({"world_steps_skipped": 7}, "dropped 7 of 300 steps"),
                           ({"loop_deadline_miss_ratio": 0.121}, "12.1% of their loop deadlines"),
                           ({"superseded": 236}, "236 vehicle batches replaced unread"),
                           ({"watchdog_holds": 8}, "held vehicles 8 times")):
        got = pace(_summary("realtime", **changes), world_steps=300, agent_ticks=2100, ticks_due=2100)
        assert got["kept_pace"] is False and len(got["pace_missed_because"]) == 1 and words in got[
            "pace_missed_because"][0], got
    # agents whose loops ran too few ticks (or reported none: a MAVLink run that did not converge said 0 misses)
    for ticks in (0, 1800):
        got = pace(_summary("realtime"), world_steps=300, agent_ticks=ticks, ticks_due=2100)
        assert got["kept_pace"] is False and f"agents ran {ticks} of the 2100 loop ticks due" in got[
            "pace_missed_because"], got
    # below every bound, and a hold a fault explains (a killed agent's vehicle), still kept its pace
    within = _summary("realtime", realtime_factor=0.97, world_step_overruns=6, loop_deadline_miss_ratio=0.02,
                      superseded=42, watchdog_holds=1, faults_applied=[{"kind": "kill"}])
    assert pace(within, world_steps=300, agent_ticks=2100)["kept_pace"] is True


def test_every_lockstep_agent_waits_for_its_inputs_as_long_as_the_world_waits_for_its_command():
    """No wall-time shortcut: an agent that gave up on its inputs before the world gave up on its command would act
    on missing inputs the world would still have waited for (the default deadline and one set)."""
    from deploy.run.plan import make_plan
    from deploy.scenario import load_scenario
    from tests.deploy.conftest import SCENARIOS
    from transport.session import SessionConfig
    for overrides in ({}, {"world.lockstep_deadline_s": 0.7}):
        plan = make_plan(load_scenario(SCENARIOS / "bearing7.toml", overrides), SessionConfig())
        assert plan.world.lockstep and plan.world.lockstep_deadline_s == overrides.get("world.lockstep_deadline_s", 5.0)
        assert all(a.lockstep and a.lockstep_wait_s >= plan.world.lockstep_deadline_s for a in plan.agents)


def test_one_starved_agent_is_not_hidden_by_the_whole_runs_totals():
    """7 agents, 6 on time and one that missed 30 % of its deadlines: the totals (4.3 %, under 2 % if the others ran
    more ticks) could pass; the agent's own ratio fails the run's pace and names it. The control: all at 1 % pass."""
    ratios = {i: 0.01 for i in range(7)}
    assert pace(_summary("realtime"), world_steps=300, agent_ticks=2100, agent_miss_ratios=ratios)["kept_pace"]
    got = pace(_summary("realtime"), world_steps=300, agent_ticks=2100, agent_miss_ratios={**ratios, 5: 0.3})
    assert got["kept_pace"] is False and got["pace_missed_because"] == [
        "agents [5] each missed over 10% of their loop deadlines (worst 30.0%)"]


def test_a_vision_run_whose_render_thread_dropped_exposures_did_not_keep_pace():
    """Realtime vision: exposures due while the world's render thread still drew the previous step's are dropped
    (sim/camera_render_thread.py); over 2 % of them means the run lacked the CPU. The control: 2 % passes."""
    got = pace(_summary("realtime"), world_steps=300, agent_ticks=2100, exposures=(2000, 100))
    assert got["kept_pace"] is False and "busy for 100 of 2100 camera exposures" in got["pace_missed_because"][0]
    assert pace(_summary("realtime"), world_steps=300, agent_ticks=2100, exposures=(2058, 42))["kept_pace"] is True
