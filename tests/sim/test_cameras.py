"""Camera rig: frames, intrinsics from fovy, camera pose truth matching the rendered pixels, mounts, several cameras
per vehicle, and the ground-truth visible fraction of each marker."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import math

import mujoco
import numpy as np
import pytest

from control.camera_model import ROTATION_BODY_CAMERA, Intrinsics
from sim.cameras import (
    CameraRig,
    marker_centres_world_m,
    marker_radii_m,
    marker_visible_fractions,
    projected_sphere_area_px,
    set_point_vehicle_pose,
    yaw_rotation,
)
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


# ---- several cameras per vehicle ----------------------------------------------------------------
BLUE = (0.1, 0.1, 0.95, 1.0)
CAMERA_HEIGHT_M = 1.0  # the observer's body (and so its cameras) at this height
MARKER_RADIUS_M = 0.15


def _body_for_marker_at(world: PhysicsWorld, vehicle: int, marker_centre_m: tuple[float, float, float]) -> np.ndarray:
    """Body position that puts vehicle's (level) marker centre at marker_centre_m."""
    return np.asarray(marker_centre_m, dtype=float) - world.marker_offsets_body_m[vehicle]


@pytest.fixture(scope="module")
def ring_world():
    """Observer 0 with four cameras; vehicle 1 (green) and 2 (blue) are posed by each test."""
    specs = (VehicleSpec(0, "point", (0.0, 0.0, CAMERA_HEIGHT_M), (1.0, 0.0, 0.0, 1.0)),
             VehicleSpec(1, "point", (3.0, 0.0, 1.0), GREEN, marker_radius_m=MARKER_RADIUS_M),
             VehicleSpec(2, "point", (0.0, 3.0, 1.0), BLUE, marker_radius_m=MARKER_RADIUS_M))
    physics = PhysicsWorld(WorldSpec(vehicles=specs, camera_fov_deg=80.0, cameras_per_vehicle=4))
    yield physics
    physics.close()


@pytest.fixture(scope="module")
def ring_rig(ring_world):
    with CameraRig(ring_world) as rig:
        yield rig


def _green_pixels(image: np.ndarray) -> int:
    pixels = image.astype(int)
    return int(((pixels[:, :, 1] > 2 * pixels[:, :, 0] + 20) & (pixels[:, :, 1] > 2 * pixels[:, :, 2] + 20)).sum())


def test_four_cameras_have_distinct_names_and_quarter_turn_mounts(ring_world, ring_rig):
    names = ring_world.camera_names_by_vehicle[0]
    assert names == ("vehicle0_cam", "vehicle0_cam1", "vehicle0_cam2", "vehicle0_cam3")
    assert ring_world.camera_names == tuple(cams[0] for cams in ring_world.camera_names_by_vehicle)
    set_point_vehicle_pose(ring_world, 0, np.array([0.0, 0.0, CAMERA_HEIGHT_M]), 0.4)  # mounts are body-fixed
    for k in range(4):
        mount = ring_rig.camera_mount(0, k)
        yaw_rad = math.radians(90.0 * k)
        np.testing.assert_allclose(mount.rotation_body_camera, yaw_rotation(yaw_rad) @ ROTATION_BODY_CAMERA, atol=1e-9)
        # Each optical centre sits on the rim along its own viewing direction, as the forward camera does.
        position = np.asarray(mount.position_body_m)
        np.testing.assert_allclose(position, 0.09 * np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0]), atol=1e-9)
        assert ring_rig.intrinsics(0, k) == ring_rig.intrinsics(0)
    with pytest.raises(IndexError, match="cameras 0..3"):
        ring_rig.render(0, 4)


def test_marker_behind_is_seen_by_the_rear_camera_only(ring_world, ring_rig):
    set_point_vehicle_pose(ring_world, 0, np.array([0.0, 0.0, CAMERA_HEIGHT_M]), 0.0)
    set_point_vehicle_pose(ring_world, 1, _body_for_marker_at(ring_world, 1, (-3.0, 0.2, CAMERA_HEIGHT_M)), 0.0)
    set_point_vehicle_pose(ring_world, 2, _body_for_marker_at(ring_world, 2, (0.0, 30.0, CAMERA_HEIGHT_M)), 0.0)
    frames = ring_rig.render_vehicle(0)
    assert [frame.camera_name for frame in frames] == list(ring_world.camera_names_by_vehicle[0])
    assert len({frame.time_s for frame in frames}) == 1 and len({frame.step for frame in frames}) == 1
    green = [_green_pixels(frame.image) for frame in frames]
    assert green[2] > 50 and green[0] == green[1] == green[3] == 0
    fractions = [marker_visible_fractions(ring_rig, 0, k)[1] for k in range(4)]
    assert fractions[2] > 0.9 and fractions[0] == fractions[1] == fractions[3] == 0.0


@pytest.mark.parametrize("kind", ["point", "quadrotor"])
def test_no_camera_sees_its_own_vehicle(kind):
    # Like the forward camera, each camera has its body behind its image plane; the marker on top stays above the
    # view as long as the vertical field of view is moderate (with r = 0.15 m it shows for fovy beyond ~130 deg).
    world = PhysicsWorld(WorldSpec(vehicles=(VehicleSpec(0, kind, (0.0, 0.0, 1.5), GREEN, marker_radius_m=0.15),),
                                   camera_fov_deg=100.0, cameras_per_vehicle=8))
    own_geoms = np.nonzero(world.model.geom_bodyid == world.body_ids[0])[0]
    with CameraRig(world) as rig:
        for k in range(8):
            seen = rig.render_segmentation(0, k)
            geoms = seen[:, :, 0][seen[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM)]
            assert not np.isin(geoms, own_geoms).any(), f"camera {k} sees its own vehicle"
    world.close()


def test_cameras_follow_the_initial_yaw():
    yaw_rad = 2.0
    specs = (VehicleSpec(0, "point", (0.0, 0.0, 1.0), GREEN, initial_yaw_rad=yaw_rad),
             VehicleSpec(1, "quadrotor", (2.0, 0.0, 1.0), BLUE, initial_yaw_rad=-yaw_rad))
    world = PhysicsWorld(WorldSpec(vehicles=specs, cameras_per_vehicle=2))
    world.step(0.5)
    with CameraRig(world) as rig:
        for vehicle, yaw in ((0, yaw_rad), (1, -yaw_rad)):
            for k in range(2):
                _, rotation_world_camera = rig.camera_pose_world(vehicle, k)
                optical_axis = rotation_world_camera[:, 2]
                expected = yaw + math.pi * k
                np.testing.assert_allclose(optical_axis, [math.cos(expected), math.sin(expected), 0.0], atol=0.01)
    world.close()


# ---- ground-truth visibility -------------------------------------------------------------------------
def test_projected_sphere_area_matches_the_disc_on_axis_and_grows_off_axis():
    k = Intrinsics.from_vertical_fov(90.0, 320, 240)
    on_axis = projected_sphere_area_px(np.array([0.0, 0.0, 4.0]), 0.2, k)
    alpha = math.asin(0.2 / 4.0)
    assert on_axis == pytest.approx(math.pi * (k.fx_px * math.tan(alpha)) ** 2)
    off_axis = projected_sphere_area_px(np.array([3.0, 0.0, 3.0]), 0.2 * math.sqrt(18.0) / 4.0, k)
    assert off_axis > on_axis  # same angular size, stretched towards the edge of the image
    assert projected_sphere_area_px(np.array([0.0, 0.0, -4.0]), 0.2, k) == math.inf


def test_visible_fraction_full_none_and_partly_occluded(ring_world, ring_rig):
    set_point_vehicle_pose(ring_world, 0, np.array([0.0, 0.0, CAMERA_HEIGHT_M]), 0.0)
    target_m = (4.0, 0.0, CAMERA_HEIGHT_M + 0.1)
    set_point_vehicle_pose(ring_world, 1, _body_for_marker_at(ring_world, 1, target_m), 0.0)
    set_point_vehicle_pose(ring_world, 2, _body_for_marker_at(ring_world, 2, (0.0, 30.0, CAMERA_HEIGHT_M)), 0.0)
    assert marker_visible_fractions(ring_rig, 0)[1] == pytest.approx(1.0, abs=0.05)
    # The occluder's marker at 2 m, shifted sideways by its own angular radius: its rim crosses the target's centre.
    occluder_m = (2.0, -2.0 * math.tan(math.asin(MARKER_RADIUS_M / 2.0)), CAMERA_HEIGHT_M + 0.05)
    set_point_vehicle_pose(ring_world, 2, _body_for_marker_at(ring_world, 2, occluder_m), 0.0)
    fractions = marker_visible_fractions(ring_rig, 0)
    assert 0.3 < fractions[1] < 0.7 and fractions[2] > 0.9
    # Out of every camera's view but the rear one.
    set_point_vehicle_pose(ring_world, 1, _body_for_marker_at(ring_world, 1, (-4.0, 0.0, CAMERA_HEIGHT_M)), 0.0)
    assert marker_visible_fractions(ring_rig, 0)[1] == 0.0
    # Half out of the image: the marker centre 4 m out on the ray through the left image border (u = -0.5 px).
    position_m, rotation_world_camera = ring_rig.camera_pose_world(0)
    intrinsics = ring_rig.intrinsics(0)
    border_ray = np.array([(-0.5 - intrinsics.cx_px) / intrinsics.fx_px, 0.0, 1.0])
    edge_m = position_m + 4.0 * rotation_world_camera @ (border_ray / np.linalg.norm(border_ray))
    set_point_vehicle_pose(ring_world, 1, _body_for_marker_at(ring_world, 1, edge_m), 0.0)
    assert marker_visible_fractions(ring_rig, 0)[1] == pytest.approx(0.5, abs=0.1)


def test_the_target_is_a_sphere_the_cameras_see_where_the_world_moves_it():
    """[target] in vision mode: a black mocap sphere nothing collides with; moved, it shows at its new place."""
    world = PhysicsWorld(WorldSpec(vehicles=(VehicleSpec(0, "point", (0.0, 0.0, 1.0), GREEN),), camera_fov_deg=80.0,
                                   target_marker_radius_m=0.3, target_marker_height_m=1.0))
    target_geom = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_GEOM, "target_marker")
    assert world.model.geom_contype[target_geom] == 0 and world.model.geom_conaffinity[target_geom] == 0

    def columns_seen() -> np.ndarray:
        seen = rig.render_segmentation(0)
        return np.nonzero(((seen[:, :, 0] == target_geom) & (seen[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM))).any(0))[0]

    with CameraRig(world) as rig:
        world.move_target(3.0, 0.0)  # straight ahead (the camera looks along +x): in the middle of the image
        ahead = columns_seen()
        assert len(ahead) and abs(ahead.mean() - rig.width_px / 2) < 0.1 * rig.width_px
        pixels = rig.render(0).image[:, ahead]
        assert (pixels.max(axis=2) < 40).any()  # black, unlike every vehicle's marker hue
        world.move_target(3.0, 1.5)  # to the left (+y): it moves left in the image
        assert columns_seen().mean() < ahead.mean() - 0.1 * rig.width_px
        world.move_target(-3.0, 0.0)  # behind: out of view
        assert len(columns_seen()) == 0
    world.close()
    bare = PhysicsWorld(WorldSpec(vehicles=(VehicleSpec(0, "point", (0.0, 0.0, 1.0), GREEN),)))
    with pytest.raises(ValueError, match="no target marker"):
        bare.move_target(1.0, 0.0)
    bare.close()
