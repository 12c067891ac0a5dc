"""sensing.sky = false: the world's cameras draw no skybox (a black background) and find the same markers."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from perception.marker_detection import MarkerDetector, MarkerIdentity
from sim.cameras import CameraRig
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec
from sim.world_config import marker_colour

COUNT = 4
RADIUS_M = 0.15
POSITIONS_M = [(3.0, 1.0, 0.0), (0.0, 0.0, 0.0), (4.0, -1.5, 0.0), (2.0, -0.3, 0.0)]


@pytest.fixture(scope="module")
def world():
    spec = WorldSpec(tuple(VehicleSpec(i, "point", p, marker_colour(i, COUNT), RADIUS_M)
                           for i, p in enumerate(POSITIONS_M)), camera_fov_deg=75.0)
    world = PhysicsWorld(spec)
    yield world
    world.close()


def _frames(world, sky: bool) -> list:
    """Vehicle 1's camera alone (the lone renderer) and vehicles 1 and 3 in one pass (the atlas)."""
    with CameraRig(world, sky=sky) as rig:
        return [rig.render(1)] + rig.render_many([(1, 0), (3, 0)])


def _skyless_and_same_markers(world, sky: bool) -> bool:
    """Against the sky's frames: the background black, every other pixel the same, the same detections."""
    identities = tuple(MarkerIdentity(i, marker_colour(i, COUNT)[:3], RADIUS_M) for i in range(COUNT))
    for with_sky, frame in zip(_frames(world, True), _frames(world, sky)):
        changed = (with_sky.image != frame.image).any(axis=2)
        if not changed.any() or frame.image[changed].any():  # the sky's pixels, black now; nothing else changed
            return False
        seen = [MarkerDetector(identities).detect(f.image, f.intrinsics) for f in (with_sky, frame)]
        if not seen[0] or [(d.identity, d.bbox_px) for d in seen[0]] != [(d.identity, d.bbox_px) for d in seen[1]]:
            return False
        if not all(np.array_equal(a.bearing_in_camera, b.bearing_in_camera) for a, b in zip(*seen)):
            return False
    return True


def test_without_the_sky_the_background_is_black_and_the_markers_the_same(world):
    assert _skyless_and_same_markers(world, False)


def test_control_cameras_that_draw_the_sky_fail_the_check(world):
    assert not _skyless_and_same_markers(world, True)
