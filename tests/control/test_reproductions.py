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
# Each one's paper bound (the `paper` figures its result prints beside ours), at a size that can meet it: the
# gradient flows of fig. 11a/11c and the rotation estimate need their own iteration counts (one seed: 4 s, 12 s and
# 23 s measured), the others meet theirs at --quick.
FULL_SIZE = {"tron-fig11a", "tron-fig11c", "tron-rotation"}
PAPER_BOUNDS = {
    "tron-fig11a": lambda m: m["converged_runs"] == m["runs"] and m["final_max_bearing_error_deg"] < 0.01,
    "tron-fig11c": lambda m: (m["converged_runs"] == m["runs"] and m["final_max_bearing_error_deg"] < 0.01
                              and m["final_range_edge_error_m"] < 1e-3),
    # ~3 deg median, < 8 deg max (real images); noiseless: exact
    "tron-rotation": lambda m: m["median_error_deg"] <= 3.0 and m["max_error_deg"] < 8.0
                               and m["noiseless_max_error_rad"] < 1e-6,
    # distributed close to centralized (Fig. 10); noiseless: the true shape
    "tron-localization": lambda m: m["error_ratio_to_centralized"] < 2.0 and m["noiseless_max_rmse_m"] < 0.01,
    # scale and shape steps recovered (Fig. 13a, b); noisy motion plateau at most the hardware's ~5 deg
    "tron-exp": lambda m: (m["scale_final_distance_error_m"] < 1e-6 and m["shape_final_distance_error_m"] < 1e-6
                           and m["motion_noisy_plateau_bearing_error_deg"] <= 5.0),
    # the zeroing CBF keeps D_c (Ibuki et al. 2020); attitudes synchronised
    "poster-flocking": lambda m: m["min_distance_m"] >= m["safety_distance_m"] and m["final_attitude_spread_deg"] < 1.0,
    # every start within 5 cm of the desired 2 m (the paper's hardware did not get there, Fig. 26)
    "ibvr-triangle": lambda m: m["converged_runs_5cm"] == m["runs"] and m["final_max_distance_error_m"] < 0.05,
    # error toward zero (Fig. 27): what is left is the far-field area model's bias at 2 m
    "ibvr-distance": lambda m: (m["converged_runs_5cm"] == m["runs"]
                                and abs(m["final_max_distance_error_m"] - m["area_model_error_at_desired_m"]) < 1e-3),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", QUICK)
def test_every_other_reproduction_meets_its_paper_bound(tmp_path, name):
    """The README's reproductions, one seed each: result.json with finite figures that meet the paper's bound,
    and the PNG plots it names."""
    quick = name not in FULL_SIZE
    result = run_reproduction(name, tmp_path, seeds=1, quick=quick)
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved == result and saved["name"] == name and ("--quick" in saved["notes"]) is quick
    numbers = [v for v in saved["metrics"].values() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    assert numbers and all(math.isfinite(v) for v in numbers)
    assert PAPER_BOUNDS[name](saved["metrics"]), (saved["metrics"], saved["paper"])
    assert saved["plots"] and all((tmp_path / p).stat().st_size > 1000 for p in saved["plots"])
    assert format_table(result).row_count >= len(saved["metrics"])


def test_the_paper_bounds_fail_on_the_quick_sizes_they_are_not_met_at():
    """Control: the bounds are not met by what --quick gives for the three that need their full size (measured)."""
    quick = {"tron-fig11a": {"runs": 1, "converged_runs": 0, "final_max_bearing_error_deg": 0.164},
             "tron-fig11c": {"runs": 1, "converged_runs": 0, "final_max_bearing_error_deg": 1.49,
                             "final_range_edge_error_m": 0.0106},
             "tron-rotation": {"median_error_deg": 84.7, "max_error_deg": 175.6, "noiseless_max_error_rad": 0.00115}}
    assert set(quick) == FULL_SIZE and set(PAPER_BOUNDS) == set(QUICK)
    assert not any(PAPER_BOUNDS[name](metrics) for name, metrics in quick.items())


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
