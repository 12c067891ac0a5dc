"""The poster's Kalman consensus filter live (issue 14): 3 robots, R = Q = 10 I2, 200 iterations over Zenoh, with no
loss, and with 30 % i.i.d. share loss while one robot is killed and restarted; per-agent RMSE against the same run's
centralized Kalman filter (the supervisor's, over every measurement it received: the survivors' during the outage)
and against the local_kf baseline on the same measurements."""

import math

import pytest

from tests.deploy.conftest import ROOT, kept_pace, summary, zenflock
from tests.deploy.mcap_schemas import assert_log_validates

pytestmark = pytest.mark.processes

SCENARIO = (ROOT / "scenarios" / "poster-kcf.toml").read_text()


KILL_AND_RESTART = """
[[faults]]
at_s = 2.0
kind = "kill"
agent = 2
[[faults]]
at_s = 3.0
kind = "restart"
agent = 2
"""


def _run(tmp_path, name, loss, record, extra="", scenario=SCENARIO):
    text = scenario.replace("loss = 0.0", f"loss = {loss}").replace('name = "poster-kcf"', f'name = "{name}"')
    text += f"[world]\nrecord = {'true' if record else 'false'}\n" + extra
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    done = zenflock("run", str(path), "--out", str(tmp_path / name), "--quiet", timeout_s=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return summary(tmp_path / name)["estimation"]


def _pooled(rmse_m):
    """The team's RMSE: one agent's over 180 iterations is too noisy to rank two filters by (a seeded batch study:
    pooled local_kf / kcf >= 1.12 in 60 of 60 seeds, per agent it falls below 1 in some)."""
    return math.sqrt(sum(r * r for r in rmse_m) / len(rmse_m))


def test_kcf_live_tracks_within_the_poster_bounds_of_the_centralized_filter(tmp_path):
    clean = _run(tmp_path, "kcf-clean", 0.0, record=True)
    assert clean["target_iterations"] >= 200 and clean["target_agents"] == [0, 1, 2]
    central = clean["centralized_rmse_m"]
    assert 0 < central < 3.0
    assert max(clean["target_rmse_m"]) <= 1.10 * central
    assert _pooled(clean["local_kf_rmse_m"]) >= 1.1 * _pooled(clean["target_rmse_m"])  # the no-consensus baseline
    # the measurements are recorded, valid against their schema (one process: in batch/<first>-<last>/state)
    check = assert_log_validates(tmp_path / "kcf-clean", keep=("state",))
    sensed = [s for payloads in check.payloads.values() for p in payloads for s in p.get("senses", ())]
    assert any(p["target_k"] >= 0 and len(p["target_bearing_body"]) == 3 and p["target_range_m"] > 0 for p in sensed)
    assert (tmp_path / "kcf-clean" / "plots" / "target_rmse.png").stat().st_size > 0

    # realtime, one process per robot: a restarted process joins while the clock runs (lockstep outruns its start)
    lossy_scenario = (SCENARIO.replace('mode = "lockstep"', 'mode = "realtime"').replace("per_process = 3", "per_process = 1")
                      .replace("duration_s = 10.05", "duration_s = 12.05"))
    lossy = _run(tmp_path, "kcf-lossy", 0.3, record=False, extra=KILL_AND_RESTART, scenario=lossy_scenario)
    s = summary(tmp_path / "kcf-lossy")
    assert [d["agent"] for d in s["deaths_seen"]] == [2] and [r["agent"] for r in s["rejoins_seen"]] == [2]
    assert lossy["target_filter_restarts"] == [0, 0, 1]  # agent 2's filter ran again after the restart ...
    if kept_pace(s):  # realtime: the consensus rounds keep their rate only where the CPU keeps up
        # ... and every agent is within 1.25x: the survivors through the outage, the restarted one after its filter
        # settled again
        assert max(lossy["target_rmse_m"]) <= 1.25 * lossy["centralized_rmse_m"], lossy
        assert max(lossy["target_rmse_m"]) > max(clean["target_rmse_m"])  # the loss is felt
        assert _pooled(lossy["local_kf_rmse_m"]) >= 1.1 * _pooled(lossy["target_rmse_m"])
