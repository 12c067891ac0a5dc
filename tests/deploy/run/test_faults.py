"""The fault scenarios of scenarios/faults/: lossy, bursty and late links; kill and restart; freeze (partition: in
test_readme_features.py, with batched agents)."""

import pytest

from tests.deploy.conftest import SCENARIOS, summary, zenflock

pytestmark = pytest.mark.processes


# Each scenario's own duration (30-35 s) leaves tens of seconds of converged formation after the last event; these
# runs stop a few seconds after it (converged at 3-5 s, freeze over at 13 s, restart at 20 s). kill_restart keeps its
# 35 s: on a loaded machine the restarted process took 10 s of lockstep sim to join (rejoin seen at 30 s).
DURATION_S = {"loss30": 12, "burst50": 12, "latency100": 12, "freeze": 20, "kill_restart": 35}
# partition: tests/deploy/test_readme_features.py runs partition.toml with batched agents (a cut across a batch)


def run(tmp_path, name):
    out = tmp_path / name
    result = zenflock("run", str(SCENARIOS / "faults" / f"{name}.toml"), "--out", str(out), "--quiet",
                      "--set", f"duration_s={DURATION_S[name]}")
    assert result.returncode == 0, result.stderr[-2000:]
    return summary(out)


@pytest.mark.parametrize("name", ["loss30", "burst50", "latency100"])
def test_bearing_formation_converges_over_impaired_links(tmp_path, name):
    s = run(tmp_path, name)
    # converged means below 1 deg for the last 2 s; measured at 12 s: 1e-10, 6e-5 and 7e-4 deg
    assert s["converged"] is True and s["final_bearing_error_deg"]["max"] < 1e-2
    if name != "latency100":
        assert s["messages"]["dropped_injected"] > 1000  # the loss really happened


def test_kill_then_restart(tmp_path):
    s = run(tmp_path, "kill_restart")
    death = next(d for d in s["deaths_seen"] if d["agent"] == 3)
    assert 0.0 <= death["at_s"] - 10.0 < 1.0  # noticed after the kill at 10 s (sim time), within 1 s of it
    assert any(r["agent"] == 3 and r["at_s"] >= 20.0 for r in s["rejoins_seen"])
    assert s["alive_at_end"] == 7
    assert s["converged"] is True and s["final_bearing_error_deg"]["max"] < 1e-6  # 6e-12 measured
    assert s["watchdog_holds"] >= 1  # the dead agent's vehicle held
    assert s["live_graph"]["bearing_rigid"] is True and len(s["live_graph"]["agents"]) == 7


def test_freeze_holds_the_vehicle_and_the_agent_recovers(tmp_path):
    s = run(tmp_path, "freeze")
    assert s["watchdog_holds"] >= 1
    assert any(d["agent"] == 2 for d in s["deaths_seen"])    # its lease ran out while frozen
    assert any(r["agent"] == 2 for r in s["rejoins_seen"])   # and it came back after SIGCONT
    assert s["alive_at_end"] == 7 and s["converged"] is True
