"""The Kalman consensus filter live over a lossy network with latency (issue 30): 7 robots, knn:4, 30 % share loss,
lockstep. A latency under one tick (20 ms) delays no share past the iteration it is fused in; 120 ms makes every
neighbour's row late, and late rows fused into their iterations keep the filter within 1.3x the centralized one and
ahead of local_kf for every agent. Control experiment: the same run dropping late rows is local_kf, to the digit."""

import pytest

from tests.deploy.conftest import ROOT, summary, zenflock

pytestmark = pytest.mark.processes

SCENARIO = ROOT / "scenarios" / "kcf-delayed.toml"


def _run(tmp_path, name, *overrides):
    sets = [a for o in overrides for a in ("--set", o)]
    done = zenflock("run", str(SCENARIO), "--out", str(tmp_path / name), "--quiet", *sets, timeout_s=240)
    assert done.returncode == 0, done.stderr[-2000:]
    return summary(tmp_path / name)["estimation"]


def _assert_beats_local_and_near_central(e):
    central = e["centralized_rmse_m"]
    assert 0 < central < 3.0 and e["target_iterations"] >= 200
    for kcf, at_fusion, local in zip(e["target_rmse_m"], e["target_rmse_at_fusion_m"], e["local_kf_rmse_m"]):
        assert kcf <= 1.3 * central and kcf < 0.8 * local
        assert at_fusion < local  # what the control had at each tick is better than the local filter's too


def test_kcf_with_20_and_120_ms_latency_fuses_late_rows_and_dropping_them_is_local_kf(tmp_path):
    fast = _run(tmp_path, "kcf-20ms", "network.latency_ms=20")
    _assert_beats_local_and_near_central(fast)
    # under one tick: rows come on time (the ones a lost share took come with the next share, late)
    assert all(on > 2 * late > 0 for on, late in zip(fast["target_fused_on_time"], fast["target_fused_late"]))

    slow = _run(tmp_path, "kcf-120ms")
    _assert_beats_local_and_near_central(slow)
    assert slow["target_fused_on_time"] == [0] * 7 and min(slow["target_fused_late"]) > 600
    assert slow["target_malformed"] == [0] * 7

    # control experiment: late rows dropped (the filter before issue 30) is the local filter exactly
    dropped = _run(tmp_path, "kcf-120ms-dropped", "estimation.target_late_iterations=0")
    assert dropped["target_rmse_at_fusion_m"] == dropped["local_kf_rmse_m"]
    assert dropped["target_fused_late"] == [0] * 7 and min(dropped["target_too_old"]) > 600
    assert max(dropped["target_rmse_m"]) > 1.3 * dropped["centralized_rmse_m"]
