"""Acceptance: over a 60 s run with 3 neighbours crossing each other in view, >= 99% of visible markers are detected
and no ID swaps (VisionPipeline on MuJoCo frames, ground truth from segmentation renders)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pytest

from perception.vision_pipeline import VisionPipeline
from sim.cameras import CameraRig, marker_centres_world_m, marker_visible_fractions, set_point_vehicle_pose
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec
from sim.world_config import marker_colour

# A marker counts as visible in a frame when at least this fraction of its projected disc shows in the image:
# unoccluded by anything (another marker or vehicle body) and inside the image (sim.cameras.marker_visible_fractions).
VISIBLE_FRACTION = 0.5
MIN_DETECTED_RATIO = 0.99
FRAME_HZ = 10.0
DURATION_S = 60.0
MARKER_RADIUS_M = 0.15
HORIZONTAL_FOV_DEG = 100.0
WIDTH_PX, HEIGHT_PX = 320, 240
OBSERVER_POSITION_M = (0.0, 0.0, 1.0)  # vehicle 0, yaw 0, camera 0 looking along world +x
NEIGHBOURS = (1, 2, 3)
MIN_MARKER_GAP_M = 0.1  # closest approach of two marker surfaces (the scenario never lets markers interpenetrate)


def vertical_fov_deg(horizontal_fov_deg: float, width_px: int, height_px: int) -> float:
    """MuJoCo's fovy for a square-pixel camera with the given horizontal field of view: tan(v/2) = tan(h/2) H / W."""
    return math.degrees(2.0 * math.atan(math.tan(math.radians(horizontal_fov_deg) / 2.0) * height_px / width_px))


@dataclass(frozen=True)
class Sweep:
    """A marker path around the camera: azimuth, range and height each a sinusoid of time (rad, m, s)."""

    azimuth_amplitude_rad: float
    azimuth_period_s: float
    azimuth_phase_rad: float
    range_period_s: float
    range_phase_rad: float
    height_period_s: float
    height_phase_rad: float
    range_mean_m: float = 3.75
    range_amplitude_m: float = 2.0
    height_amplitude_m: float = 0.06

    def marker_centre_m(self, time_s: float, camera_position_m: np.ndarray) -> np.ndarray:
        """(3,) world marker centre at time_s: range r and azimuth about the camera, height offset from it."""
        azimuth_rad = self.azimuth_amplitude_rad * math.sin(2.0 * math.pi * time_s / self.azimuth_period_s + self.azimuth_phase_rad)
        range_m = self.range_mean_m + self.range_amplitude_m * math.sin(2.0 * math.pi * time_s / self.range_period_s + self.range_phase_rad)
        height_m = self.height_amplitude_m * math.sin(2.0 * math.pi * time_s / self.height_period_s + self.height_phase_rad)
        return np.asarray(camera_position_m) + np.array([range_m * math.cos(azimuth_rad), range_m * math.sin(azimuth_rad), height_m])


# Ranges 1.75-5.75 m; azimuth amplitudes 43, 54 and 60 deg against a 50 deg half field of view, so neighbours 2 and 3
# leave the view now and then; periods and phases chosen so the three pass each other ~14 times in view, at different
# ranges (one in front of the other) and never closer than MIN_MARKER_GAP_M.
SWEEPS = (
    Sweep(0.75, 20.0, 1.7, 17.0, 4.8, 7.0, 0.0),
    Sweep(0.95, 26.0, 0.8, 23.0, 3.5, 9.0, 1.0),
    Sweep(1.05, 33.0, 5.8, 29.0, 2.2, 11.0, 2.0),
)


def neighbour_marker_centres_m(time_s: float, camera_position_m: np.ndarray) -> np.ndarray:
    """(3, 3) world marker centres of neighbours 1-3 at time_s."""
    return np.array([sweep.marker_centre_m(time_s, camera_position_m) for sweep in SWEEPS])


def angle_between_rad(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two 3-vectors."""
    cosine = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.acos(min(max(cosine, -1.0), 1.0))


def frame_times_s() -> np.ndarray:
    return np.arange(round(DURATION_S * FRAME_HZ)) / FRAME_HZ


def test_the_scenario_crosses_in_view_and_keeps_markers_apart():
    """The trajectories themselves: 1.5-6 m away, markers never touching, many crossings in view, some exits."""
    camera_m = np.array(OBSERVER_POSITION_M) + [0.09, 0.0, 0.0]
    centres_m = np.array([neighbour_marker_centres_m(t, camera_m) for t in frame_times_s()])  # (T, 3, 3)
    offsets_m = centres_m - camera_m
    ranges_m = np.linalg.norm(offsets_m, axis=2)
    assert ranges_m.min() >= 1.5 and ranges_m.max() <= 6.0
    half_fov_rad = math.radians(HORIZONTAL_FOV_DEG / 2.0)
    azimuths_rad = np.arctan2(offsets_m[:, :, 1], offsets_m[:, :, 0])
    crossings = 0
    for a, b in ((0, 1), (0, 2), (1, 2)):
        gap_m = np.linalg.norm(centres_m[:, a] - centres_m[:, b], axis=1).min() - 2.0 * MARKER_RADIUS_M
        assert gap_m >= MIN_MARKER_GAP_M, f"markers {a + 1} and {b + 1} come {gap_m:.2f} m close"
        side = np.sign(azimuths_rad[:, a] - azimuths_rad[:, b])
        swaps_side = np.nonzero(side[1:] != side[:-1])[0]
        crossings += int(np.sum(np.abs(azimuths_rad[swaps_side, a]) < half_fov_rad))
    assert crossings >= 10
    out_of_view = (np.abs(azimuths_rad) > half_fov_rad).mean(axis=0)
    assert out_of_view[0] == 0.0 and 0.05 < out_of_view[1] < 0.4 and 0.05 < out_of_view[2] < 0.4


@dataclass
class CrossingTally:
    """What the run saw, per (frame, neighbour)."""

    visible: int = 0
    detected_visible: int = 0
    detected_hidden: int = 0  # detections of markers below VISIBLE_FRACTION (allowed, reported)
    occluded_in_image: int = 0  # visible fraction in (0.05, 0.95) with the whole disc inside the image
    bearing_swaps: list[tuple[int, int, int]] = field(default_factory=list)  # (frame, reported id, marker it points at)
    track_swaps: list[tuple[int, int, int, int]] = field(default_factory=list)  # (frame, id, old track, new track)
    bad_bearings: int = 0  # measurements pointing at no marker's disc (neither j's nor another's)
    missed: list[tuple[int, int, float]] = field(default_factory=list)  # (frame, id, visible fraction)

    @property
    def detected_ratio(self) -> float:
        return self.detected_visible / self.visible if self.visible else math.nan


def _bearing_target(bearing_body: np.ndarray, truth_body: dict[int, np.ndarray], radii_m: np.ndarray) -> int | None:
    """The neighbour whose marker disc the bearing points into (the one it is deepest inside, in angular radii)."""
    depth = {}
    for k, vector in truth_body.items():
        alpha_rad = math.asin(min(radii_m[k] / np.linalg.norm(vector), 1.0))
        depth[k] = angle_between_rad(bearing_body, vector) / alpha_rad
    inside = {k: d for k, d in depth.items() if d <= 1.0}
    return min(inside, key=inside.get) if inside else None


@pytest.mark.slow
def test_crossing_neighbours_are_detected_without_id_swaps(capsys):
    specs = tuple(
        VehicleSpec(i, "point", OBSERVER_POSITION_M if i == 0 else (2.0 * i, 8.0, 1.0), marker_colour(i, 4),
                    marker_radius_m=MARKER_RADIUS_M)
        for i in range(4)
    )
    world = PhysicsWorld(WorldSpec(vehicles=specs, camera_fov_deg=vertical_fov_deg(HORIZONTAL_FOV_DEG, WIDTH_PX, HEIGHT_PX),
                                   camera_width=WIDTH_PX, camera_height=HEIGHT_PX))
    tally = CrossingTally()
    render_s = visibility_s = perception_s = 0.0
    started_s = time.perf_counter()
    with CameraRig(world) as rig:
        camera = world.camera_names[0]
        mount = rig.camera_mount(0)
        pipeline = VisionPipeline({j: marker_colour(j, 4)[:3] for j in NEIGHBOURS}, MARKER_RADIUS_M,
                                  mounts={camera: mount}, reference="marker")
        radii_m = np.full(world.count, MARKER_RADIUS_M)
        last_track: dict[int, int] = {}  # neighbour -> track id, while it stays visible
        for frame_index, time_s in enumerate(frame_times_s()):
            camera_m, _ = rig.camera_pose_world(0)
            for j, centre_m in zip(NEIGHBOURS, neighbour_marker_centres_m(time_s, camera_m)):
                set_point_vehicle_pose(world, j, centre_m - world.marker_offsets_body_m[j], 0.0)
            t0 = time.perf_counter()
            frame = rig.render(0)
            t1 = time.perf_counter()
            fractions = marker_visible_fractions(rig, 0)
            t2 = time.perf_counter()
            reading = pipeline.step({camera: frame.image}, {camera: frame.intrinsics}, float(time_s), frame.rotation_world_body)
            t3 = time.perf_counter()
            render_s, visibility_s, perception_s = render_s + t1 - t0, visibility_s + t2 - t1, perception_s + t3 - t2

            centres_in_camera_m = (marker_centres_world_m(world) - frame.position_world_camera_m) @ frame.rotation_world_camera
            # Truth directions camera -> marker in the body frame (what reference="marker" bearings estimate).
            truth_body = {j: frame.rotation_world_body.T @ frame.rotation_world_camera @ centres_in_camera_m[j] for j in NEIGHBOURS}
            measured = {m.neighbour: m for m in reading.measurements}
            tracker = pipeline.trackers[camera]
            for j in NEIGHBOURS:
                visible = fractions[j] >= VISIBLE_FRACTION
                u, v = frame.intrinsics.project(centres_in_camera_m[j][None])[0]
                radius_px = frame.intrinsics.fx_px * MARKER_RADIUS_M / np.linalg.norm(centres_in_camera_m[j])
                inside = centres_in_camera_m[j][2] > 0.0 and radius_px < u < WIDTH_PX - 1 - radius_px and radius_px < v < HEIGHT_PX - 1 - radius_px
                tally.occluded_in_image += int(inside and 0.05 < fractions[j] < 0.95)
                tally.visible += int(visible)
                if j in measured:
                    tally.detected_visible += int(visible)
                    tally.detected_hidden += int(not visible)
                    target = _bearing_target(measured[j].bearing_body, truth_body, radii_m)
                    if target is None:
                        tally.bad_bearings += 1
                    elif target != j:
                        tally.bearing_swaps.append((frame_index, j, target))
                    track_id = tracker.track_of(j).track_id
                    if visible and j in last_track and last_track[j] != track_id:
                        tally.track_swaps.append((frame_index, j, last_track[j], track_id))
                    last_track[j] = track_id
                elif visible:
                    tally.missed.append((frame_index, j, round(fractions[j], 2)))
                if not visible:
                    last_track.pop(j, None)
    world.close()
    elapsed_s = time.perf_counter() - started_s
    frames = len(frame_times_s())
    with capsys.disabled():
        print(
            f"\ncrossing in view, {frames} frames: detected {tally.detected_visible}/{tally.visible} visible markers "
            f"(ratio {tally.detected_ratio:.4f}, visible = fraction >= {VISIBLE_FRACTION}); ID swaps: "
            f"{len(tally.bearing_swaps)} bearing, {len(tally.track_swaps)} track; {tally.bad_bearings} bearings off every "
            f"marker; {tally.detected_hidden} detections below the visible fraction; {tally.occluded_in_image} partly "
            f"occluded in-image marker frames\n  missed (frame, id, visible fraction): {tally.missed}\n"
            f"  per frame: render {1e3 * render_s / frames:.1f} ms, visibility {1e3 * visibility_s / frames:.1f} ms, "
            f"perception {1e3 * perception_s / frames:.1f} ms; run {elapsed_s:.1f} s"
        )
    assert tally.occluded_in_image >= 20, "the scenario should make markers pass in front of each other"
    assert tally.detected_ratio >= MIN_DETECTED_RATIO, tally.missed
    assert tally.bearing_swaps == [] and tally.track_swaps == []
