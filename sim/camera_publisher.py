"""The world's onboard cameras in vision mode: render each vehicle's cameras and publish them on vehicle/<i>/camera."""

from __future__ import annotations

import threading
import time

import mujoco
import numpy as np

from sim.camera_render_thread import DEPTH as RENDER_DEPTH
from sim.camera_render_thread import CameraRenderThread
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
    publish_due renders a step's exposures before it returns (lockstep: before the step's clock tick). After
    render_on_thread() (the world's realtime loop) they are drawn on a CameraRenderThread from a copy of the state at
    the exposure step while the world steps on, one step drawn while the next waits (RENDER_DEPTH);
    exposures due while both are still in flight are counted in `exposures_dropped`, not rendered. Close it to
    release the renderers.
    """

    def __init__(self, physics: PhysicsWorld, config: WorldConfig, transport: Transport, keys: Keys,
                 local_frames: LocalFrames | None = None) -> None:
        self.physics = physics
        self.config = config
        self.local_frames = local_frames  # frame = local: the attitude at exposure in the vehicle's odometry frame
        self.rig = CameraRig(physics, config.camera_width_px, config.camera_height_px, sky=config.camera_sky)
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
        self.exposures_dropped = 0  # realtime: vehicle exposures due while the render thread was full (not rendered)
        self._render_thread: CameraRenderThread | None = None  # render_on_thread() makes it
        self._counts = threading.Lock()  # frames and render_s, added to by the render thread
        # serve = ros: each vehicle's forward camera also goes out as its ROS camera (sim/ros_robots.py): called with
        # (vehicle, RGB frame, K 3x3, sim time s)
        self.ros_images = None

    def publish_due(self, step: int, time_s: float, vehicle_clocks_s: list[float] | None = None, target_k: int = -1,
                    everyone: bool = False, wait_s: float = 0.0) -> int:
        """Expose and publish every vehicle due at `step` (all of them when `everyone`); returns how many.

        Every camera due is drawn in one pass (CameraRig.render_many). vehicle_clocks_s: each vehicle's autopilot
        clock now (simulated MAVLink autopilots), stamped on its frame as an autopilot-triggered camera's capture is;
        target_k: the [target] iteration the exposures belong to. Threaded: the state is copied and drawn on the render
        thread; while it has no room (earlier steps still in flight), wait up to wait_s (the world's slack before its
        next step) for it, then count the exposures as dropped."""
        due = [i for i in range(self.config.count) if everyone or self.config.exposes(i, step)]
        if not due:
            return 0
        if self._render_thread is not None and self.ros_images is None:  # ROS images stay on the main thread
            return self._submit(due, step, time_s, vehicle_clocks_s, target_k, wait_s)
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

    def _submit(self, due: list[int], step: int, time_s: float, vehicle_clocks_s: list[float] | None,
                target_k: int, wait_s: float) -> int:
        """Hand the due exposures to the render thread (the state copied now); 0, counted as dropped, while it is
        still full after wait_s."""
        if wait_s > 0.0 and self._render_thread.full:
            self._render_thread.wait_room(wait_s)
        cameras = [(i, k) for i in due for k in range(self.rig.camera_count(i))]
        stamps = [(i, step, time_s, vehicle_clocks_s[i] if vehicle_clocks_s is not None else -1.0, target_k,
                   self._attitude(i)) for i in due]
        ids = [int(self.rig.camera_ids_by_vehicle[i][k]) for i, k in cameras]
        if not self._render_thread.submit(self.physics.data, ids, (cameras, stamps)):
            self.exposures_dropped += len(due)
            return 0
        return len(due)

    def render_on_thread(self, depth: int = RENDER_DEPTH) -> None:
        """From now on draw the exposures on a render thread (made now, before the run: its GL context takes ~0.5 s)
        with `depth` steps in flight at most."""
        if self._render_thread is None:
            self._render_thread = CameraRenderThread(self.physics, self.rig.width_px, self.rig.height_px,
                                                     self._deliver, depth, sky=self.rig.sky)

    def _deliver(self, payload: tuple, images: list[np.ndarray], render_s: float) -> None:
        """On the render thread: one CameraMsg per exposed vehicle, stamped with its exposure step's values."""
        cameras, stamps = payload
        with self._counts:
            self.render_s += render_s
            self.frames += len(images)
        by_vehicle: dict[int, list] = {i: [] for i, *_ in stamps}
        for (i, _), image in zip(cameras, images):
            by_vehicle[i].append(image)
        for i, step, time_s, vehicle_time_s, target_k, quaternion in stamps:
            self._put(i, by_vehicle[i], step, time_s, vehicle_time_s, target_k, quaternion)

    def wait_rendered(self) -> None:
        """Realtime: wait until the exposures in flight are published (no-op when none are)."""
        if self._render_thread is not None and not self._render_thread.wait_idle():
            raise RuntimeError("the camera render thread did not finish its step")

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
        if self.ros_images is not None and frames:
            self.ros_images(vehicle, frames[0].image, self.forward_intrinsics(vehicle), time_s)
        self._put(vehicle, [frame.image for frame in frames], step, time_s, vehicle_time_s, target_k,
                  self._attitude(vehicle))

    def _attitude(self, vehicle: int) -> tuple[float, ...]:
        """Vehicle's attitude now (wxyz), in its odometry frame under frame = local: what its IMU reports."""
        quaternion = self.physics.vehicle_state(vehicle).quaternion_wxyz
        if self.local_frames is not None:
            quaternion = self.local_frames.quaternion_in_odometry(vehicle, quaternion)
        return tuple(float(c) for c in quaternion)

    def _put(self, vehicle: int, frames: list[np.ndarray], step: int, time_s: float, vehicle_time_s: float,
             target_k: int, quaternion: tuple[float, ...]) -> None:
        images = []
        for image, (name, intrinsics, position, rotation) in zip(frames, self._mounts[vehicle]):
            images.append(CameraImage(name=name, width_px=image.shape[1], height_px=image.shape[0],
                                      intrinsics_px=intrinsics, mount_position_body_m=position,
                                      mount_rotation_body_camera=rotation,
                                      rgb=np.ascontiguousarray(image).tobytes()))
        self._out[vehicle].put(encode(CameraMsg(
            agent=vehicle, step=step, time_s=time_s, quaternion_wxyz=quaternion,
            marker_offset_body_m=self.marker_offset_body_m, images=images, vehicle_time_s=vehicle_time_s,
            target_k=target_k)))

    def forward_intrinsics(self, vehicle: int) -> np.ndarray:
        """K (3x3, px) of vehicle's forward camera (camera 0)."""
        fx, fy, cx, cy = self._mounts[vehicle][0][1]
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def hide(self, vehicle: int, hidden: bool) -> None:
        """Make vehicle's marker transparent (hidden) or restore its colour."""
        self.wait_rendered()  # the render thread reads the model's colours: never change them under it
        geom = self._marker_geoms[vehicle]
        self.physics.model.geom_rgba[geom, 3] = 0.0 if hidden else self._marker_alpha[vehicle]

    @property
    def render_ms_per_frame(self) -> float:
        """Wall ms per frame drawn (on the render thread in realtime: GIL waits beside physics included)."""
        with self._counts:
            return 1e3 * self.render_s / self.frames if self.frames else 0.0

    def close(self) -> None:
        """Finish and close the render thread (its renderers released in it), then the main thread's renderers."""
        if self._render_thread is not None:
            render_thread, self._render_thread = self._render_thread, None
            render_thread.close()
        self.rig.close()
