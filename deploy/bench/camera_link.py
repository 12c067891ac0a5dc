"""`zenflock bench perception --source FILE`: per-frame perception on the camera link (decode, undistort, pipeline)
beside the same pipeline on simulated frames; without a file of its own, the rendered frames through an MP4 (mp4v,
the installed wheel's lossy codec) and the detections that survive it."""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from deploy.bench.rendered_scenes import SceneParams, generate_scene_frames

FRAMES = 60
FPS = 30.0


# CPU time of the loop's thread: the reader decodes on its own thread meanwhile, and on a loaded machine wall time
# would charge the pipeline for the cores it waited for (measured: 6-12 ms wall beside 4-5 ms CPU, 4 jobs on 2 cores)
CLOCK = time.thread_time


def _sim_pass(images, intrinsics, colours, radius_m: float) -> tuple[float, list[dict[int, np.ndarray]]]:
    """Mean CPU ms per VisionPipeline.step on frames handed over as arrays (as the world's arrive), and the
    bearings seen."""
    from perception.vision_pipeline import VisionPipeline
    pipeline = VisionPipeline(colours, radius_m)
    seen, total_s = [], 0.0
    for k, image in enumerate(images):
        started = CLOCK()
        reading = pipeline.step({"front": image}, {"front": intrinsics}, k / FPS)
        total_s += CLOCK() - started
        seen.append({m.neighbour: np.asarray(m.bearing_body) for m in reading.measurements})
    return 1e3 * total_s / len(images), seen


def _decode_pass(path: Path) -> tuple[float, list[np.ndarray]]:
    """Mean CPU ms (every thread of the process: FFmpeg decodes on threads of its own) to read and decode one frame
    of `path` to RGB, as the camera link's reader does, and the frames."""
    from agent.links.camera_source import VideoCaptureSource
    source = VideoCaptureSource(str(path))
    frames, total_s = [], 0.0
    try:
        while True:
            started = time.process_time()
            rgb, *_ = source.read()
            if rgb is None:
                break
            total_s += time.process_time() - started
            frames.append(rgb)
    finally:
        source.close()
    return (1e3 * total_s / len(frames) if frames else math.nan), frames


def _link_pass(path: Path, frames: int, intrinsics, colours, radius_m: float, distortion=None):
    """The camera link on `path` (every frame, none dropped): mean CPU ms per frame of the loop's poll that
    perceives it (undistort, pipeline, measurements), the link's own wall-time figure, and the bearings seen."""
    from agent.links.camera import CameraFeed, CameraSensing
    from agent.links.camera_calibration import CameraCalibration
    from agent.links.camera_source import FrameReader, VideoCaptureSource
    calibration = CameraCalibration(intrinsics.matrix, np.zeros(5) if distortion is None else distortion,
                                    intrinsics.width_px, intrinsics.height_px)
    reader = FrameReader(lambda: VideoCaptureSource(str(path)), size_px=(intrinsics.width_px, intrinsics.height_px),
                         pace="every_frame")
    link = CameraSensing([CameraFeed("front", reader, calibration)], agent=0, colours=colours,
                         marker_radius_m=radius_m)
    seen, cpu_s = [], 0.0
    deadline = time.monotonic() + 60.0 + frames
    try:
        while len(seen) < frames and time.monotonic() < deadline and not (reader.finished and reader.take() is None):
            before, started = link.frames, CLOCK()
            link.poll()
            if link.frames > before:
                cpu_s += CLOCK() - started
                seen.append({m.neighbour: np.asarray(m.bearing_body) for m in link.latest().measurements})
            else:
                time.sleep(0.0005)  # the reader thread decodes the next frame
    finally:
        link.close()
    frames_seen = max(link.frames, 1)
    return 1e3 * cpu_s / frames_seen, 1e3 * link.perception_s / frames_seen, seen


def _agreement(raw, played, neighbours: int) -> dict:
    differences = [math.degrees(math.acos(float(np.clip(raw[k][j] @ played[k][j], -1.0, 1.0))))
                   for k in range(min(len(raw), len(played))) for j in raw[k] if j in played[k]]
    markers = neighbours * len(raw)
    return {"mp4v_bearing_difference_deg_median": float(np.median(differences)) if differences else math.nan,
            "detected_fraction_raw": sum(map(len, raw)) / markers,
            "detected_fraction_mp4v": sum(map(len, played)) / markers}


def bench_camera_link(source: Path | None, frames: int = FRAMES) -> dict:
    """The figures (ms are CPU means per frame): sim (pipeline on rendered frames), decode (read + decode + RGB),
    camera_link (undistort + pipeline + measurements on decoded frames), camera_link_undistorting (the same with
    k1 = -0.25: frames remapped), camera_link_wall (what the agent's status reports), pipeline_on_decoded (the
    pipeline alone on the decoded frames: what the link adds is camera_link minus this, what the codec's noise adds
    is this minus sim), and whether camera_link <= sim + decode."""
    from agent.links.camera_source import VideoCaptureSource
    from deploy.user_errors import UsageError
    if source is not None:  # refused before anything is rendered
        try:
            VideoCaptureSource(str(source)).close()
        except OSError as exc:
            raise UsageError(f"--source {source}: {exc}") from None
    params = SceneParams()
    scenes = list(generate_scene_frames(frames, params))
    colours = scenes[0].colours
    sim_ms, raw = _sim_pass([s.image for s in scenes], scenes[0].intrinsics, colours, params.marker_radius_m)
    with tempfile.TemporaryDirectory() as folder:
        path = source
        if path is None:
            path = Path(folder) / "rendered.mp4"
            writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (params.width_px,
                                                                                       params.height_px))
            for scene in scenes:
                writer.write(cv2.cvtColor(scene.image, cv2.COLOR_RGB2BGR))
            writer.release()
        decode_ms, decoded_frames = _decode_pass(path)
        decoded = len(decoded_frames)
        size = (decoded_frames[0].shape[1], decoded_frames[0].shape[0]) if decoded_frames else (0, 0)
        if not decoded:
            raise UsageError(f"--source {source}: OpenCV decodes no frame of it")
        from control.camera_model import Intrinsics
        intrinsics = (scenes[0].intrinsics if size == (params.width_px, params.height_px)
                      else Intrinsics.from_vertical_fov(60.0, *size))
        pipeline_ms, _ = _sim_pass(decoded_frames, intrinsics, colours, params.marker_radius_m)
        link_ms, link_wall_ms, played = _link_pass(path, decoded, intrinsics, colours, params.marker_radius_m)
        bent_ms, _, _ = _link_pass(path, decoded, intrinsics, scenes[0].colours, params.marker_radius_m,
                                np.array([-0.25, 0.0, 0.0, 0.0, 0.0]))
    figures = {"source": str(source) if source is not None else "rendered frames -> mp4v", "frames": decoded,
               "width_px": size[0], "height_px": size[1], "ms_per_frame_sim": sim_ms, "ms_per_frame_decode": decode_ms,
               "ms_per_frame_camera_link": link_ms, "ms_per_frame_camera_link_undistorting": bent_ms,
               "ms_per_frame_camera_link_wall": link_wall_ms, "ms_per_frame_pipeline_on_decoded": pipeline_ms,
               "camera_link_within_sim_plus_decode": bool(link_ms <= sim_ms + decode_ms)}
    if source is None:
        figures.update(_agreement(raw, played, params.neighbours))
    return figures
