"""Tests for deploy/reproduce.py and deploy/reproductions (kept in tests/control: they exercise control/ end to end)."""

import json
import math

import pytest

from deploy.reproduce import REPRODUCTIONS, format_table, list_reproductions, run_reproduction

ISSUE_NAMES = {
    "tron-fig11a", "tron-fig11b", "tron-fig11c", "tron-rotation", "tron-localization", "tron-exp",
    "poster-kcf", "poster-flocking", "ibvr-triangle", "ibvr-distance",
}


def test_every_issue_reproduction_is_listed_with_a_description():
    listed = dict(list_reproductions())
    assert set(listed) == ISSUE_NAMES == set(REPRODUCTIONS)
    assert all(text and "\n" not in text for text in listed.values())


@pytest.mark.slow
def test_run_writes_result_json_and_plots(tmp_path):
    result = run_reproduction("tron-fig11b", tmp_path, seeds=2)
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved == result
    assert {"name", "metrics", "paper"} <= set(saved)
    metrics = saved["metrics"]
    assert metrics["runs"] == 2 and metrics["converged_runs"] == 2
    assert metrics["final_max_bearing_error_deg"] < 0.01 and metrics["final_range_edge_error_m"] < 1e-3
    assert (tmp_path / "bearing_error.png").stat().st_size > 1000
    table = format_table(result)
    assert table.row_count >= len(metrics)


@pytest.mark.slow
def test_kcf_reproduction_meets_the_acceptance(tmp_path):
    metrics = run_reproduction("poster-kcf", tmp_path, seeds=100)["metrics"]
    centralized = metrics["centralized_rmse_at_200_m"][0]
    assert len(metrics["rmse_at_200_m"]) == 3
    assert max(metrics["rmse_at_200_m"]) <= 1.10 * centralized
    assert min(metrics["independent_rmse_at_200_m"]) > max(metrics["rmse_at_200_m"])


def test_unknown_name_and_bad_seeds_raise(tmp_path):
    with pytest.raises(ValueError, match="unknown reproduction"):
        run_reproduction("tron-fig12", tmp_path, None)
    with pytest.raises(ValueError, match="seeds must be >= 1"):
        run_reproduction("ibvr-distance", tmp_path, 0)


QUICK = sorted(ISSUE_NAMES - {"tron-fig11b", "poster-kcf"})  # those two run at real sizes above


@pytest.mark.slow
@pytest.mark.parametrize("name", QUICK)
def test_every_other_reproduction_runs_at_its_quick_size(tmp_path, name):
    """The README's reproductions at a small size: result.json with finite figures and the PNG plots it names."""
    result = run_reproduction(name, tmp_path, seeds=1, quick=True)
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved == result and saved["name"] == name and "--quick" in saved["notes"]
    numbers = [v for v in saved["metrics"].values() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    assert numbers and all(math.isfinite(v) for v in numbers)
    assert saved["plots"] and all((tmp_path / p).stat().st_size > 1000 for p in saved["plots"])
    assert format_table(result).row_count >= len(saved["metrics"])


@pytest.mark.slow
def test_reproduce_cli_quick_prints_the_table_and_refuses_what_it_cannot_do(tmp_path):
    """`zenflock reproduce NAME --quick --seeds 1` (in this process: typer's runner) prints our figures' table."""
    from typer.testing import CliRunner

    from deploy.cli import app
    from deploy.user_errors import UsageError
    out = tmp_path / "fig11a"
    result = CliRunner().invoke(app, ["reproduce", "tron-fig11a", "--quick", "--seeds", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "final_max_bearing_error_deg" in result.output and (out / "bearing_error.png").exists()
    for args, message in ((["tron-fig11a", "--seeds", "0"], "seeds must be >= 1"),
                          (["carry-push", "--quick"], "--quick is for the batch-simulator")):
        refused = CliRunner().invoke(app, ["reproduce", *args, "--out", str(tmp_path / "bad")])
        assert isinstance(refused.exception, UsageError) and message in str(refused.exception)  # main(): exit 2
