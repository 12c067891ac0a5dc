"""The poster's Kalman consensus filter live (issue 14): 3 robots, R = Q = 10 I2, 200 iterations over Zenoh, with no
loss and with 30 % i.i.d. share loss; per-agent RMSE against the same run's centralized Kalman filter (the
supervisor's, over every robot's measurements) and against the local_kf baseline on the same measurements."""

import math

import pytest

from tests.deploy.conftest import ROOT, summary, zenflock
from tests.deploy.mcap_schemas import assert_log_validates

pytestmark = pytest.mark.processes

SCENARIO = (ROOT / "scenarios" / "poster-kcf.toml").read_text()


def _run(tmp_path, name, loss, record):
    text = SCENARIO.replace("loss = 0.0", f"loss = {loss}").replace('name = "poster-kcf"', f'name = "{name}"')
    text += f"[world]\nrecord = {'true' if record else 'false'}\n"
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
    assert any(p["target_k"] >= 0 and len(p["target_position_m"]) == 2 for p in sensed)
    assert (tmp_path / "kcf-clean" / "plots" / "target_rmse.png").stat().st_size > 0

    lossy = _run(tmp_path, "kcf-lossy", 0.3, record=False)
    assert max(lossy["target_rmse_m"]) <= 1.25 * lossy["centralized_rmse_m"]
    assert max(lossy["target_rmse_m"]) > max(clean["target_rmse_m"])  # the loss is felt
    assert _pooled(lossy["local_kf_rmse_m"]) >= 1.1 * _pooled(lossy["target_rmse_m"])
