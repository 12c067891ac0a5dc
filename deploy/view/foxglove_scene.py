"""Foxglove's well-known 3-D messages from a run, decimated: a transform per robot, a scene (robots, graph edges coloured
by bearing error, the desired formation as a ghost, the target), trails, and camera frames as JPEG; plain dicts to
write as JSON against the published JSON schemas vendored in foxglove_schemas/ (@foxglove/schemas, MIT)."""

from __future__ import annotations

import functools
import json
import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from control.formation_metrics import alignment_scale, bearing_errors_deg, bearing_errors_up_to_yaw_deg, gauge_yaw_rad
from sim.world_config import marker_colour
from transport.messages import CameraMsg, Message, TruthMsg, VehicleBatchMsg, VehicleStateMsg

SCHEMA_DIR = Path(__file__).with_name("foxglove_schemas")
WORLD_FRAME = "world"  # ENU, the world's frame
SCENE_PERIOD_S = 0.1  # transforms and scene at 10 Hz of the run's clock, whatever the truth rate
TRAIL_PERIOD_S = 0.5  # one trail point every 0.5 s ...
TRAIL_POINTS = 20  # ... for the last 10 s
STATES_AFTER_S = 0.5  # vehicle states stand in for truth when none came in this long (sim time) after the first state
RED_AT_DEG = 10.0  # an edge's colour runs green (0 deg of bearing error) to red (this and more)
ROUND = 4  # decimals of every coordinate written (0.1 mm), not the 17 digits of a full float
Rgba = tuple[float, float, float, float]


@functools.cache
def foxglove_schema(name: str) -> bytes:
    """The published JSON schema of foxglove.<name> (vendored, unedited), as compact JSON bytes."""
    return json.dumps(json.loads((SCHEMA_DIR / f"{name}.json").read_text()), separators=(",", ":")).encode()


def robot_frame(i: int) -> str:
    return f"robot_{i}"


def _time(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


# Performance optimization: coordinates are rounded in bulk with numpy (np.round(...).tolist()) where they enter, and
# colour dicts built once; the helpers below only shape Python floats (100 robots: 41 -> 9 ms per update).
def _vec(v) -> dict[str, float]:
    x, y, z = v
    return {"x": x, "y": y, "z": z}


def _quat(q_xyzw) -> dict[str, float]:
    x, y, z, w = q_xyzw
    return {"x": x, "y": y, "z": z, "w": w}


def _rounded(values, decimals: int = ROUND) -> list:
    return np.round(np.asarray(values, dtype=float), decimals).tolist()


_IDENTITY = (0.0, 0.0, 0.0, 1.0)


def _pose(position, q_xyzw=_IDENTITY) -> dict[str, Any]:
    return {"position": _vec(position), "orientation": _quat(q_xyzw)}


def _colour(rgba) -> dict[str, float]:
    r, g, b, a = _rounded(rgba, 3)
    return {"r": r, "g": g, "b": b, "a": a}


def error_colours(errors_deg: np.ndarray) -> np.ndarray:
    """(E,) -> (E, 4) RGBA: green at 0 deg of bearing error to red at RED_AT_DEG and beyond."""
    t = np.clip(np.asarray(errors_deg, dtype=float) / RED_AT_DEG, 0.0, 1.0)
    return np.stack([t, 1.0 - t, np.full_like(t, 0.1), np.ones_like(t)], axis=-1)


def _entity(ns: int, entity_id: str, **primitives) -> dict[str, Any]:
    """A SceneEntity in the world frame that stays until replaced (same id) on the next update."""
    entity = {"timestamp": _time(ns), "frame_id": WORLD_FRAME, "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
              "frame_locked": False, "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
              "lines": [], "triangles": [], "texts": [], "models": []}
    entity.update(primitives)
    return entity


def _sphere(position, diameter_m: float, colour: dict) -> dict[str, Any]:
    return {"pose": _pose(position), "size": {"x": diameter_m, "y": diameter_m, "z": diameter_m}, "color": colour}


_WHITE = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}


def _line_list(points, colours: list[dict], thickness_px: float) -> dict[str, Any]:
    return {"type": 2, "pose": _pose((0.0, 0.0, 0.0)), "thickness": thickness_px, "scale_invariant": True,  # LINE_LIST
            "points": [_vec(p) for p in points], "color": _WHITE, "colors": colours, "indices": []}


@dataclass(frozen=True)
class SceneSpec:
    """What the scene shows beyond poses, from the run's plan: graph, desired formation, colours, sizes."""

    prefix: str                                   # zf/<swarm>: the new channels' topics start with it
    edges: tuple[tuple[int, int], ...]            # undirected, i < j
    desired_m: np.ndarray                         # (N, 3)
    colours: tuple[Rgba, ...]                     # robot i's marker colour
    robot_diameter_m: float
    up_to_yaw: bool                               # estimation.frame = "local": bearings compared up to one yaw

    @classmethod
    def of_plan(cls, plan) -> SceneSpec:
        n = plan.scenario.agents.count
        return cls(prefix=f"zf/{plan.swarm}", edges=tuple(sorted({(min(e), max(e)) for e in plan.edges})),
                   desired_m=np.asarray(plan.desired_m, dtype=float), colours=tuple(marker_colour(i, n) for i in range(n)),
                   robot_diameter_m=max(2.0 * plan.world.marker_radius_m, 0.15),
                   up_to_yaw=plan.scenario.estimation.frame == "local")


class FoxgloveScene:
    """Feed it every decoded message of a run with its publish time; it answers with the (topic, schema name, payload)
    to write: transforms, scene and trails at SCENE_PERIOD_S of the run's clock from world/truth (from vehicle
    states when no truth came within STATES_AFTER_S of the first state), and a CompressedImage (+ its calibration and
    camera transform) per image."""

    def __init__(self, spec: SceneSpec) -> None:
        self.spec = spec
        self._positions: dict[int, list[float]] = {}  # rounded to ROUND decimals
        self._quats_xyzw: dict[int, list[float]] = {}
        self._target: list[float] = []
        self._truth_seen = False
        self._first_state_s: float | None = None
        self._next_scene_s = -math.inf
        self._next_trail_s = -math.inf
        self._trails: dict[int, deque] = {}
        self._colours = [_colour(c) for c in spec.colours]
        self._ghost_colours = [_colour((*c[:3], 0.25)) for c in spec.colours]

    def _colour_of(self, i: int, ghost: bool = False) -> dict:
        colours = self._ghost_colours if ghost else self._colours
        return colours[i] if i < len(colours) else _colour((0.7, 0.7, 0.7, 0.25 if ghost else 1.0))

    def observe(self, message: Message, publish_ns: int) -> list[tuple[str, str, dict]]:
        if isinstance(message, CameraMsg):
            return self._camera(message, publish_ns)
        if isinstance(message, TruthMsg):
            if not self._truth_seen:  # from now on truth alone, and a new 10 Hz series from this instant
                self._truth_seen = True
                self._positions.clear()
                self._quats_xyzw.clear()
                self._trails.clear()
                self._next_scene_s = self._next_trail_s = -math.inf
            self._set_poses(range(len(message.positions_m)), message.positions_m, message.quaternions_wxyz)
            self._target = list(message.target_m)
        elif isinstance(message, (VehicleStateMsg, VehicleBatchMsg)) and not self._truth_seen:
            states = message.states if isinstance(message, VehicleBatchMsg) else [message]
            self._set_poses([s.agent for s in states], [s.position_m for s in states],
                            [s.quaternion_wxyz for s in states])
            if self._first_state_s is None:
                self._first_state_s = message.time_s
            if message.time_s < self._first_state_s + STATES_AFTER_S:  # the world's truth may be on its way
                return []
        else:
            return []
        return self._due(message.time_s, publish_ns)

    def _set_poses(self, ids, positions_m, quaternions_wxyz) -> None:
        if not len(positions_m):
            return
        positions = _rounded(positions_m)
        quats = _rounded(np.asarray(quaternions_wxyz, dtype=float)[:, [1, 2, 3, 0]], 6)  # wxyz -> xyzw
        for i, p, q in zip(ids, positions, quats):
            self._positions[i] = p
            self._quats_xyzw[i] = q

    def _due(self, time_s: float, ns: int) -> list[tuple[str, str, dict]]:
        out: list[tuple[str, str, dict]] = []
        if time_s >= self._next_scene_s - 1e-9:
            self._next_scene_s = (math.floor(time_s / SCENE_PERIOD_S + 1e-6) + 1) * SCENE_PERIOD_S
            p = self.spec.prefix
            out += [(f"{p}/foxglove/transforms", "FrameTransforms", self.transforms(ns)),
                    (f"{p}/foxglove/scene", "SceneUpdate", self.scene(ns))]
        if time_s >= self._next_trail_s - 1e-9:
            self._next_trail_s = (math.floor(time_s / TRAIL_PERIOD_S + 1e-6) + 1) * TRAIL_PERIOD_S
            for i, position in sorted(self._positions.items()):
                trail = self._trails.setdefault(i, deque(maxlen=TRAIL_POINTS))
                trail.append(_pose(position))
                out.append((f"{self.spec.prefix}/foxglove/trail/{i}", "PosesInFrame",
                            {"timestamp": _time(ns), "frame_id": WORLD_FRAME, "poses": list(trail)}))
        return out

    def transforms(self, ns: int) -> dict[str, Any]:
        """foxglove.FrameTransforms: world -> robot_<i> for every robot with a pose."""
        stamp = _time(ns)
        return {"transforms": [
            {"timestamp": stamp, "parent_frame_id": WORLD_FRAME, "child_frame_id": robot_frame(i),
             "translation": _vec(self._positions[i]), "rotation": _quat(self._quats_xyzw[i])}
            for i in sorted(self._positions)]}

    def scene(self, ns: int) -> dict[str, Any]:
        """foxglove.SceneUpdate: robot_<i> (sphere in its marker colour, heading arrow, label), edges, formation,
        target; every entity replaces the previous update's of the same id."""
        spec = self.spec
        d = spec.robot_diameter_m
        entities = []
        for i in sorted(self._positions):
            p, q = self._positions[i], self._quats_xyzw[i]
            arrow = {"pose": _pose(p, q), "shaft_length": 1.5 * d, "shaft_diameter": 0.15 * d, "head_length": 0.5 * d,
                     "head_diameter": 0.35 * d, "color": self._colour_of(i)}  # along the body's +x
            label = {"pose": _pose((p[0], p[1], p[2] + d)), "billboard": True, "font_size": 14.0,
                     "scale_invariant": True, "color": _WHITE, "text": str(i)}
            entities.append(_entity(ns, robot_frame(i), spheres=[_sphere(p, d, self._colour_of(i))], arrows=[arrow],
                                    texts=[label]))
        edges = [(i, j) for i, j in spec.edges if i in self._positions and j in self._positions]
        if edges:
            entities.append(self._edges(ns, edges))
        n = len(spec.desired_m)
        if n and all(i in self._positions for i in range(n)):
            ghost = _rounded(self._ghost())
            grey = _colour((0.8, 0.8, 0.8, 0.3))
            lines = ([_line_list([ghost[i] for e in spec.edges for i in e], [grey] * (2 * len(spec.edges)), 1.0)]
                     if spec.edges else [])
            entities.append(_entity(ns, "formation", lines=lines,
                                    spheres=[_sphere(g, d, self._colour_of(i, ghost=True)) for i, g in enumerate(ghost)]))
        if len(self._target) >= 2:
            target = _rounded([*self._target[:3], 0.0][:3])
            entities.append(_entity(ns, "target", spheres=[_sphere(target, 1.5 * d, _colour((1.0, 0.85, 0.1, 0.8)))]))
        return {"deletions": [], "entities": entities}

    def _edges(self, ns: int, edges: list[tuple[int, int]]) -> dict[str, Any]:
        """One LINE_LIST, an edge's two points coloured by its bearing error (metadata: the errors in degrees)."""
        points = [self._positions[i] for e in edges for i in e]
        n = len(self.spec.desired_m)
        if all(i < n for e in edges for i in e):
            positions = np.array([self._positions.get(i, self.spec.desired_m[i]) for i in range(n)], dtype=float)
            metric = bearing_errors_up_to_yaw_deg if self.spec.up_to_yaw else bearing_errors_deg
            errors = np.asarray(metric(positions, self.spec.desired_m, edges), dtype=float)
            colours = [_colour(c) for c in error_colours(errors)]
            values = [f"{err:.3f} deg" for err in errors.tolist()]
        else:  # a robot the plan has no desired position for: no error to show
            colours, values = [_colour((0.6, 0.6, 0.6, 1.0))] * len(edges), [""] * len(edges)
        metadata = [{"key": f"{i}-{j}", "value": value} for (i, j), value in zip(edges, values)]
        return _entity(ns, "edges", lines=[_line_list(points, [c for c in colours for _ in (0, 1)], 3.0)],
                       metadata=metadata)

    def _ghost(self) -> np.ndarray:
        """The desired formation moved onto the robots: translation and scale (and the free yaw when up_to_yaw)."""
        spec = self.spec
        actual = np.array([self._positions[i] for i in range(len(spec.desired_m))], dtype=float)
        desired = spec.desired_m
        if spec.up_to_yaw and spec.edges:
            yaw = gauge_yaw_rad(actual, desired, list(spec.edges))
            c, s = math.cos(yaw), math.sin(yaw)
            desired = desired @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
        scale = alignment_scale(actual, desired)
        return actual.mean(axis=0) + scale * (desired - desired.mean(axis=0))

    def _camera(self, message: CameraMsg, ns: int) -> list[tuple[str, str, dict]]:
        """Per image: a JPEG (CompressedImage), its pinhole calibration and the body -> camera transform."""
        import cv2  # only runs that record cameras pay for these imports (tests/test_import_cost.py)
        from scipy.spatial.transform import Rotation
        out = []
        for image in message.images:
            frame = f"{robot_frame(message.agent)}/{image.name}"  # OpenCV axes: x right, y down, z forward
            topic = f"{self.spec.prefix}/foxglove/camera/{message.agent}/{image.name}"
            rgb = np.frombuffer(image.rgb, dtype=np.uint8).reshape(image.height_px, image.width_px, 3)
            ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])
            if not ok:
                continue
            fx, fy, cx, cy = image.intrinsics_px
            mount = Rotation.from_matrix(np.asarray(image.mount_rotation_body_camera, dtype=float).reshape(3, 3))
            out += [(topic, "CompressedImage", {"timestamp": _time(ns), "frame_id": frame, "data": jpeg.tobytes(),
                                                "format": "jpeg"}),
                    (topic + "/calibration", "CameraCalibration", {
                        "timestamp": _time(ns), "frame_id": frame, "width": image.width_px, "height": image.height_px,
                        "distortion_model": "plumb_bob", "D": [0.0] * 5, "K": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
                        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                        "P": [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]}),
                    (f"{self.spec.prefix}/foxglove/camera_transforms", "FrameTransforms", {"transforms": [
                        {"timestamp": _time(ns), "parent_frame_id": robot_frame(message.agent), "child_frame_id": frame,
                         "translation": _vec(_rounded(image.mount_position_body_m)),
                         "rotation": _quat(_rounded(mount.as_quat(), 6))}]})]
        return out
