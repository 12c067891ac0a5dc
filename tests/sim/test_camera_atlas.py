"""Cameras drawn side by side in one pass (CameraRig.render_many, sim/camera_atlas.py) against one render per camera:
the first frame is the same pixel for pixel, the others to one level in a few pixels, and perception finds the same
markers in them at the same bearings and ranges."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from deploy.run.plan import make_plan
from deploy.scenario import load_scenario
from perception.marker_detection import MarkerDetector, MarkerIdentity
from sim.cameras import CameraFrame, CameraRig, set_point_vehicle_pose
from sim.physics import PhysicsWorld
from sim.world_config import marker_colour
from sim.world_process import build_physics
from transport.session import SessionConfig

from tests.agent.test_vision_over_mavlink import ROOT

BEARING_TOLERANCE_RAD = 1e-4  # what one level in a few edge pixels may move a fitted sphere cone's axis
RANGE_TOLERANCE_REL = 1e-3


def _world(vehicle: str, cameras: int = 1) -> PhysicsWorld:
    plan = make_plan(load_scenario(ROOT / "scenarios/vision7.toml", {"agents.vehicle": vehicle,
                                                                      "sensing.cameras": cameras}), SessionConfig())
    physics = build_physics(plan.world)
    physics.step(0.1)
    return physics


def _found(frames: list[CameraFrame], count: int) -> list[dict[int, tuple[np.ndarray, float]]]:
    """Per frame: identity -> (bearing in camera, range m), each frame by a fresh detector (the same RANSAC draws)."""
    out = []
    for frame in frames:
        detector = MarkerDetector(tuple(MarkerIdentity(i, marker_colour(i, count)[:3], 0.15) for i in range(count)))
        out.append({d.identity: (d.bearing_in_camera, d.range_m) for d in detector.detect(frame.image, frame.intrinsics)})
    return out


def _agree(a: dict[int, tuple[np.ndarray, float]], b: dict[int, tuple[np.ndarray, float]]) -> bool:
    if a.keys() != b.keys():
        return False
    return all(float(np.linalg.norm(a[i][0] - b[i][0])) <= BEARING_TOLERANCE_RAD
               and abs(a[i][1] - b[i][1]) <= RANGE_TOLERANCE_REL * b[i][1] for i in a)


@pytest.mark.parametrize("vehicle", ["point", "quadrotor"])
def test_one_pass_for_every_camera_gives_the_frames_and_detections_of_one_render_each(vehicle):
    physics = _world(vehicle)
    try:
        with CameraRig(physics, 320, 240) as rig:
            cameras = [(i, 0) for i in range(physics.count)] * 2  # 14 frames: two passes of 8 slots
            for _ in range(3):
                single = [rig.render(i, k) for i, k in cameras]
                batched = rig.render_many(cameras)
                assert [f.vehicle for f in batched] == [i for i, _ in cameras]
                assert np.array_equal(batched[0].image, single[0].image)
                for a, b in zip(batched, single):
                    assert a.image.shape == b.image.shape and a.image.dtype == b.image.dtype
                    difference = np.abs(a.image.astype(int) - b.image.astype(int))
                    assert difference.max() <= 1
                    assert np.count_nonzero(difference.any(axis=2)) <= 5e-3 * difference.shape[0] * difference.shape[1]  # measured: up to 0.12 %
                    assert np.array_equal(a.rotation_world_camera, b.rotation_world_camera) and a.time_s == b.time_s
                found_batched, found_single = _found(batched, physics.count), _found(single, physics.count)
                assert sum(len(f) for f in found_single) >= 2 * len(cameras)  # neighbours are in view
                assert all(_agree(a, b) for a, b in zip(found_batched, found_single))
                physics.step(0.5)
    finally:
        physics.close()


def test_a_vehicles_cameras_come_back_in_camera_order():
    physics = _world("point", cameras=3)
    try:
        with CameraRig(physics, 320, 240) as rig:
            cameras = [(0, 0), (0, 1), (0, 2), (3, 1)]
            batched = rig.render_many(cameras)
            assert [(f.vehicle, f.camera_name) for f in batched] == [
                (i, physics.camera_names_by_vehicle[i][k]) for i, k in cameras]
            for frame, (i, k) in zip(batched, cameras):
                assert np.abs(frame.image.astype(int) - rig.render(i, k).image.astype(int)).max() <= 1
    finally:
        physics.close()


def test_the_agreement_check_sees_a_marker_moved_by_a_centimetre():
    """Control: the same tolerance fails for frames whose scene differs by one marker 1 cm to the side."""
    physics = _world("point")
    try:
        with CameraRig(physics, 320, 240) as rig:
            before = [rig.render(i) for i in range(physics.count)]
            position = physics.positions_m()[2] + np.array([0.0, 0.01, 0.0])
            yaw = float(np.arctan2(physics.rotations_world_body()[2][1, 0], physics.rotations_world_body()[2][0, 0]))
            set_point_vehicle_pose(physics, 2, position, yaw)
            after = [rig.render(i) for i in range(physics.count)]
        found_before, found_after = _found(before, physics.count), _found(after, physics.count)
        assert any(2 in f for f in found_before)
        assert not all(_agree(a, b) for a, b in zip(found_after, found_before))
    finally:
        physics.close()
