"""Camera rig: frames, intrinsics from fovy, camera pose truth matching the rendered pixels, mounts."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from perception.camera_model import ROTATION_BODY_CAMERA, Intrinsics
from sim.cameras import CameraRig, marker_centres_world_m, marker_radii_m, set_point_vehicle_pose
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec

GREEN = (0.095, 0.95, 0.095, 1.0)


@pytest.fixture(scope="module")
def world():
    specs = (VehicleSpec(0, "point", (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 1.0)),
             VehicleSpec(1, "point", (3.0, 0.0, 1.0), GREEN, marker_radius_m=0.2))
    physics = PhysicsWorld(WorldSpec(vehicles=specs, camera_fov_deg=80.0))
    yield physics
    physics.close()


def test_intrinsics_follow_fovy_and_size():
    k = Intrinsics.from_vertical_fov(90.0, 320, 240)
    assert k.fy_px == pytest.approx(120.0) and k.fx_px == k.fy_px
    assert (k.cx_px, k.cy_px) == (159.5, 119.5)
    assert k.inverse_matrix @ k.matrix == pytest.approx(np.eye(3))


def test_frame_pixels_match_the_projected_marker_truth(world):
    set_point_vehicle_pose(world, 1, np.array([2.5, 0.6, 1.3]), 0.3)
    with CameraRig(world) as rig:
        frame = rig.render(0)
        mount = rig.camera_mount(0)
    assert frame.image.shape == (240, 320, 3) and frame.image.dtype == np.uint8
    assert frame.intrinsics.fy_px == pytest.approx(120.0 / np.tan(np.radians(40.0)))
    assert mount.rotation_body_camera == pytest.approx(ROTATION_BODY_CAMERA)
    assert mount.position_body_m[0] > 0.0
    centre = frame.rotation_world_camera.T @ (marker_centres_world_m(world)[1] - frame.position_world_camera_m)
    u, v = frame.intrinsics.project(centre[None])[0]
    image = frame.image.astype(int)
    green = (image[:, :, 1] > 2 * image[:, :, 0] + 20) & (image[:, :, 1] > 2 * image[:, :, 2] + 20)
    rows, cols = np.nonzero(green)
    # The marker is near the image centre here, so its blob centroid is within a pixel of the projected centre.
    assert abs(cols.mean() - u) < 1.0 and abs(rows.mean() - v) < 1.0
    assert marker_radii_m(world)[1] == pytest.approx(0.2)


def test_closed_rig_refuses_to_render(world):
    rig = CameraRig(world)
    rig.close()
    with pytest.raises(RuntimeError, match="closed"):
        rig.render(0)
    with pytest.raises(ValueError, match="offscreen"):
        CameraRig(world, width_px=4000, height_px=3000)
