"""What a run looks like in Rerun: robots, trails, edges coloured by bearing error, the aligned desired formation, events,
metrics and camera frames with detections on a sim-time timeline. With deploy/view/carry_live_view.py, the only modules
that import rerun (the [view] extra)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from control.formation_metrics import bearing_errors_deg, gauge_yaw_rad, alignment_scale, min_pairwise_distance_m
from transport.messages import CameraMsg, DetectionsMsg, OpsMsg, StatusMsg, TruthMsg, WorldStatusMsg

TIMELINE = "sim_time"
ROBOT_RGB = (255, 0, 255)       # magenta, flat-shaded: a browser test counts these pixels
HOLDING_RGB = (255, 160, 0)     # a robot that holds (its watchdog or a failsafe)
DEAD_RGB = (110, 110, 110)
GHOST_RGBA = (80, 170, 255, 110)
DETECTION_RGB = (255, 60, 0)    # the outline of a marker the robot's perception used, on its camera frame
ELLIPSE_POINTS = 33             # an outline's vertices (the first repeated last)
TRAIL_RGBA = (255, 120, 255, 110)
EDGE_ERROR_FULL_DEG = 30.0      # an edge this far off its desired bearing is drawn fully red
TRAIL_PERIOD_S = 0.5            # a trail point every 0.5 s of sim time (a trail is re-sent whole each time)
TRAIL_POINTS = 20               # 10 s of trail
VIEW_PERIOD_S = 0.1             # the view's sampling of the run, in sim time: 50 Hz fell behind, 10 Hz kept up
CAMERA_PERIOD_S = 1.0           # per robot
METRIC_PAIRWISE_MAX_AGENTS = 200  # the closest pair is computed here (O(N^2)) only for teams this small
# each metric's line: a colour of its own, none near ROBOT_RGB (the browser test counts that colour)
METRIC_LINES = {"bearing_error_max_deg": (230, 60, 40), "bearing_error_mean_deg": (240, 170, 40),
                "closest_pair_m": (40, 120, 230), "realtime_factor": (120, 120, 120),
                "estimation_error_max_m": (30, 160, 90), "estimation_error_mean_m": (120, 200, 140)}


def edge_colours(errors_deg: np.ndarray) -> np.ndarray:
    """(E,) bearing errors -> (E, 3) uint8: green at 0, red at EDGE_ERROR_FULL_DEG and beyond."""
    t = np.clip(np.asarray(errors_deg, dtype=float) / EDGE_ERROR_FULL_DEG, 0.0, 1.0)
    return np.stack([255 * t, 220 * (1 - t), 40 * (1 - t)], axis=-1).astype(np.uint8)


def aligned_formation(positions_m: np.ndarray, desired_m: np.ndarray, edges, heading_free: bool) -> np.ndarray:
    """The desired formation moved onto the robots: same centroid, best scale (and best yaw when the team shares no
    heading), so the ghost shows the shape error only."""
    desired = np.asarray(desired_m, dtype=float)
    centred = desired - desired.mean(axis=0)
    if heading_free and edges:
        yaw = gauge_yaw_rad(positions_m, desired, edges)
        c, s = np.cos(yaw), np.sin(yaw)
        centred = centred @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
    return positions_m.mean(axis=0) + alignment_scale(positions_m, centred) * centred


def ellipse_outline_px(centre_px, axes_px, angle_deg: float) -> np.ndarray:
    """(ELLIPSE_POINTS, 2) pixels of an ellipse of full axis lengths `axes_px`, the first turned `angle_deg` from
    image x (OpenCV's fitEllipse convention, y down)."""
    t = np.linspace(0.0, 2.0 * np.pi, ELLIPSE_POINTS)
    a, b = 0.5 * float(axes_px[0]), 0.5 * float(axes_px[1])
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    x, y = a * np.cos(t), b * np.sin(t)
    return np.column_stack([centre_px[0] + c * x - s * y, centre_px[1] + s * x + c * y])


def blueprint(vision: bool) -> rrb.Blueprint:
    side = [rrb.TimeSeriesView(origin="/metrics", name="metrics"), rrb.TextLogView(origin="/events", name="events")]
    if vision:  # the camera panel the largest of the side: its detections' labels need the room
        side.insert(0, rrb.Spatial2DView(origin="/cameras/0", name="camera of robot 0 with its detections"))
    shares = [2, 1, 1] if vision else [1, 1]
    return rrb.Blueprint(rrb.Horizontal(rrb.Spatial3DView(origin="/world", name="swarm"),
                                        rrb.Vertical(*side, row_shares=shares), column_shares=[3, 2]),
                         collapse_panels=True)


@dataclass
class SwarmView:
    """Logs a run's messages into one Rerun recording (sinks set by the caller), sampled at VIEW_PERIOD_S."""

    recording: rr.RecordingStream
    desired_m: np.ndarray | None
    edges: list[tuple[int, int]]
    heading_free: bool = False
    dead: set[int] = field(default_factory=set)
    _trails: dict[int, deque] = field(default_factory=dict)
    _next_truth_s: float = -1.0
    _next_camera_s: dict[int, float] = field(default_factory=dict)
    _drawn_frame: dict[int, tuple[int, float, tuple[str, ...]]] = field(default_factory=dict)  # agent: step, s, cameras
    _states: dict[int, str] = field(default_factory=dict)
    _estimates: dict[int, np.ndarray] = field(default_factory=dict)
    _next_world_s: float = -1.0
    _next_trail_s: float = -1.0
    stopped: bool = False  # ops/stop seen: what the agents do from here on is their shutdown, not the run

    def start(self) -> None:
        """What does not change over the run: the world's axes (z up), the metrics' line colours and names."""
        self.recording.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for name, colour in METRIC_LINES.items():
            self.recording.log(f"/metrics/{name}", rr.SeriesLines(colors=[colour], names=[name]), static=True)

    def _at(self, time_s: float) -> None:
        self.recording.set_time(TIMELINE, duration=max(0.0, float(time_s)))

    def truth(self, msg: TruthMsg) -> None:
        if msg.time_s < self._next_truth_s:
            return
        self._next_truth_s = msg.time_s + VIEW_PERIOD_S
        self._at(msg.time_s)
        rec = self.recording
        p = np.asarray(msg.positions_m, dtype=float).reshape(-1, 3)
        n = len(p)
        colours = np.tile(np.array(ROBOT_RGB, dtype=np.uint8), (n, 1))
        holding = np.asarray(msg.holding[:n], dtype=bool) if len(msg.holding) >= n else np.zeros(n, bool)
        colours[holding] = HOLDING_RGB
        colours[[i for i in self.dead if i < n]] = DEAD_RGB
        radius = 0.08 * max(1.0, float(np.ptp(p, axis=0).max()) / 4.0) if n > 1 else 0.1
        rec.log("/world/robots", rr.Points3D(p, colors=colours, radii=radius, labels=[str(i) for i in range(n)],
                                             show_labels=n <= 20, point_shading="flat"))
        velocities = np.asarray(msg.velocities_world_mps, dtype=float).reshape(-1, 3)
        if len(velocities) == n:
            rec.log("/world/velocity", rr.Arrows3D(origins=p, vectors=velocities, colors=(200, 200, 200)))
        if msg.time_s >= self._next_trail_s:
            self._next_trail_s = msg.time_s + TRAIL_PERIOD_S
            for i in range(n):
                self._trails.setdefault(i, deque(maxlen=TRAIL_POINTS)).append(p[i].copy())
            # Performance optimization: one (N, k, 3) array takes rerun's numpy path; a list of N arrays cost
            # 20 ms per call at 100 robots
            rec.log("/world/trails", rr.LineStrips3D(np.array([list(t) for t in self._trails.values()]),
                                                     colors=TRAIL_RGBA, radii=0.25 * radius))
        edges = [(i, j) for i, j in self.edges if i < n and j < n and i not in self.dead and j not in self.dead]
        segments = p[np.asarray(edges, dtype=int).reshape(-1, 2)]  # (E, 2, 3): rerun's numpy path, as for trails
        if self.desired_m is not None and len(self.desired_m) == n and edges:
            errors = bearing_errors_deg(p, self._desired_for(p, edges), edges)
            rec.log("/world/edges", rr.LineStrips3D(segments, colors=edge_colours(errors), radii=0.3 * radius))
            ghost = aligned_formation(p, self.desired_m, edges, self.heading_free)
            rec.log("/world/ghost", rr.Points3D(ghost, colors=GHOST_RGBA, radii=0.8 * radius))
            rec.log("/metrics/bearing_error_max_deg", rr.Scalars(float(errors.max())))
            rec.log("/metrics/bearing_error_mean_deg", rr.Scalars(float(errors.mean())))
        elif edges:
            rec.log("/world/edges", rr.LineStrips3D(segments, colors=(0, 220, 40), radii=0.3 * radius))
        if msg.closest_pair_m >= 0:
            rec.log("/metrics/closest_pair_m", rr.Scalars(float(msg.closest_pair_m)))
        elif 2 <= n <= METRIC_PAIRWISE_MAX_AGENTS:
            rec.log("/metrics/closest_pair_m", rr.Scalars(min_pairwise_distance_m(p)))
        if len(msg.target_m) >= 2:
            target = np.zeros(3)
            target[:len(msg.target_m)] = msg.target_m
            rec.log("/world/target", rr.Points3D([target], colors=(255, 255, 0), radii=1.5 * radius))
        self._estimation_errors(p)

    def _desired_for(self, p: np.ndarray, edges) -> np.ndarray:
        """The desired formation the edges' errors are taken against: turned by the best yaw when heading is free."""
        if not self.heading_free:
            return self.desired_m
        return aligned_formation(p, self.desired_m, edges, True)

    def _estimation_errors(self, truth_m: np.ndarray) -> None:
        ids = [i for i in sorted(self._estimates) if i < len(truth_m) and i not in self.dead]
        if len(ids) < 3:
            return
        from control.bearing_localization import similarity_align
        estimates = np.array([self._estimates[i] for i in ids])
        aligned = similarity_align(estimates, truth_m[ids], allow_scale=True)
        errors = np.linalg.norm(aligned - truth_m[ids], axis=1)
        self.recording.log("/metrics/estimation_error_max_m", rr.Scalars(float(errors.max())))
        self.recording.log("/metrics/estimation_error_mean_m", rr.Scalars(float(errors.mean())))

    def status(self, msg: StatusMsg) -> None:
        if len(msg.estimated_position_m) == 3:
            self._estimates[msg.agent] = np.asarray(msg.estimated_position_m, dtype=float)
        previous = self._states.get(msg.agent)
        self._states[msg.agent] = msg.state
        if previous is not None and previous != msg.state and not msg.final and not self.stopped:
            level = "WARN" if msg.state != "running" else "INFO"
            why = f" ({msg.reason})" if msg.reason else ""
            self.event(msg.time_s, f"agent {msg.agent}: {previous} -> {msg.state}{why}", level)

    def world_status(self, msg: WorldStatusMsg) -> None:
        if msg.time_s < self._next_world_s:
            return
        self._next_world_s = msg.time_s + 1.0
        self._at(msg.time_s)
        self.recording.log("/metrics/realtime_factor", rr.Scalars(float(msg.realtime_factor)))

    def wants_camera(self, agent: int, time_s: float) -> bool:
        """Whether a frame of `agent` at `time_s` would be drawn (one per CAMERA_PERIOD_S): the feed decodes only those."""
        return time_s >= self._next_camera_s.get(agent, -1.0)

    def camera(self, msg: CameraMsg) -> None:
        if not self.wants_camera(msg.agent, msg.time_s):
            return
        self._next_camera_s[msg.agent] = msg.time_s + CAMERA_PERIOD_S
        self._at(msg.time_s)
        for image in msg.images:
            pixels = np.frombuffer(image.rgb, dtype=np.uint8)
            if pixels.size != image.width_px * image.height_px * 3:
                continue
            frame = pixels.reshape(image.height_px, image.width_px, 3)
            self.recording.log(f"/cameras/{msg.agent}/{image.name}", rr.Image(frame).compress(jpeg_quality=80))
            self.recording.log(f"/cameras/{msg.agent}/{image.name}/detections", rr.Clear(recursive=False))
        self._drawn_frame[msg.agent] = (msg.step, msg.time_s, tuple(image.name for image in msg.images))

    def detections(self, msg: DetectionsMsg) -> None:
        """The markers robot `msg.agent` used in a frame, outlined on that frame (same sim time) when the view drew
        it; when the view draws no frames of that robot (a replay without recorded frames), sampled as frames are."""
        drawn = self._drawn_frame.get(msg.agent)
        if drawn is None:
            if not self.wants_camera(msg.agent, msg.time_s):
                return
            self._next_camera_s[msg.agent] = msg.time_s + CAMERA_PERIOD_S
            cameras, time_s = {row.camera for row in msg.detections}, msg.time_s
        elif drawn[0] == msg.step:
            cameras, time_s = set(drawn[2]), drawn[1]
        else:
            return
        self._at(time_s)
        for camera in sorted(cameras | {row.camera for row in msg.detections}):
            rows = [row for row in msg.detections if row.camera == camera]
            path = f"/cameras/{msg.agent}/{camera}/detections"
            if not rows:
                self.recording.log(path, rr.Clear(recursive=False))
                continue
            outlines = np.array([ellipse_outline_px(r.centre_px, r.axes_px, r.angle_deg) for r in rows])
            labels = [f"{r.neighbour}: {r.range_m:.1f} m" if r.range_m == r.range_m else str(r.neighbour)
                      for r in rows]
            self.recording.log(path, rr.LineStrips2D(outlines, colors=DETECTION_RGB, radii=1.0, labels=labels,
                                                     show_labels=True, draw_order=10.0))

    def ops(self, msg: OpsMsg, time_s: float) -> None:
        if msg.verb == "stop" and self.stopped:
            return
        self.stopped = self.stopped or msg.verb == "stop"
        if msg.verb in ("start", "stop"):
            self.event(time_s, f"operator: {msg.verb}", "INFO")
        elif msg.verb == "partition":
            self.event(time_s, f"fault: partition {msg.groups}" if msg.groups else "fault: partition healed", "WARN")
        elif msg.verb in ("hide", "show"):
            self.event(time_s, f"fault: {msg.verb} markers of {msg.agents}", "WARN")
        else:
            self.event(time_s, f"operator: {msg.verb}", "INFO")

    def death(self, agent: int, time_s: float) -> None:
        self.dead.add(agent)
        self.event(time_s, f"agent {agent} died (liveliness lost)", "ERROR")

    def rejoin(self, agent: int, time_s: float) -> None:
        self.dead.discard(agent)
        self.event(time_s, f"agent {agent} rejoined", "INFO")

    def event(self, time_s: float, text: str, level: str = "INFO") -> None:
        self._at(time_s)
        self.recording.log("/events", rr.TextLog(text, level=level))


def open_recording(name: str, sinks: list, vision: bool, layout: rrb.Blueprint | None = None) -> rr.RecordingStream:
    """A recording of application `zenflock` streamed into `sinks` (a gRPC url and/or an .rrd path), laid out as
    `layout` (default: the swarm's, with a camera panel when `vision`)."""
    recording = rr.RecordingStream("zenflock", recording_id=name, send_properties=False)
    made = [rr.GrpcSink(sink) if isinstance(sink, str) else rr.FileSink(str(sink)) for sink in sinks]
    recording.set_sinks(*made, default_blueprint=layout or blueprint(vision))
    recording.send_recording_name(name)
    return recording


def close_recording(recording: rr.RecordingStream) -> None:
    recording.flush()
    recording.disconnect()


__all__ = ["ROBOT_RGB", "SwarmView", "aligned_formation", "close_recording", "edge_colours", "open_recording"]
