"""deploy/bench/perception.py: the JSON keys, per-band tables for both range methods, per-stage times, and the report."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json

import pytest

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


@pytest.mark.slow
def test_camera_link_bench_plays_its_own_frames_through_mp4v_and_a_given_file(tmp_path):
    """`bench perception --source`: every frame decoded and perceived by the camera link; the rendered frames' own
    MP4 reports what survives the codec; a file that is not a video is one line."""
    from deploy.bench.camera_link import bench_camera_link
    from deploy.user_errors import UsageError

    result = bench_camera_link(None, frames=4)
    assert result["frames"] == 4 and json.loads(json.dumps(result)) == result
    for key in ("ms_per_frame_sim", "ms_per_frame_decode", "ms_per_frame_camera_link",
                "ms_per_frame_camera_link_undistorting", "ms_per_frame_pipeline_on_decoded"):
        assert result[key] > 0.0, key
    assert 0.0 < result["detected_fraction_mp4v"] <= 1.0 and result["mp4v_bearing_difference_deg_median"] >= 0.0
    (tmp_path / "x.mp4").write_bytes(b"not a video")
    with pytest.raises(UsageError, match="--source .*x.mp4: cv2.VideoCapture cannot open"):
        bench_camera_link(tmp_path / "x.mp4", frames=2)
