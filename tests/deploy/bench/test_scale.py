"""deploy/bench/scale.py through the CLI: a small realtime run reports every figure with a sane value."""

import json
import math
from pathlib import Path

import pytest

from tests.deploy.conftest import zenflock


@pytest.mark.processes
def test_bench_scale_small_writes_flat_json(tmp_path):
    out = tmp_path / "scale.json"
    result = zenflock("bench", "scale", "--agents", "4", "--per-process", "2", "--duration", "5", "--json", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    figures = json.loads(out.read_text())
    for key in ("realtime_factor", "loop_deadline_miss_ratio", "rss_mb_per_agent", "cpu_core_fraction_per_agent"):
        assert isinstance(figures[key], (int, float)), key
    assert figures["agents"] == 4 and figures["processes"] == 4  # 2 agent processes + world + router
    # finite, positive figures; how good they are is the bench's printout, not a test's bound
    assert all(math.isfinite(figures[k]) and figures[k] > 0 for k in ("realtime_factor", "rss_mb_per_agent"))
    # whether the formation formed, from which start, on which graph (issue 15: convergence at scale is a figure)
    assert figures["start"] == "perturbed" and figures["graph_bearing_rigid"] is True
    assert figures["formation"].endswith("knn:3")
    # `converged` is the run's own verdict on its errors: below the threshold (1 deg) for the last 2 s or more
    s = json.loads((Path(figures["run_dir"]) / "summary.json").read_text())
    assert figures["converged"] is s["converged"] and figures["final_max_bearing_error_deg"] == s[
        "final_bearing_error_deg"]["max"] and figures["realtime_factor"] == s["realtime_factor"]
    ttc = figures["time_to_converge_s"]
    assert figures["converged"] is (ttc is not None and s["status"] == "completed")
    if ttc is not None:
        assert ttc <= figures["duration_sim_s"] - 2.0 + 1e-9 and figures["final_max_bearing_error_deg"] < 1.0
    else:  # not converged: the run says whether it had the CPU (kept_pace) and, when not, why
        assert s["kept_pace"] is not None and (s["kept_pace"] or s["pace_missed_because"])
    refused = zenflock("bench", "scale", "--agents", "4", "--start", "sideways")
    assert refused.returncode == 2 and "--start must be" in refused.stderr
