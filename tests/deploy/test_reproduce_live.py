"""`zenflock reproduce tron-rotation --live` / `tron-localization --live`: the batch reproductions' graphs as
generated scenarios (static robots in their own odometry frames, rotation consensus, bearing localization) run
through the runtime, batch, live and paper figures side by side."""

import json

import numpy as np
import pytest

from control.graphs import neighbour_lists
from deploy.run.plan import make_plan
from deploy.reproduce import format_table
from deploy.reproductions import tron
from deploy.reproductions.tron_live import CASES
from deploy.scenario import load_scenario
from tests.deploy.conftest import zenflock
from transport.session import SessionConfig


def _plan(tmp_path, name, quick):
    case = CASES[name](quick)
    path = tmp_path / f"{name}.toml"
    path.write_text(case.scenario_toml())
    return case, make_plan(load_scenario(path), SessionConfig())


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_generated_scenario_is_the_batch_graph_in_local_frames(tmp_path, name):
    points, edges = tron.rotation_graph() if name == "tron-rotation" else tron.localization_graph()
    case, plan = _plan(tmp_path, name, quick=False)
    s = plan.scenario
    assert len(plan.agents) == len(points) and s.mode == "lockstep" and s.dimension == 3
    assert sorted(s.agents.static) == list(range(len(points)))  # no law moves them: the batch case has no motion
    # the same nodes up to a similarity (bearings unchanged) and exactly the same edges
    shifted = np.asarray(plan.initial_m) - np.asarray(plan.initial_m)[0]
    scale = np.linalg.norm(shifted[1]) / np.linalg.norm(points[1] - points[0])
    np.testing.assert_allclose(shifted, scale * (points - points[0]), atol=1e-5)
    assert sorted(map(tuple, plan.edges)) == sorted(edges)
    assert (s.estimation.frame, s.estimation.rotation) == ("local", "consensus")
    assert s.estimation.position == ("none" if name == "tron-rotation" else "bearing")
    noise = tron.ROTATION_NOISE_DEG if name == "tron-rotation" else tron.LOCALIZATION_NOISE_DEG
    assert s.sensing.bearing_noise_deg == noise
    # the rotation gain keeps the Euler step of eq. 7 stable on this graph: 4 b^2 k dt deg_max < 2
    deg_max = max(len(n) for n in neighbour_lists(edges, len(points)))
    e = s.estimation
    assert 4 * e.rotation_reshaping_b ** 2 * e.rotation_gain * deg_max / s.control.rate_hz < 2


def test_quick_rotation_case_is_a_smaller_connected_graph(tmp_path):
    case, plan = _plan(tmp_path, "tron-rotation", quick=True)
    assert 3 <= len(plan.agents) < 50
    assert all(neighbours for neighbours in neighbour_lists(plan.edges, len(plan.agents)))


def test_table_puts_batch_live_and_paper_side_by_side():
    result = {"name": "tron-rotation", "metrics": {"median_error_deg": 2.5, "runs": 5},
              "live": {"median_error_deg": 0.4, "wall_s": 9.0}, "paper": {"median_error_deg": "~3"}}
    table = format_table(result)
    assert [c.header for c in table.columns] == ["metric", "batch", "live", "paper"]
    rows = {cells[0]: cells[1:] for cells in zip(*(list(c.cells) for c in table.columns))}
    assert rows["median_error_deg"] == ("2.5", "0.4", "~3")
    assert rows["runs"] == ("5", "-", "-") and rows["wall_s"] == ("-", "9", "-")


def test_live_is_refused_for_a_reproduction_without_a_live_form(tmp_path):
    from typer.testing import CliRunner

    from deploy.cli import app
    from deploy.user_errors import UsageError
    for name, message in (("tron-fig11a", "--live is for tron-rotation, tron-localization, poster-kcf"),
                          ("carry-push", "--live is for tron-rotation, tron-localization and poster-kcf")):
        refused = CliRunner().invoke(app, ["reproduce", name, "--live", "--out", str(tmp_path / "bad")])
        assert isinstance(refused.exception, UsageError) and message in str(refused.exception)
    assert not (tmp_path / "bad" / "result.json").exists()


@pytest.mark.processes
def test_reproduce_rotation_live_quick_meets_the_papers_bounds(tmp_path):
    """The quick graph through the runtime: every robot's rotation, estimated by consensus from relative yaws of
    noisy mutual bearings, within the paper's real-image figures (median ~3 deg, max < 8 deg)."""
    out = tmp_path / "rotation"
    done = zenflock("reproduce", "tron-rotation", "--live", "--quick", "--seeds", "1", "--out", str(out),
                    timeout_s=120)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads((out / "result.json").read_text())
    assert {"metrics", "live", "paper"} <= set(result)
    live = result["live"]
    assert live["nodes"] == 10 and live["runs"] == 1
    assert live["median_error_deg"] <= 3.0 and live["max_error_deg"] < 8.0
    assert "live/plots/estimation_error.png" in result["plots"] and (out / "live" / "summary.json").exists()
    assert "batch" in done.stdout and "live" in done.stdout


def test_the_live_poster_case_is_the_batch_case():
    """The generated scenario has the batch case's graph, R, B Q B^T per iteration, P(0), gain and 200 iterations."""
    import math
    from deploy.reproductions import poster, poster_live
    from deploy.scenario import parse_scenario
    import tomllib
    s = parse_scenario(tomllib.loads(poster_live.scenario_toml(0)))
    assert s.graph.edges == [[0, 1], [1, 2]] and [sorted(n) for n in poster.PATH] == [[1], [0, 2], [1]]
    assert s.target.measurement_noise_m ** 2 == pytest.approx(10.0)
    assert s.target.process_noise / s.control.rate_hz == pytest.approx(poster.STEP_S ** 2 * 10.0)
    assert s.estimation.consensus_gain == poster.CONSENSUS_GAIN and s.estimation.target_prior_m2 == 10.0
    assert math.floor(s.duration_s * s.target.rate_hz) >= max(poster.TABLE_ITERATIONS)


@pytest.mark.processes
def test_reproduce_poster_kcf_live_quick_is_within_the_bound_of_the_centralized_filter(tmp_path):
    """The poster's case (path graph) through the runtime: per-agent RMSE <= 1.10x the same run's centralized KF."""
    out = tmp_path / "kcf"
    done = zenflock("reproduce", "poster-kcf", "--live", "--quick", "--seeds", "30", "--out", str(out),
                    timeout_s=120)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads((out / "result.json").read_text())
    live, batch = result["live"], result["metrics"]
    assert live["runs"] == 1 and len(live["rmse_over_centralized"]) == 3
    assert max(live["rmse_over_centralized"]) <= 1.10
    # the no-consensus baseline is worse, live as in the batch
    assert sum(live["independent_rmse_iterations_20_200_m"]) > sum(live["rmse_iterations_20_200_m"])
    assert set(live) & set(batch) >= {"rmse_iterations_20_200_m", "rmse_over_centralized"}
    assert "live/seed-0/plots/target_rmse.png" in result["plots"]
