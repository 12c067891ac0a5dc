"""`bench scale --mode lockstep --repeat K`: sim seconds per wall second, CPU per agent tick, min / median / max."""

import json

import pytest

from deploy.bench.scale import cpu_us_per_agent_tick, spread
from tests.deploy.conftest import zenflock


def test_spread_gives_min_median_max_of_numbers_and_keeps_what_the_runs_agree_on():
    runs = [{"realtime_factor": 3.0, "converged": True, "mode": "lockstep", "run_dir": "a"},
            {"realtime_factor": 1.0, "converged": True, "mode": "lockstep", "run_dir": "b"},
            {"realtime_factor": 2.0, "converged": False, "mode": "lockstep", "run_dir": "c"}]
    figures = spread(runs)
    assert (figures["realtime_factor_min"], figures["realtime_factor_median"], figures["realtime_factor_max"]) == \
        (1.0, 2.0, 3.0)
    assert figures["mode"] == "lockstep" and figures["repeat"] == 3
    assert figures["converged"] == [True, True, False] and figures["run_dir"] == ["a", "b", "c"]  # not agreed: listed


def test_cpu_per_agent_tick_counts_the_ticks_the_run_took():
    # 0.4 cores for 10 agents at 20 Hz in real time: 2000 us a tick; at 2x real time the same CPU buys twice the ticks
    assert cpu_us_per_agent_tick(0.4, 10, 1.0) == 2000.0
    assert cpu_us_per_agent_tick(0.4, 10, 2.0) == 1000.0
    assert cpu_us_per_agent_tick(None, 10, 1.0) is None and cpu_us_per_agent_tick(0.4, 10, 0.0) is None


@pytest.mark.processes
def test_lockstep_scale_runs_are_the_same_run_twice(tmp_path):
    """Two lockstep runs of one bench give the same formation to the last digit (a lockstep run is reproducible),
    whatever the machine's speed, which only their realtime factors show."""
    out = tmp_path / "scale.json"
    result = zenflock("bench", "scale", "--agents", "4", "--per-process", "2", "--duration", "3", "--mode", "lockstep",
                      "--repeat", "2", "--json", str(out), timeout_s=600)
    assert result.returncode == 0, result.stderr[-2000:]
    figures = json.loads(out.read_text())
    assert figures["mode"] == "lockstep" and figures["repeat"] == 2
    assert figures["final_max_bearing_error_deg_min"] == figures["final_max_bearing_error_deg_max"]
    assert figures["messages_sent_min"] == figures["messages_sent_max"] > 0
    assert figures["realtime_factor_min"] > 0 and figures["cpu_us_per_agent_tick_min"] > 0
    refused = zenflock("bench", "scale", "--agents", "4", "--mode", "sideways")
    assert refused.returncode == 2 and "--mode must be" in refused.stderr
