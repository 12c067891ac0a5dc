"""Essential-matrix relative rotation between two rendered views with known truth (Tron eq. 25-26): error < 1 deg."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from perception.relative_pose import RelativePoseParams, relative_pose_from_views, rotation_angle_deg
from sim.cameras import CameraRig, set_point_vehicle_pose
from sim.mjcf_builder import SurroundingsParams
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec


@pytest.fixture(scope="module")
def view_pairs():
    surroundings = SurroundingsParams(box_count=16, minimum_ring_radius_m=3.5, texture_px=64, random_mark_fraction=0.3)
    world = PhysicsWorld(WorldSpec(vehicles=(VehicleSpec(0, "point", (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 1.0)),)),
                         surroundings_params=surroundings)
    rng = np.random.default_rng(0)
    pairs = []
    with CameraRig(world) as rig:
        for _ in range(4):
            yaw, turn = rng.uniform(-3, 3), rng.uniform(-0.2, 0.2)
            move = rng.uniform(-0.4, 0.4, 3) * [1, 1, 0.3]
            set_point_vehicle_pose(world, 0, np.array([0.0, 0.0, 1.0]), yaw)
            first = rig.render(0)
            set_point_vehicle_pose(world, 0, np.array([0.0, 0.0, 1.0]) + move, yaw + turn)
            pairs.append((first, rig.render(0)))
    world.close()
    return pairs


def test_essential_matrix_rotation_error_below_one_degree(view_pairs):
    for first, second in view_pairs:
        pose = relative_pose_from_views(first.image, second.image, first.intrinsics, RelativePoseParams())
        assert pose is not None
        truth_ij = first.rotation_world_camera.T @ second.rotation_world_camera
        assert rotation_angle_deg(pose.rotation_ij, truth_ij) < 1.0
        truth_t = first.rotation_world_camera.T @ (second.position_world_camera_m - first.position_world_camera_m)
        assert pose.translation_ij_unit @ truth_t / np.linalg.norm(truth_t) > 0.9


def test_bad_params_are_rejected():
    with pytest.raises(ValueError, match="features"):
        RelativePoseParams(features="surf")
