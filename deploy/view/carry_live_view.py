"""What a carrying run looks like in Rerun: the carried object, the three mobile bases with their arms and grasp
points, the operator's push as a force arrow, the formation's reference and tracking error on a sim-time timeline.
With deploy/view/live_view.py, the only modules that import rerun (the [view] extra)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from scipy.spatial.transform import Rotation

from control.carry_geometry import formation_pose, rotation_z
from deploy.view.live_view import (GHOST_RGBA, ROBOT_RGB, TIMELINE, TRAIL_PERIOD_S, TRAIL_POINTS, TRAIL_RGBA, VIEW_PERIOD_S,
                              open_recording)
from transport.carry_messages import CarryStateMsg, CutMsg, PushMsg

OBJECT_RGB = (230, 180, 50)     # the carried object (MuJoCo's colour for it)
HELD_RGB = (0, 220, 90)         # a grasp point while the grippers are closed
OPEN_RGB = (170, 170, 170)      # ... while they are open
PUSH_RGB = (255, 60, 30)
PUSH_M_PER_N = 0.02             # the force arrow's length: 2 cm per newton (the hand pulls with at most 40 N)
ARM_RADIUS_M = 0.02
METRIC_LINES = {"tracking_error_m": (230, 60, 40), "displacement_m": (40, 120, 230), "push_force_n": (255, 60, 30)}


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(rrb.Horizontal(rrb.Spatial3DView(origin="/world", name="carrying"),
                                        rrb.Vertical(rrb.TimeSeriesView(origin="/metrics", name="metrics"),
                                                     rrb.TextLogView(origin="/events", name="events")),
                                        column_shares=[3, 2]), collapse_panels=True)


def grasp_points_world_m(base_poses, arm_ee_in_base_m) -> np.ndarray:
    """(3, 3) base (x, y, yaw) and (3, 3) end effectors in their base frames -> (3, 3) end effectors in the world."""
    poses = np.asarray(base_poses, dtype=float)
    ee = np.asarray(arm_ee_in_base_m, dtype=float)
    return np.stack([np.r_[poses[i, :2], 0.0] + rotation_z(poses[i, 2]) @ ee[i] for i in range(len(poses))])


@dataclass
class CarryView:
    """Logs a carrying run's world states, pushes and cuts into one Rerun recording, sampled at VIEW_PERIOD_S.

    A run of several legs (the circle's fixed and rotating headings) restarts its world's clock at each leg: call
    `leg()` when one starts and its states follow the previous leg's on the timeline."""

    recording: rr.RecordingStream
    object_radius_m: float
    object_half_height_m: float
    base_radius_m: float
    base_height_m: float
    obstacle: tuple[tuple[float, float], float] | None = None  # (x, y), radius
    reference: object = None  # carrying time [s] -> (3,) formation pose x, y, theta; None when the operator steers
    _offset_s: float = 0.0
    _last_s: float = 0.0
    _next_s: float = -1.0
    _next_trail_s: float = -1.0
    _trail: deque = field(default_factory=lambda: deque(maxlen=TRAIL_POINTS))

    def start(self) -> None:
        rec = self.recording
        rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for name, colour in METRIC_LINES.items():
            rec.log(f"/metrics/{name}", rr.SeriesLines(colors=[colour], names=[name]), static=True)
        if self.obstacle is not None:
            (x, y), radius = self.obstacle
            rec.log("/world/obstacle", rr.Cylinders3D(centers=[(x, y, 0.4)], lengths=[0.8], radii=[radius],
                                                      colors=[(200, 30, 30, 140)]), static=True)

    def leg(self, name: str | None, reference) -> None:
        """A new leg begins: its clock starts where the previous leg's ended."""
        self._offset_s += self._last_s
        self._last_s, self._next_s, self._next_trail_s = 0.0, -1.0, -1.0
        self.reference = reference
        self.event(0.0, f"leg {name or 'carry'} starts")

    def _at(self, time_s: float) -> None:
        self.recording.set_time(TIMELINE, duration=max(0.0, self._offset_s + float(time_s)))

    def state(self, msg: CarryStateMsg) -> None:
        self._last_s = max(self._last_s, msg.time_s)
        if msg.time_s < self._next_s:
            return
        self._next_s = msg.time_s + VIEW_PERIOD_S
        self._at(msg.time_s)
        rec = self.recording
        poses = np.asarray(msg.base_poses, dtype=float)
        obj = np.asarray(msg.object_position_m, dtype=float)
        quaternion = Rotation.from_euler("xyz", msg.object_rpy_rad).as_quat()  # x, y, z, w
        rec.log("/world/object", rr.Cylinders3D(centers=[obj], lengths=[2 * self.object_half_height_m],
                                                radii=[self.object_radius_m], quaternions=[quaternion],
                                                colors=[OBJECT_RGB], fill_mode="solid"))
        base_z = 0.05 + 0.5 * self.base_height_m
        centres = np.column_stack([poses[:, :2], np.full(len(poses), base_z)])
        rec.log("/world/bases", rr.Cylinders3D(centers=centres, lengths=[self.base_height_m] * len(poses),
                                               radii=[self.base_radius_m] * len(poses), colors=[ROBOT_RGB],
                                               labels=[str(i) for i in range(len(poses))], fill_mode="solid"))
        heading = self.base_radius_m * np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2]),
                                                        np.zeros(len(poses))])
        tops = centres + [0.0, 0.0, 0.5 * self.base_height_m + 0.01]
        rec.log("/world/headings", rr.Arrows3D(origins=tops, vectors=heading, colors=[(255, 255, 255)]))
        grasp = grasp_points_world_m(poses, msg.arm_ee_in_base_m)
        elbows = np.column_stack([poses[:, :2], grasp[:, 2]])
        rec.log("/world/arms", rr.LineStrips3D(np.stack([tops, elbows, grasp], axis=1), colors=[(90, 90, 90)],
                                               radii=ARM_RADIUS_M))
        rec.log("/world/grasp_points", rr.Points3D(grasp, radii=0.03,
                                                   colors=[HELD_RGB if msg.grippers_closed else OPEN_RGB]))
        force = np.asarray(msg.operator_force_n, dtype=float)
        if msg.operator_contact and np.any(force):
            # the arrow ends where the hand is, on the object's side, drawn just above it so the arms hide none of it
            rim = obj - self.object_radius_m * force / np.linalg.norm(force) + [0.0, 0.0, self.object_half_height_m]
            rec.log("/world/push", rr.Arrows3D(origins=[rim - PUSH_M_PER_N * force], vectors=[PUSH_M_PER_N * force],
                                               colors=[PUSH_RGB], radii=0.02,
                                               labels=[f"{np.linalg.norm(force):.0f} N"]))
        else:
            rec.log("/world/push", rr.Clear(recursive=False))
        rec.log("/metrics/push_force_n", rr.Scalars(float(np.linalg.norm(force))))
        self._trail_and_errors(msg, poses, obj)

    def _trail_and_errors(self, msg: CarryStateMsg, poses: np.ndarray, obj: np.ndarray) -> None:
        rec = self.recording
        if msg.time_s >= self._next_trail_s:
            self._next_trail_s = msg.time_s + TRAIL_PERIOD_S
            self._trail.append(obj.copy())
            if len(self._trail) > 1:
                rec.log("/world/object_trail", rr.LineStrips3D([np.array(self._trail)], colors=TRAIL_RGBA,
                                                               radii=0.01))
        centre, _ = formation_pose(poses[:, :2])
        rec.log("/metrics/displacement_m", rr.Scalars(float(np.linalg.norm(obj[:2] - centre))))
        if self.reference is not None and msg.carry_time_s is not None:
            target = np.asarray(self.reference(msg.carry_time_s), dtype=float)
            rec.log("/world/reference", rr.Points3D([(target[0], target[1], obj[2])], colors=[GHOST_RGBA],
                                                    radii=0.05))
            rec.log("/metrics/tracking_error_m", rr.Scalars(float(np.linalg.norm(centre - target[:2]))))

    def push(self, msg: PushMsg) -> None:
        self.event(self._last_s, f"operator: push ({msg.dx_m:+.3f}, {msg.dy_m:+.3f}) m for {msg.hold_s:g} s", "INFO")

    def cut(self, msg: CutMsg) -> None:
        self.event(self._last_s, f"fault: motion capture of base {msg.base} cut for {msg.duration_s:g} s", "WARN")

    def event(self, time_s: float, text: str, level: str = "INFO") -> None:
        self._at(time_s)
        self.recording.log("/events", rr.TextLog(text, level=level))


def open_carry_recording(name: str, sinks: list) -> rr.RecordingStream:
    """A recording laid out for a carrying run, streamed into `sinks` (a gRPC url and/or an .rrd path)."""
    return open_recording(name, sinks, vision=False, layout=blueprint())


__all__ = ["CarryView", "grasp_points_world_m", "open_carry_recording"]
