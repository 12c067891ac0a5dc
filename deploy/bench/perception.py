"""`zenflock bench perception`: marker bearing/range accuracy per distance band and per-frame time on rendered frames."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from deploy.bench.dispatch import BenchOptions
from deploy.bench.rendered_scenes import SceneParams, generate_scene_frames

DISTANCE_BANDS_M = ((1.0, 2.0), (2.0, 3.0), (3.0, 4.0), (4.0, 5.0), (5.0, 6.0))
STAGES = ("detect", "track", "range_filter")  # timed inside VisionPipeline.step; the rest of the step is "other"
CAMERA = "front"
FRAME_PERIOD_S = 1.0 / 30.0  # time between bench frames given to the pipeline (the range filter's dt)


def _stats(values: np.ndarray) -> tuple[float, float]:
    values = values[np.isfinite(values)]
    if len(values) == 0:
        return math.nan, math.nan
    return float(np.median(values)), float(np.percentile(values, 95))


class _StageClock:
    """Stands in for one of VisionPipeline's parts: forwards every call to `inner`, adding its wall time to times[stage]."""

    def __init__(self, inner: object, times: dict[str, float], stage: str) -> None:
        self._inner, self._times, self._stage = inner, times, stage

    def __getattr__(self, name: str):
        attribute = getattr(self._inner, name)
        if not callable(attribute):
            return attribute

        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return attribute(*args, **kwargs)
            finally:
                self._times[self._stage] += 1000.0 * (time.perf_counter() - start)

        return timed


def _timed_pipeline(colours: dict[int, tuple[float, float, float]], marker_radius_m: float, detection_params):
    """A VisionPipeline whose detector, tracker and range filters add their time per call to the returned dict (ms)."""
    from perception.range_filter import RangeKalman
    from perception.tracking import IouTracker
    from perception.vision_pipeline import VisionPipeline

    pipeline = VisionPipeline(colours, marker_radius_m, detection_params=detection_params)
    times = dict.fromkeys(STAGES, 0.0)
    pipeline.detector = _StageClock(pipeline.detector, times, "detect")
    pipeline.trackers[CAMERA] = _StageClock(IouTracker(pipeline.tracker_params), times, "track")
    for identity in colours:  # a filter per neighbour, as once every neighbour has been seen
        pipeline.filters[identity] = _StageClock(RangeKalman(pipeline.range_filter_params), times, "range_filter")
    return pipeline, times


def bench_perception(frames: int = 60, params: SceneParams = SceneParams(), detection_params=None) -> dict:
    """Render `frames` random scenes, run one robot's VisionPipeline.step on each, compare detections with truth.

    Returns the JSON-able result dict. Keys: bearing_error_deg_median/_p95, range_error_rel_median/_p95 (default
    range method), the same for range_area_* and range_angular_radius_*, ms_per_frame_median (the whole
    VisionPipeline.step: detection + tracking + range filter + measurements, all neighbours of one frame),
    ms_per_frame_<stage>_median for each of STAGES and "other", ms_per_frame_render_median, detected_fraction,
    bands (per distance band, both range methods), params. Accuracy uses the raw detections (scenes are independent,
    so the range filter's smoothing across frames would only blur them).
    """
    from perception.marker_detection import DetectionParams

    detection_params = detection_params or DetectionParams()
    pipeline, stage_times = None, {}
    rows = []  # distance, bearing error deg, rel error angular radius, rel error area, rel error chosen
    step_ms, render_ms = [], []
    stage_ms: dict[str, list[float]] = {stage: [] for stage in STAGES + ("other",)}
    missed = 0
    scenes = generate_scene_frames(frames, params)
    for index in range(frames):
        start = time.perf_counter()
        scene = next(scenes, None)
        if scene is None:
            break
        render_ms.append(1000.0 * (time.perf_counter() - start))
        if pipeline is None:
            pipeline, stage_times = _timed_pipeline(scene.colours, params.marker_radius_m, detection_params)
        stage_times.update(dict.fromkeys(STAGES, 0.0))
        start = time.perf_counter()
        reading = pipeline.step({CAMERA: scene.image}, {CAMERA: scene.intrinsics}, index * FRAME_PERIOD_S)
        step_ms.append(1000.0 * (time.perf_counter() - start))
        for stage in STAGES:
            stage_ms[stage].append(stage_times[stage])
        stage_ms["other"].append(step_ms[-1] - sum(stage_times.values()))
        detections = {measurement.neighbour: measurement.detection for measurement in reading.measurements}
        for j, bearing in scene.truth_bearing_in_camera.items():
            distance = scene.truth_range_m[j]
            detection = detections.get(j)
            if detection is None:
                missed += 1
                rows.append((distance, math.nan, math.nan, math.nan, math.nan))
                continue
            error_deg = math.degrees(math.acos(float(np.clip(detection.bearing_in_camera @ bearing, -1.0, 1.0))))
            rows.append((distance, error_deg, abs(detection.range_from_angular_radius_m / distance - 1.0),
                         abs(detection.range_from_area_m / distance - 1.0), abs(detection.range_m / distance - 1.0)))
    next(scenes, None)  # let the generator close its world
    table = np.array(rows, dtype=float).reshape(-1, 5)
    result = {
        "frames": frames,
        "markers": len(table),
        "detected_fraction": float(1.0 - missed / max(len(table), 1)),
        "range_method": detection_params.range_method,
    }
    result["bearing_error_deg_median"], result["bearing_error_deg_p95"] = _stats(table[:, 1])
    result["range_error_rel_median"], result["range_error_rel_p95"] = _stats(table[:, 4])
    result["range_angular_radius_error_rel_median"], result["range_angular_radius_error_rel_p95"] = _stats(table[:, 2])
    result["range_area_error_rel_median"], result["range_area_error_rel_p95"] = _stats(table[:, 3])
    result["ms_per_frame_median"] = float(np.median(step_ms)) if step_ms else math.nan
    result["ms_per_frame_p95"] = float(np.percentile(step_ms, 95)) if step_ms else math.nan
    for stage, values in stage_ms.items():
        result[f"ms_per_frame_{stage}_median"] = float(np.median(values)) if values else math.nan
    result["ms_per_frame_render_median"] = float(np.median(render_ms[1:] or render_ms)) if render_ms else math.nan
    bands = []
    for low, high in DISTANCE_BANDS_M:
        rows_in = table[(table[:, 0] >= low) & (table[:, 0] < high + (1e-9 if high == DISTANCE_BANDS_M[-1][1] else 0.0))]
        band = {"band_m": [low, high], "markers": int(len(rows_in)), "detected": int(np.isfinite(rows_in[:, 1]).sum())}
        band["bearing_error_deg_median"], band["bearing_error_deg_p95"] = _stats(rows_in[:, 1])
        band["angular_radius_error_rel_median"], band["angular_radius_error_rel_p95"] = _stats(rows_in[:, 2])
        band["area_error_rel_median"], band["area_error_rel_p95"] = _stats(rows_in[:, 3])
        bands.append(band)
    result["bands"] = bands
    result["params"] = {k: getattr(params, k) for k in params.__dataclass_fields__}
    return result


def format_report(result: dict) -> str:
    """A per-band table for both range methods, then the totals."""
    lines = [
        f"perception bench: {result['frames']} frames, {result['markers']} markers, detected {100 * result['detected_fraction']:.1f}%"
        f"  ({result['params']['width_px']}x{result['params']['height_px']}, fov {result['params']['fov_deg']} deg, marker r {result['params']['marker_radius_m']} m)",
        f"{'band m':>8} {'n':>4} {'bearing med/p95 deg':>20} {'angular-radius med/p95 %':>26} {'area med/p95 %':>18}",
    ]
    for band in result["bands"]:
        low, high = band["band_m"]
        lines.append(
            f"{low:>3.0f}-{high:<4.0f} {band['markers']:>4} {band['bearing_error_deg_median']:>9.3f}/{band['bearing_error_deg_p95']:<10.3f}"
            f" {100 * band['angular_radius_error_rel_median']:>12.2f}/{100 * band['angular_radius_error_rel_p95']:<13.2f}"
            f" {100 * band['area_error_rel_median']:>8.2f}/{100 * band['area_error_rel_p95']:<9.2f}"
        )
    lines.append(
        f"total: bearing {result['bearing_error_deg_median']:.3f}/{result['bearing_error_deg_p95']:.3f} deg, range ({result['range_method']}) "
        f"{100 * result['range_error_rel_median']:.2f}/{100 * result['range_error_rel_p95']:.2f} %"
    )
    stages = " + ".join(f"{stage.replace('_', ' ')} {result[f'ms_per_frame_{stage}_median']:.2f}" for stage in STAGES + ("other",))
    lines.append(
        f"perception step {result['ms_per_frame_median']:.2f} ms/frame median (p95 {result['ms_per_frame_p95']:.2f}); "
        f"stage medians {stages} ms; render {result['ms_per_frame_render_median']:.2f} ms/frame"
    )
    return "\n".join(lines)



def run(options: BenchOptions) -> dict:
    """`zenflock bench perception`: 60 frames; prints the per-band tables, returns the flat figures. With --source
    (a video file; "rendered" for the bench's own frames through an MP4): the camera link's cost per frame instead."""
    if options.source is not None:
        from deploy.bench.camera_link import bench_camera_link
        return bench_camera_link(None if options.source == "rendered" else Path(options.source))
    result = bench_perception(frames=60)
    print(format_report(result))  # the per-distance-band tables for both range methods
    return {k: v for k, v in result.items() if isinstance(v, (int, float, str))}
