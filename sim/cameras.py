"""Per-vehicle onboard camera frames rendered headless from a PhysicsWorld, with intrinsics K and camera pose truth.

Frames follow perception's convention (control/camera_model.py): image rows top to bottom, pixel (0, 0) at the
centre of the top-left pixel, camera frame x right, y down, z forward (OpenCV). MuJoCo cameras look along their own
-z with +y up; rotation_world_camera below is already converted (R_cv = R_mujoco diag(1, -1, -1)). Set MUJOCO_GL
(e.g. "egl") before mujoco is first imported to render without a display.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from control.camera_model import MUJOCO_TO_CV, CameraMount, Intrinsics
from sim.camera_atlas import CameraAtlas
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
    """Offscreen renderers shared by every vehicle camera of a PhysicsWorld; close() it (or use `with`).

    Vehicle i's camera k is `world.camera_names_by_vehicle[i][k]`; camera 0 looks forward and is the default everywhere.
    """

    def __init__(self, world: PhysicsWorld, width_px: int | None = None, height_px: int | None = None, *,
                 sky: bool = True) -> None:
        self.world = world
        self.sky = sky  # False: no skybox, a black background (llvmpipe spent about half of a frame on the skybox)
        self.width_px = int(width_px if width_px is not None else world.spec.camera_width)
        self.height_px = int(height_px if height_px is not None else world.spec.camera_height)
        model = world.model
        if self.width_px > model.vis.global_.offwidth or self.height_px > model.vis.global_.offheight:
            raise ValueError(
                f"camera size {self.width_px}x{self.height_px} exceeds the offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}"
            )
        camera_id = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)  # noqa: E731
        self.camera_ids_by_vehicle = tuple(
            np.array([camera_id(name) for name in names], dtype=np.int64) for names in world.camera_names_by_vehicle
        )
        self.camera_ids = np.array([ids[0] for ids in self.camera_ids_by_vehicle], dtype=np.int64)
        self._intrinsics = tuple(
            tuple(Intrinsics.from_vertical_fov(float(model.cam_fovy[cam]), self.width_px, self.height_px) for cam in ids)
            for ids in self.camera_ids_by_vehicle
        )
        self._renderer: mujoco.Renderer | None = mujoco.Renderer(model, self.height_px, self.width_px)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = int(sky)
        self._segmentation_renderer: mujoco.Renderer | None = None  # made on first use
        self._atlas: CameraAtlas | None = None  # render_many's framebuffer, made on first use

    def camera_count(self, vehicle: int) -> int:
        """How many cameras vehicle `vehicle` carries."""
        return len(self.camera_ids_by_vehicle[vehicle])

    def _camera_id(self, vehicle: int, camera: int) -> int:
        """MuJoCo id of vehicle's camera `camera`, or an IndexError naming the valid range."""
        ids = self.camera_ids_by_vehicle[vehicle]
        if not 0 <= camera < len(ids):
            raise IndexError(f"vehicle {vehicle} has cameras 0..{len(ids) - 1}: got camera {camera}")
        return int(ids[camera])

    def intrinsics(self, vehicle: int, camera: int = 0) -> Intrinsics:
        """Pinhole K of vehicle's camera `camera` at this rig's image size."""
        self._camera_id(vehicle, camera)
        return self._intrinsics[vehicle][camera]

    def camera_pose_world(self, vehicle: int, camera: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(position_world_camera_m, rotation_world_camera with OpenCV axes) from MuJoCo's camera state."""
        data = self.world.data
        cam = self._camera_id(vehicle, camera)
        return data.cam_xpos[cam].copy(), data.cam_xmat[cam].reshape(3, 3) @ MUJOCO_TO_CV

    def render(self, vehicle: int, camera: int = 0) -> CameraFrame:
        """Render vehicle's camera `camera` at the world's current state (costs ~6-9 ms at 320x240)."""
        if self._renderer is None:
            raise RuntimeError("CameraRig is closed")
        world = self.world
        cam = self._camera_id(vehicle, camera)
        self._renderer.update_scene(world.data, camera=cam)
        return self._frame(vehicle, camera, self._renderer.render())

    def render_many(self, cameras: list[tuple[int, int]]) -> list[CameraFrame]:
        """Each (vehicle, camera) at the world's current state, drawn side by side and read back together
        (sim/camera_atlas.py): the first is `render`'s frame exactly, the others the same to one level in a few pixels (up to 0.12 % of them, measured)."""
        if self._renderer is None:
            raise RuntimeError("CameraRig is closed")
        if len(cameras) <= 1:
            return [self.render(vehicle, camera) for vehicle, camera in cameras]
        ids = [self._camera_id(vehicle, camera) for vehicle, camera in cameras]
        images = self.images_at(self.world.data, ids)
        return [self._frame(vehicle, camera, image) for (vehicle, camera), image in zip(cameras, images)]

    def images_at(self, data: mujoco.MjData, camera_ids: list[int]) -> list[np.ndarray]:
        """(H, W, 3) uint8 RGB of each MuJoCo camera id at `data`'s state (the world's, or a copy of it), as
        render_many draws them: one camera with the colour renderer, several side by side in the atlas."""
        if self._renderer is None:
            raise RuntimeError("CameraRig is closed")
        if len(camera_ids) <= 1:
            images = []
            for camera_id in camera_ids:
                self._renderer.update_scene(data, camera=int(camera_id))
                images.append(self._renderer.render())
            return images
        if self._atlas is None:
            self._atlas = CameraAtlas(self.world.model, self.width_px, self.height_px, sky=self.sky)
        return self._atlas.render(data, camera_ids)

    def _frame(self, vehicle: int, camera: int, image: np.ndarray) -> CameraFrame:
        world = self.world
        position, rotation = self.camera_pose_world(vehicle, camera)
        return CameraFrame(
            vehicle=vehicle,
            camera_name=world.camera_names_by_vehicle[vehicle][camera],
            time_s=world.time_s,
            step=world.step_count,
            image=image,
            intrinsics=self._intrinsics[vehicle][camera],
            position_world_camera_m=position,
            rotation_world_camera=rotation,
            rotation_world_body=world.rotations_world_body()[vehicle].copy(),
        )

    def render_vehicle(self, vehicle: int) -> list[CameraFrame]:
        """Every camera of vehicle `vehicle`, in camera order, all at the same physics instant."""
        return [self.render(vehicle, camera) for camera in range(self.camera_count(vehicle))]

    def render_all(self, vehicles: list[int] | None = None) -> dict[int, CameraFrame]:
        """Camera 0 of each listed vehicle (default: all), keyed by vehicle index."""
        return {i: self.render(i) for i in (range(self.world.count) if vehicles is None else vehicles)}

    def render_segmentation(self, vehicle: int, camera: int = 0) -> np.ndarray:
        """(H, W, 2) int32 per-pixel [object id, mjtObj type] of what vehicle's camera sees (-1 where nothing)."""
        if self._renderer is None:
            raise RuntimeError("CameraRig is closed")
        if self._segmentation_renderer is None:
            self._segmentation_renderer = mujoco.Renderer(self.world.model, self.height_px, self.width_px)
            self._segmentation_renderer.enable_segmentation_rendering()
        self._segmentation_renderer.update_scene(self.world.data, camera=self._camera_id(vehicle, camera))
        return self._segmentation_renderer.render()

    def camera_mount(self, vehicle: int, camera: int = 0) -> CameraMount:
        """The camera's optical centre and axes in the vehicle body frame (constant: the camera is fixed to the body)."""
        data = self.world.data
        body = self.world.body_ids[vehicle]
        rotation_world_body = data.xmat[body].reshape(3, 3)
        position, rotation = self.camera_pose_world(vehicle, camera)
        offset = rotation_world_body.T @ (position - data.xpos[body])
        return CameraMount(tuple(float(v) for v in offset), rotation_world_body.T @ rotation)

    def close(self) -> None:
        """Release every renderer (colour, segmentation, atlas); rendering afterwards raises RuntimeError."""
        for renderer in (self._renderer, self._segmentation_renderer, self._atlas):
            if renderer is not None:
                renderer.close()
        self._renderer = None
        self._segmentation_renderer = None
        self._atlas = None

    def __enter__(self) -> "CameraRig":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def projected_sphere_area_px(centre_in_camera_m: np.ndarray, radius_m: float, intrinsics: Intrinsics) -> float:
    """Area (px^2) of a sphere's image, the ellipse where its visual cone meets the image plane (Tron eq. 32).

    The cone x^T (cos^2(alpha) I - a a^T) x = 0 (a the unit centre direction, sin alpha = r / d) becomes the pixel conic
    Q = K^-T (cos^2(alpha) I - a a^T) K^-1 = [[A, b], [b^T, c]], whose ellipse has area pi (-det Q) / det(A)^(3/2).
    Infinite when the image is not an ellipse (the camera is inside the sphere or the cone reaches the image plane).
    """
    centre = np.asarray(centre_in_camera_m, dtype=float).reshape(3)
    distance_m = float(np.linalg.norm(centre))
    if distance_m <= radius_m or centre[2] <= 0.0:
        return math.inf
    axis = centre / distance_m
    cos_squared = 1.0 - (radius_m / distance_m) ** 2
    inverse_k = intrinsics.inverse_matrix
    conic = inverse_k.T @ (cos_squared * np.eye(3) - np.outer(axis, axis)) @ inverse_k
    quadratic = conic[:2, :2]
    det_quadratic = float(np.linalg.det(quadratic))
    if det_quadratic <= 0.0 or quadratic[0, 0] <= 0.0:
        return math.inf
    return math.pi * -float(np.linalg.det(conic)) / det_quadratic**1.5


def marker_visible_fractions(rig: CameraRig, vehicle: int, camera: int = 0) -> dict[int, float]:
    """For every other vehicle j: the fraction of its marker's image disc that vehicle's camera actually sees.

    Visible pixels (unoccluded and inside the image) come from a segmentation render: pixels whose geom is j's marker.
    They are divided by the whole projected disc (projected_sphere_area_px, from the marker's true centre and radius),
    clipped to [0, 1]. 0 for a marker behind the camera or whose image is not an ellipse. One extra render (~the cost
    of a colour frame).
    """
    world = rig.world
    model = world.model
    segmentation = rig.render_segmentation(vehicle, camera)
    is_geom = segmentation[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
    geom_pixels = np.bincount(segmentation[:, :, 0][is_geom], minlength=model.ngeom)
    geom_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name) for name in world.marker_geom_names]
    radii_m = model.geom_size[geom_ids, 0]
    position, rotation = rig.camera_pose_world(vehicle, camera)
    centres_in_camera_m = (marker_centres_world_m(world) - position) @ rotation
    intrinsics = rig.intrinsics(vehicle, camera)
    fractions = {}
    for j in range(world.count):
        if j == vehicle:
            continue
        area_px = projected_sphere_area_px(centres_in_camera_m[j], float(radii_m[j]), intrinsics)
        fractions[j] = min(float(geom_pixels[geom_ids[j]]) / area_px, 1.0) if math.isfinite(area_px) else 0.0
    return fractions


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
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(world.body_ids[vehicle]))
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
    """(3, 3) rotation about world +z by yaw_rad."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
