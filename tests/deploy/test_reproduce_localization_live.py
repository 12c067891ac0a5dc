"""`zenflock reproduce tron-localization --live`: the batch reproduction's graph (10 nodes in a 10 m cube, knn:6, 2 deg
bearing noise) through the runtime (lockstep), each robot in its own odometry frame: rotations by consensus and
positions by Tron eq. 16-17; batch, live and paper side by side."""

import json

import pytest

from tests.deploy.conftest import zenflock

pytestmark = pytest.mark.processes


def test_reproduce_localization_live_quick_localizes_every_robot(tmp_path):
    """--quick: 15 s of the 90. Measured (2026-12-25, a loaded machine; lockstep, so the same on any): rotation error
    median 0.63 deg, max 1.14 deg; positions RMSE 0.22 m (max 0.33 m) after the best similarity, 3.6x the
    centralized least squares of one tick's shares (the full 90 s: 0.082 m, 1.28x). The robots start knowing
    nothing of each other's frames: a run whose consensus or localization did not act is off by metres."""
    out = tmp_path / "localization"
    done = zenflock("reproduce", "tron-localization", "--live", "--quick", "--seeds", "1", "--out", str(out),
                    timeout_s=400)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads((out / "result.json").read_text())
    assert {"metrics", "live", "paper"} <= set(result)
    live = result["live"]
    assert (live["nodes"], live["edges"], live["runs"]) == (10, 36, 1)
    assert live["sim_duration_s"] == pytest.approx(15.0, abs=0.1)
    assert live["rotation_median_error_deg"] < 1.5 and live["rotation_max_error_deg"] < 3.0, live
    assert live["distributed_rmse_m"] < 0.45 and live["max_position_error_m"] < 0.7, live  # in a 10 m cube
    assert live["centralized_rmse_m"] < 0.15 and live["error_ratio_to_centralized"] < 8.0, live
    summary = json.loads((out / "live" / "summary.json").read_text())
    assert summary["alive_at_end"] == 10 and summary["mode"] == "lockstep"
    assert "live/plots/estimation_error.png" in result["plots"]
    assert "batch" in done.stdout and "live" in done.stdout and "paper" in done.stdout
