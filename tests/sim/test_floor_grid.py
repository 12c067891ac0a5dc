"""The floor's coarser render grid (FloorParams.render_grid_m) against the 0.1 m grid it replaced: the frames differ only
in grey floor pixels, so every marker colour label and every detection of vision7's cameras is the same."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import pytest

from control.camera_model import Intrinsics
from deploy.run.plan import make_plan
from deploy.scenario import load_scenario
from perception.marker_detection import MarkerDetector, MarkerIdentity
from sim.cameras import CameraRig
from sim.mjcf_builder import FloorParams
from sim.physics import PhysicsWorld
from sim.world_config import marker_colour
from sim.world_process import build_physics
from transport.session import SessionConfig

from tests.agent.test_vision_over_mavlink import ROOT

REFERENCE_GRID_M = 0.1  # the grid every frame was rendered on before issue 31
WIDTH_PX, HEIGHT_PX = 320, 240


def _world(vehicle: str, floor: FloorParams) -> PhysicsWorld:
    """vision7's world (7 vehicles of `vehicle`, quadrotors hovering at 2 m) with this floor, stepped 0.1 s."""
    plan = make_plan(load_scenario(ROOT / "scenarios/vision7.toml", {"agents.vehicle": vehicle}), SessionConfig())
    spec = build_physics(plan.world).spec
    physics = PhysicsWorld(spec, floor_params=floor)
    physics.step(0.1)
    return physics


def _detector(count: int) -> MarkerDetector:
    return MarkerDetector(tuple(MarkerIdentity(i, marker_colour(i, count)[:3], 0.15) for i in range(count)))


def _frames(physics: PhysicsWorld) -> list[np.ndarray]:
    with CameraRig(physics, WIDTH_PX, HEIGHT_PX) as rig:
        return [rig.render(i).image.copy() for i in range(physics.count)]


def _found(detector: MarkerDetector, frames: list[np.ndarray], physics: PhysicsWorld) -> list[list[tuple]]:
    intrinsics = Intrinsics.from_vertical_fov(float(physics.model.cam_fovy[0]), WIDTH_PX, HEIGHT_PX)
    return [[(d.identity, d.bbox_px, d.area_px, tuple(d.bearing_in_camera), d.range_m)
             for d in detector.detect(frame, intrinsics)] for frame in frames]


@pytest.mark.parametrize("vehicle", ["quadrotor", "point"])
def test_the_coarser_floor_grid_changes_no_marker_pixel_and_no_detection(vehicle):
    reference_world, world = _world(vehicle, FloorParams(render_grid_m=REFERENCE_GRID_M)), _world(vehicle, FloorParams())
    try:
        assert world.model.geom_size[0, 2] == FloorParams().render_grid_m != REFERENCE_GRID_M
        reference, frames = _frames(reference_world), _frames(world)
        colours = _detector(world.count)._colours
        for before, after in zip(reference, frames):
            assert np.array_equal(colours.labels(before), colours.labels(after))
        found = _found(_detector(world.count), frames, world)
        assert found == _found(_detector(world.count), reference, reference_world)  # same RANSAC draws, same results
        assert sum(len(d) for d in found) >= 2 * world.count  # the cameras do see their neighbours
        if vehicle == "quadrotor":  # from 2 m the floor fills half of each frame: its pixels did change
            assert any(not np.array_equal(before, after) for before, after in zip(reference, frames))
    finally:
        reference_world.close()
        world.close()


def test_the_label_comparison_sees_one_marker_gone():
    """Control: the same comparison fails when a marker that was seen is no longer drawn."""
    world = _world("point", FloorParams())
    try:
        frames = _frames(world)
        colours = _detector(world.count)._colours
        assert max(int(np.count_nonzero(colours.labels(f) == 3)) for f in frames) > 0  # vehicle 2's colour is seen
        geom = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_GEOM, world.marker_geom_names[2])
        world.model.geom_rgba[geom, 3] = 0.0
        hidden = _frames(world)
        assert any(not np.array_equal(colours.labels(a), colours.labels(b)) for a, b in zip(frames, hidden))
    finally:
        world.close()
