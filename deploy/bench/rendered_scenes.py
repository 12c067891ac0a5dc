"""Rendered scenes for the perception benches: an observer's frames of neighbours' markers 1-6 m away, with the truth
of every marker (`bench perception` measures the pipeline on them, `bench perception --source` the camera link)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SceneParams:
    """Random scenes: an observer and `neighbours` point vehicles whose markers sit 1-6 m away anywhere in view."""

    neighbours: int = 3
    min_distance_m: float = 1.0
    max_distance_m: float = 6.0
    marker_radius_m: float = 0.15
    fov_deg: float = 90.0
    width_px: int = 320
    height_px: int = 240
    min_separation_rad: float = 0.03  # extra angular gap between markers so they do not overlap
    seed: int = 0


@dataclass(frozen=True)
class SceneFrame:
    """One rendered observer frame with the truth for every neighbour (camera frame, OpenCV axes)."""

    image: np.ndarray
    intrinsics: object
    truth_bearing_in_camera: dict[int, np.ndarray]
    truth_range_m: dict[int, float]
    colours: dict[int, tuple[float, float, float]]


def generate_scene_frames(frames: int, params: SceneParams = SceneParams()):
    """Yield `frames` SceneFrames: observer 0 at a random yaw, neighbours placed uniformly in pixels and distance.

    Each neighbour's marker lies fully inside the image; marker truth is body + R marker_offsets_body_m[i].
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sim.cameras import CameraRig, marker_centres_world_m, set_point_vehicle_pose
    from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec
    from sim.world_config import marker_colour

    count = params.neighbours + 1
    rng = np.random.default_rng(params.seed)
    specs = tuple(
        VehicleSpec(i, "point", (3.0 * i, 0.0, 1.0), marker_colour(i, count), marker_radius_m=params.marker_radius_m)
        for i in range(count)
    )
    world = PhysicsWorld(WorldSpec(vehicles=specs, camera_fov_deg=params.fov_deg, camera_width=params.width_px,
                                   camera_height=params.height_px))
    colours = {i: tuple(marker_colour(i, count)[:3]) for i in range(1, count)}
    radius = params.marker_radius_m
    with CameraRig(world) as rig:
        intrinsics = rig.intrinsics(0)
        for _ in range(frames):
            set_point_vehicle_pose(world, 0, np.array([0.0, 0.0, 1.0]), rng.uniform(-math.pi, math.pi))
            camera_position, camera_rotation = rig.camera_pose_world(0)
            placed: list[tuple[np.ndarray, float]] = []
            for j in range(1, count):
                for _attempt in range(200):
                    distance = rng.uniform(params.min_distance_m, params.max_distance_m)
                    alpha = math.asin(radius / distance)
                    margin = intrinsics.fx_px * math.tan(alpha) * 1.5 + 2.0
                    u = rng.uniform(margin, intrinsics.width_px - 1 - margin)
                    v = rng.uniform(margin, intrinsics.height_px - 1 - margin)
                    ray_camera = intrinsics.rays_in_camera([[u, v]])[0]
                    # Off-axis the ellipse grows: keep the far tip inside too.
                    centre = camera_position + distance * (camera_rotation @ ray_camera)
                    if centre[2] - world.marker_offsets_body_m[j][2] < 0.05:
                        continue
                    ray_world = camera_rotation @ ray_camera
                    if all(math.acos(float(np.clip(ray_world @ other, -1, 1))) > alpha + other_alpha + params.min_separation_rad + 0.1
                           for other, other_alpha in placed):
                        break
                placed.append((ray_world, alpha))
                set_point_vehicle_pose(world, j, centre - world.marker_offsets_body_m[j], rng.uniform(-math.pi, math.pi))
            frame = rig.render(0)
            truth = marker_centres_world_m(world)
            bearings, ranges = {}, {}
            for j in range(1, count):
                vector = frame.rotation_world_camera.T @ (truth[j] - frame.position_world_camera_m)
                ranges[j] = float(np.linalg.norm(vector))
                bearings[j] = vector / ranges[j]
            yield SceneFrame(frame.image, frame.intrinsics, bearings, ranges, colours)
    world.close()
