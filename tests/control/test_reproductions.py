"""Tests for deploy/reproduce.py and deploy/reproductions (kept in tests/control: they exercise control/ end to end)."""

import json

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
