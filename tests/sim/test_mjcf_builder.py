"""The MJCF builder: the world compiles headless with floor, boxes, cameras and markers."""

import mujoco
import numpy as np
import pytest

from sim.mjcf_builder import MjcfModel, ModelOptions
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec


def _world(kind: str = "point") -> PhysicsWorld:
    vehicles = (
        VehicleSpec(0, kind, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 1.0)),
        VehicleSpec(1, kind, (2.0, 1.0, 1.5), (0.0, 0.0, 1.0, 1.0), marker_radius_m=0.15),
    )
    return PhysicsWorld(WorldSpec(vehicles=vehicles, camera_fov_deg=70.0))


def test_empty_model_compiles_with_headless_visual_settings():
    mjcf = MjcfModel("empty", ModelOptions(timestep_s=0.002))
    mjcf.add_floor()
    mjcf.add_surroundings((0.0, 0.0), 1.0)
    xml = mjcf.to_xml_string()
    assert 'offsamples="0"' in xml and 'shadowsize="0"' in xml
    model = mujoco.MjModel.from_xml_string(xml)
    assert model.opt.timestep == pytest.approx(0.002)
    assert model.vis.quality.offsamples == 0


def test_model_options_reject_bad_values():
    with pytest.raises(ValueError, match="timestep_s"):
        ModelOptions(timestep_s=0.0)
    with pytest.raises(ValueError, match="integrator"):
        ModelOptions(timestep_s=0.002, integrator="RK4")


@pytest.mark.parametrize("kind", ["point", "quadrotor"])
def test_world_has_floor_boxes_markers_and_cameras(kind):
    world = _world(kind)
    model = world.model
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor") >= 0
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "box0") >= 0
    assert world.camera_names == ("vehicle0_cam", "vehicle1_cam")
    for index, radius_m in ((0, 0.1), (1, 0.15)):
        camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, f"vehicle{index}_cam")
        assert model.cam_fovy[camera] == pytest.approx(70.0)
        marker = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"vehicle{index}_marker")
        assert model.geom_size[marker, 0] == pytest.approx(radius_m)
        assert model.geom_contype[marker] == 0 and model.geom_conaffinity[marker] == 0
        assert model.geom_pos[marker, 2] > 0.0  # on top of the body
    world.close()


def test_camera_looks_along_body_x_with_image_up_along_body_z():
    world = _world("point")
    world.set_velocity_command(0, np.zeros(3), yaw_rate_rps=1.0)
    world.step(0.5)
    camera = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_CAMERA, "vehicle0_cam")
    camera_axes_world = world.data.cam_xmat[camera].reshape(3, 3)
    rotation_world_body = world.rotations_world_body()[0]
    np.testing.assert_allclose(-camera_axes_world[:, 2], rotation_world_body[:, 0], atol=1e-9)
    np.testing.assert_allclose(camera_axes_world[:, 1], rotation_world_body[:, 2], atol=1e-9)
    assert rotation_world_body[1, 0] > 0.3  # it did turn
    world.close()
