"""The world's onboard cameras in vision mode: render each vehicle's cameras and publish them on vehicle/<i>/camera."""

from __future__ import annotations

import time

import mujoco
import numpy as np

from sim.cameras import CameraRig
from sim.local_frames import LocalFrames
from sim.physics import PhysicsWorld
from sim.world_config import WorldConfig
from transport.keys import Keys
from transport.messages import CameraImage, CameraMsg, encode
from transport.session import Transport


class CameraPublisher:
    """Renders vehicle i's cameras at its exposure steps (staggered over vehicles) and publishes one CameraMsg.

    `hide(i, True)` makes vehicle i's marker invisible to every camera (a fault: the neighbour leaves every view).
    Close it to release the renderer.
    """

    def __init__(self, physics: PhysicsWorld, config: WorldConfig, transport: Transport, keys: Keys,
                 local_frames: LocalFrames | None = None) -> None:
        self.physics = physics
        self.config = config
        self.local_frames = local_frames  # frame = local: the attitude at exposure in the vehicle's odometry frame
        self.rig = CameraRig(physics, config.camera_width_px, config.camera_height_px)
        self._out = [transport.publisher(keys.vehicle_camera(i)) for i in range(config.count)]
        names = physics.camera_names_by_vehicle
        self._mounts: list[list[tuple[str, tuple, tuple, tuple]]] = []
        for i in range(config.count):
            rows = []
            for k, name in enumerate(names[i]):
                mount = self.rig.camera_mount(i, k)
                intr = self.rig.intrinsics(i, k)
                rows.append((name, (intr.fx_px, intr.fy_px, intr.cx_px, intr.cy_px),
                             tuple(float(v) for v in mount.position_body_m),
                             tuple(float(v) for v in np.asarray(mount.rotation_body_camera).reshape(9))))
            self._mounts.append(rows)
        model = physics.model
        self._marker_geoms = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in physics.marker_geom_names]
        self._marker_alpha = [float(model.geom_rgba[g, 3]) for g in self._marker_geoms]
        self.marker_offset_body_m = tuple(float(v) for v in physics.marker_offsets_body_m[0]) if config.count else (0.0,) * 3
        self.frames = 0
        self.render_s = 0.0
        # serve = ros: each vehicle's forward camera also goes out as its ROS camera (sim/ros_robots.py): called with
        # (vehicle, RGB frame, K 3x3, sim time s)
        self.ros_images = None

    def publish_due(self, step: int, time_s: float, vehicle_clocks_s: list[float] | None = None, target_k: int = -1,
                    everyone: bool = False) -> int:
        """Expose and publish every vehicle due at `step` (all of them when `everyone`); returns how many.

        Every camera due is drawn in one pass (CameraRig.render_many). vehicle_clocks_s: each vehicle's autopilot
        clock now (simulated MAVLink autopilots), stamped on its frame as an autopilot-triggered camera's capture is;
        target_k: the [target] iteration the exposures belong to."""
        due = [i for i in range(self.config.count) if everyone or self.config.exposes(i, step)]
        if not due:
            return 0
        started = time.perf_counter()
        cameras = [(i, k) for i in due for k in range(self.rig.camera_count(i))]
        frames = self.rig.render_many(cameras)
        self.render_s += time.perf_counter() - started
        self.frames += len(frames)
        by_vehicle: dict[int, list] = {i: [] for i in due}
        for (i, _), frame in zip(cameras, frames):
            by_vehicle[i].append(frame)
        for i in due:
            self._send(i, by_vehicle[i], step, time_s, vehicle_clocks_s[i] if vehicle_clocks_s is not None else -1.0,
                       target_k)
        return len(due)

    def publish(self, vehicle: int, step: int, time_s: float, vehicle_time_s: float = -1.0,
                target_k: int = -1) -> None:
        started = time.perf_counter()
        frames = self.rig.render_vehicle(vehicle)
        self.render_s += time.perf_counter() - started
        self.frames += len(frames)
        self._send(vehicle, frames, step, time_s, vehicle_time_s, target_k)

    def _send(self, vehicle: int, frames: list, step: int, time_s: float, vehicle_time_s: float,
              target_k: int) -> None:
        """One CameraMsg of vehicle's frames (every camera of one exposure)."""
        images = []
        for frame, (name, intrinsics, position, rotation) in zip(frames, self._mounts[vehicle]):
            images.append(CameraImage(name=name, width_px=frame.image.shape[1], height_px=frame.image.shape[0],
                                      intrinsics_px=intrinsics, mount_position_body_m=position,
                                      mount_rotation_body_camera=rotation,
                                      rgb=np.ascontiguousarray(frame.image).tobytes()))
        if self.ros_images is not None and frames:
            self.ros_images(vehicle, frames[0].image, self.forward_intrinsics(vehicle), time_s)
        quaternion = self.physics.vehicle_state(vehicle).quaternion_wxyz
        if self.local_frames is not None:
            quaternion = self.local_frames.quaternion_in_odometry(vehicle, quaternion)
        self._out[vehicle].put(encode(CameraMsg(
            agent=vehicle, step=step, time_s=time_s, quaternion_wxyz=tuple(float(c) for c in quaternion),
            marker_offset_body_m=self.marker_offset_body_m, images=images, vehicle_time_s=vehicle_time_s,
            target_k=target_k)))

    def forward_intrinsics(self, vehicle: int) -> np.ndarray:
        """K (3x3, px) of vehicle's forward camera (camera 0)."""
        fx, fy, cx, cy = self._mounts[vehicle][0][1]
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def hide(self, vehicle: int, hidden: bool) -> None:
        """Make vehicle's marker transparent (hidden) or restore its colour."""
        geom = self._marker_geoms[vehicle]
        self.physics.model.geom_rgba[geom, 3] = 0.0 if hidden else self._marker_alpha[vehicle]

    @property
    def render_ms_per_frame(self) -> float:
        return 1e3 * self.render_s / self.frames if self.frames else 0.0

    def close(self) -> None:
        self.rig.close()
