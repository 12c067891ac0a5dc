"""`zenflock dataset`: rendered onboard frames with exact YOLO and KITTI labels of every visible marker, plus calibration."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

KITTI_CLASS = "Robot"


def sphere_bbox_px(centre_in_camera_m: np.ndarray, radius_m: float, k: np.ndarray) -> tuple[float, float, float, float] | None:
    """Tight (x0, y0, x1, y1) pixel box of a sphere's image, from the dual of its cone conic; None if not in front.

    The rays x of the sphere's visual cone satisfy x^T (a a^T - cos^2(alpha) I) x = 0; in pixels C = K^-T M K^-1, and a
    vertical line u = c is tangent when l^T C* l = 0 for l = (1, 0, -c), C* = C^-1 the dual conic.
    """
    c = np.asarray(centre_in_camera_m, dtype=float)
    distance = float(np.linalg.norm(c))
    if distance <= radius_m:
        return None
    a = c / distance
    cos_alpha = math.sqrt(1.0 - (radius_m / distance) ** 2)
    # The whole sphere must be in front of the camera for its image to be a bounded ellipse.
    if a[2] <= math.sin(math.asin(radius_m / distance)):
        return None
    k_inv = np.linalg.inv(k)
    conic = k_inv.T @ (np.outer(a, a) - cos_alpha**2 * np.eye(3)) @ k_inv
    dual = np.linalg.inv(conic)
    box = []
    for axis in (0, 1):
        # (dual[a,a]) - 2 c dual[a,2] + c^2 dual[2,2] = 0
        qa, qb, qc = dual[2, 2], -2.0 * dual[axis, 2], dual[axis, axis]
        disc = qb * qb - 4.0 * qa * qc
        if disc < 0.0 or qa == 0.0:
            return None
        roots = sorted(((-qb - math.sqrt(disc)) / (2.0 * qa), (-qb + math.sqrt(disc)) / (2.0 * qa)))
        box.append(roots)
    return box[0][0], box[1][0], box[0][1], box[1][1]


def kitti_sphere_from_label(fields: list[str]) -> tuple[np.ndarray, float]:
    """KITTI label line fields -> (sphere centre in camera frame, radius): the box is the sphere's bounding cube.

    KITTI's location is the bottom centre of the 3-D box (camera y points down), so the centre is h/2 above it.
    """
    h, w, l = (float(v) for v in fields[8:11])
    x, y, z = (float(v) for v in fields[11:14])
    return np.array([x, y - h / 2.0, z]), h / 2.0


def _scenario_settings(scenario_path: str | Path) -> dict:
    """Camera, marker and swarm settings from a scenario (keys absent from the schema fall back to defaults)."""
    from deploy.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    sensing = scenario.sensing
    return {
        "count": scenario.agents.count,
        "spread_m": float(scenario.agents.initial_spread_m),
        "seed": scenario.seed,
        "fov_deg": float(getattr(sensing, "fov_deg", 90.0)),
        "width_px": int(getattr(sensing, "width", 320)),
        "height_px": int(getattr(sensing, "height", 240)),
        "marker_radius_m": float(getattr(sensing, "marker_radius_m", 0.1)),
    }


def write_dataset(scenario_path: str | Path, frames: int, out_dir: str | Path) -> dict:
    """Render `frames` onboard frames of the scenario's swarm in random poses and write exact labels.

    Layout: images/NNNNNN.png, labels/NNNNNN.txt (YOLO: class cx cy w h, normalised), kitti/label_2/NNNNNN.txt (15
    fields: type truncated occluded alpha x0 y0 x1 y1 h w l x y z rotation_y), kitti/calib/NNNNNN.txt (P2 = [K | 0]),
    kitti/image_2 (hard links), dataset.json (class names, camera, counts). Class = vehicle index (the marker colour).
    Vehicles are posed as point vehicles around the observer; truth is exact (no label noise). Returns the summary.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import cv2

    from sim.cameras import CameraRig, marker_centres_world_m, marker_radii_m, set_point_vehicle_pose
    from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec
    from sim.world_config import marker_colour

    if frames < 1:
        raise ValueError(f"frames must be >= 1: got {frames}")
    settings = _scenario_settings(scenario_path)
    count = max(settings["count"], 2)
    out = Path(out_dir)
    for sub in ("images", "labels", "kitti/label_2", "kitti/calib", "kitti/image_2"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng([settings["seed"], 0xDA7A])
    specs = tuple(VehicleSpec(i, "point", (3.0 * i, 0.0, 1.0), marker_colour(i, count), marker_radius_m=settings["marker_radius_m"])
                  for i in range(count))
    world = PhysicsWorld(WorldSpec(vehicles=specs, camera_fov_deg=settings["fov_deg"], camera_width=settings["width_px"],
                                   camera_height=settings["height_px"]))
    radii = marker_radii_m(world)
    boxes = 0
    with CameraRig(world) as rig:
        intrinsics = rig.intrinsics(0)
        k = intrinsics.matrix
        calibration = "P2: " + " ".join(f"{v:.12e}" for v in np.hstack((k, np.zeros((3, 1)))).ravel()) + "\n"
        for index in range(frames):
            observer = int(rng.integers(count))
            yaw = rng.uniform(-math.pi, math.pi)
            set_point_vehicle_pose(world, observer, np.array([0.0, 0.0, 1.0]), yaw)
            heading = np.array([math.cos(yaw), math.sin(yaw), 0.0])
            for j in range(count):
                if j == observer:
                    continue
                # Mostly ahead of the observer, 1-6 m away, at varied heights; some fall outside the view.
                bearing = yaw + rng.uniform(-0.9, 0.9)
                distance = rng.uniform(1.0, 6.0)
                position = np.array([distance * math.cos(bearing), distance * math.sin(bearing), rng.uniform(0.4, 1.8)])
                set_point_vehicle_pose(world, j, position, rng.uniform(-math.pi, math.pi))
            del heading
            frame = rig.render(observer)
            centres = marker_centres_world_m(world)
            yaws = [math.atan2(r[1, 0], r[0, 0]) for r in world.rotations_world_body()]
            yolo_lines, kitti_lines = [], []
            for j in range(count):
                if j == observer:
                    continue
                centre_camera = frame.rotation_world_camera.T @ (centres[j] - frame.position_world_camera_m)
                box = sphere_bbox_px(centre_camera, float(radii[j]), k)
                if box is None:
                    continue
                x0, y0, x1, y1 = box
                # Pixel centres run 0..W-1, so the image spans -0.5..W-0.5.
                cx0, cy0 = max(x0, -0.5), max(y0, -0.5)
                cx1, cy1 = min(x1, intrinsics.width_px - 0.5), min(y1, intrinsics.height_px - 0.5)
                if cx1 <= cx0 or cy1 <= cy0:
                    continue
                truncated = 1.0 - (cx1 - cx0) * (cy1 - cy0) / ((x1 - x0) * (y1 - y0))
                width, height = intrinsics.width_px, intrinsics.height_px
                yolo_lines.append(f"{j} {(cx0 + cx1) / 2 / width + 0.5 / width:.6f} {(cy0 + cy1) / 2 / height + 0.5 / height:.6f} "
                                  f"{(cx1 - cx0) / width:.6f} {(cy1 - cy0) / height:.6f}")
                size = 2.0 * float(radii[j])
                # Object yaw about the camera's y (down) axis: heading of the body x axis in the camera x-z plane.
                heading_camera = frame.rotation_world_camera.T @ np.array([math.cos(yaws[j]), math.sin(yaws[j]), 0.0])
                rotation_y = math.atan2(-heading_camera[2], heading_camera[0])
                alpha = rotation_y - math.atan2(centre_camera[0], centre_camera[2])
                alpha = math.atan2(math.sin(alpha), math.cos(alpha))
                bottom = centre_camera + np.array([0.0, size / 2.0, 0.0])
                kitti_lines.append(
                    f"{KITTI_CLASS}{j} {truncated:.4f} 0 {alpha:.6f} {cx0:.3f} {cy0:.3f} {cx1:.3f} {cy1:.3f} "
                    f"{size:.6f} {size:.6f} {size:.6f} {bottom[0]:.6f} {bottom[1]:.6f} {bottom[2]:.6f} {rotation_y:.6f}"
                )
            name = f"{index:06d}"
            image_path = out / "images" / f"{name}.png"
            cv2.imwrite(str(image_path), cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR))
            kitti_image = out / "kitti" / "image_2" / f"{name}.png"
            if kitti_image.exists():
                kitti_image.unlink()
            try:
                os.link(image_path, kitti_image)
            except OSError:
                kitti_image.write_bytes(image_path.read_bytes())
            (out / "labels" / f"{name}.txt").write_text("".join(line + "\n" for line in yolo_lines))
            (out / "kitti" / "label_2" / f"{name}.txt").write_text("".join(line + "\n" for line in kitti_lines))
            (out / "kitti" / "calib" / f"{name}.txt").write_text(calibration)
            boxes += len(yolo_lines)
    world.close()
    summary = {
        "frames": frames,
        "boxes": boxes,
        "classes": {str(i): f"vehicle{i}" for i in range(count)},
        "camera": {"width_px": intrinsics.width_px, "height_px": intrinsics.height_px, "fov_deg": settings["fov_deg"],
                   "K": k.tolist()},
        "marker_radius_m": settings["marker_radius_m"],
        "out_dir": str(out),
    }
    (out / "dataset.json").write_text(json.dumps(summary, indent=2))
    return summary
