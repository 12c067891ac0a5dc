"""Per-vehicle onboard camera frames rendered headless from a PhysicsWorld, with intrinsics K and camera pose truth.

Frames follow perception's convention (perception/camera_model.py): image rows top to bottom, pixel (0, 0) at the
centre of the top-left pixel, camera frame x right, y down, z forward (OpenCV). MuJoCo cameras look along their own
-z with +y up; rotation_world_camera below is already converted (R_cv = R_mujoco diag(1, -1, -1)). Set MUJOCO_GL
(e.g. "egl") before mujoco is first imported to render without a display.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from perception.camera_model import MUJOCO_TO_CV, Intrinsics
from perception.vision_pipeline import CameraMount
from sim.physics import PhysicsWorld


@dataclass(frozen=True)
class CameraFrame:
    """One exposure of vehicle `vehicle`'s camera: pixels, intrinsics and the truth at exposure time."""

    vehicle: int
    camera_name: str
    time_s: float
    step: int
    image: np.ndarray  # (H, W, 3) uint8 RGB
    intrinsics: Intrinsics
    position_world_camera_m: np.ndarray  # (3,) optical centre, world ENU
    rotation_world_camera: np.ndarray  # (3, 3) camera (OpenCV axes) -> world
    rotation_world_body: np.ndarray  # (3, 3) vehicle attitude at exposure (what the IMU reports)


class CameraRig:
    """One offscreen renderer shared by every vehicle camera of a PhysicsWorld; close() it (or use `with`)."""

    def __init__(self, world: PhysicsWorld, width_px: int | None = None, height_px: int | None = None) -> None:
        self.world = world
        self.width_px = int(width_px if width_px is not None else world.spec.camera_width)
        self.height_px = int(height_px if height_px is not None else world.spec.camera_height)
        model = world.model
        if self.width_px > model.vis.global_.offwidth or self.height_px > model.vis.global_.offheight:
            raise ValueError(
                f"camera size {self.width_px}x{self.height_px} exceeds the offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}"
            )
        self.camera_ids = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name) for name in world.camera_names], dtype=np.int64
        )
        self._intrinsics = tuple(
            Intrinsics.from_vertical_fov(float(model.cam_fovy[cam]), self.width_px, self.height_px) for cam in self.camera_ids
        )
        self._renderer: mujoco.Renderer | None = mujoco.Renderer(model, self.height_px, self.width_px)

    def intrinsics(self, vehicle: int) -> Intrinsics:
        return self._intrinsics[vehicle]

    def camera_pose_world(self, vehicle: int) -> tuple[np.ndarray, np.ndarray]:
        """(position_world_camera_m, rotation_world_camera with OpenCV axes) from MuJoCo's camera state."""
        data = self.world.data
        cam = self.camera_ids[vehicle]
        return data.cam_xpos[cam].copy(), data.cam_xmat[cam].reshape(3, 3) @ MUJOCO_TO_CV

    def render(self, vehicle: int) -> CameraFrame:
        """Render vehicle `vehicle`'s camera at the world's current state (costs ~6 ms at 320x240)."""
        if self._renderer is None:
            raise RuntimeError("CameraRig is closed")
        world = self.world
        name = world.camera_names[vehicle]
        self._renderer.update_scene(world.data, camera=name)
        image = self._renderer.render()
        position, rotation = self.camera_pose_world(vehicle)
        return CameraFrame(
            vehicle=vehicle,
            camera_name=name,
            time_s=world.time_s,
            step=world.step_count,
            image=image,
            intrinsics=self._intrinsics[vehicle],
            position_world_camera_m=position,
            rotation_world_camera=rotation,
            rotation_world_body=world.rotations_world_body()[vehicle].copy(),
        )

    def render_all(self, vehicles: list[int] | None = None) -> dict[int, CameraFrame]:
        return {i: self.render(i) for i in (range(self.world.count) if vehicles is None else vehicles)}

    def camera_mount(self, vehicle: int) -> CameraMount:
        """The camera's optical centre and axes in the vehicle body frame (constant: the camera is fixed to the body)."""
        data = self.world.data
        body = self.world.body_ids[vehicle]
        rotation_world_body = data.xmat[body].reshape(3, 3)
        position, rotation = self.camera_pose_world(vehicle)
        offset = rotation_world_body.T @ (position - data.xpos[body])
        return CameraMount(tuple(float(v) for v in offset), rotation_world_body.T @ rotation)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> "CameraRig":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def marker_centres_world_m(world: PhysicsWorld) -> np.ndarray:
    """(N, 3) marker sphere centres: body position + R_world_body @ marker_offsets_body_m[i]."""
    return world.positions_m() + np.einsum("nij,nj->ni", world.rotations_world_body(), world.marker_offsets_body_m)


def marker_radii_m(world: PhysicsWorld) -> np.ndarray:
    """(N,) marker sphere radii in metres, read from the model."""
    model = world.model
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name) for name in world.marker_geom_names]
    return model.geom_size[ids, 0].copy()


def set_point_vehicle_pose(world: PhysicsWorld, vehicle: int, position_m: np.ndarray, yaw_rad: float) -> None:
    """Teleport a point vehicle (slides + yaw hinge) to a body position and yaw, then update kinematics and cameras.

    For posing test scenes and datasets; the autopilot is told to hold the new pose.
    """
    model, data = world.model, world.data
    name = world.camera_names[vehicle][: -len("_cam")]
    joints = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{name}_{axis}") for axis in ("x", "y", "z", "yaw")]
    if min(joints) < 0:
        raise ValueError(f"vehicle {vehicle} is not a point vehicle (no slide joints)")
    body = world.body_ids[vehicle]
    origin_m = model.body_pos[body]
    target = np.asarray(position_m, dtype=float).reshape(3)
    for joint, value in zip(joints, (*(target - origin_m), float(yaw_rad))):
        data.qpos[model.jnt_qposadr[joint]] = value
        data.qvel[model.jnt_dofadr[joint]] = 0.0
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    world.hold(vehicle)


def yaw_rotation(yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
