"""deploy/bench/perception.py: the JSON keys, per-band tables for both range methods, per-stage times, and the report."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json

from deploy.bench.perception import STAGES, SceneParams, bench_perception, format_report


def test_bench_keys_bands_and_json():
    result = bench_perception(frames=6, params=SceneParams(seed=2))
    saved = json.loads(json.dumps(result))  # the result is JSON-able as it is
    for key in ("bearing_error_deg_median", "bearing_error_deg_p95", "range_error_rel_median", "range_error_rel_p95",
                "ms_per_frame_median", "range_area_error_rel_median", "range_angular_radius_error_rel_p95"):
        assert key in saved
    assert [band["band_m"] for band in saved["bands"]] == [[1.0, 2.0], [2.0, 3.0], [3.0, 4.0], [4.0, 5.0], [5.0, 6.0]]
    assert {"angular_radius_error_rel_median", "area_error_rel_median"} <= set(saved["bands"][0])
    assert result["ms_per_frame_median"] > 0.0
    assert all(f"ms_per_frame_{stage}_median" in saved for stage in STAGES + ("other",))
    assert all(saved[f"ms_per_frame_{stage}_median"] >= 0.0 for stage in STAGES)
    assert 0.0 < saved["ms_per_frame_detect_median"] <= saved["ms_per_frame_median"] <= saved["ms_per_frame_p95"]
    out = format_report(result)
    assert "angular-radius" in out and "perception step" in out and "range filter" in out
    assert out.count("\n") == 8
    assert SceneParams().marker_radius_m == 0.15
