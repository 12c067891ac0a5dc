"""Vision for external vehicles: the external world poses each reported vehicle in a MuJoCo scene and renders each
robot's cameras from its reported pose, stamped with the report's instant on that robot's autopilot clock; what
perception finds in a frame is the reported geometry."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from perception.vision_pipeline import vision_measurements
from control.camera_model import CameraMount, Intrinsics
from sim.external_world import ExternalWorld
from sim.world_config import WorldConfig, marker_colour
from transport.messages import CameraMsg, SenseMsg, VehicleStateMsg, decode, encode

from tests.sim.test_world_stamps import _Transport

POSITIONS = np.array([[0.0, 0.0, 3.0], [4.0, 0.5, 3.5], [1.0, 3.0, 2.5]])  # the reports', not the config's
YAWS_DEG = [10.0, 170.0, -60.0]


def _world(sensing: str) -> tuple[ExternalWorld, _Transport]:
    config = WorldConfig(swarm="ext", vehicle="quadrotor", initial_positions_m=((0.0, 0.0, 1.0),) * 3,
                         neighbours=((1, 2), (0, 2), (0, 1)), sensing=sensing, camera_every_steps=1, lockstep=False,
                         vehicles="external", cameras=4, camera_fovy_deg=90.0, marker_radius_m=0.3)
    transport = _Transport()
    world = ExternalWorld(config, transport)
    for i, (p, yaw) in enumerate(zip(POSITIONS, YAWS_DEG)):
        x, y, z, w = Rotation.from_euler("z", yaw, degrees=True).as_quat()
        world._take_report(f"zf/ext/vehicle/{i}/reported", encode(VehicleStateMsg(
            agent=i, step=0, time_s=0.0, position_m=tuple(p.tolist()), velocity_world_mps=(0.0, 0.0, 0.0),
            quaternion_wxyz=(float(w), float(x), float(y), float(z)), angular_velocity_body_rps=(0.0, 0.0, 0.0),
            specific_force_body_mps2=(0.0, 0.0, 9.81), vehicle_time_s=100.0 + i)))
    world._started = True
    return world, transport


def test_each_robot_s_frames_are_rendered_from_its_reported_pose_and_stamped_with_its_instant():
    world, transport = _world("vision")
    try:
        world._publish()
        assert not any("/sense" in key for key in transport.sent)  # cameras instead of synthetic bearings
        frames = {i: decode(transport.sent[f"zf/ext/vehicle/{i}/camera"][-1], CameraMsg) for i in range(3)}
        assert [frames[i].vehicle_time_s for i in range(3)] == [100.0, 101.0, 102.0]
        for i, frame in frames.items():
            rotation = Rotation.from_euler("z", YAWS_DEG[i], degrees=True).as_matrix()
            assert np.allclose(Rotation.from_quat(frame.quaternion_wxyz, scalar_first=True).as_matrix(), rotation,
                               atol=1e-6)
            images = {im.name: np.frombuffer(im.rgb, np.uint8).reshape(im.height_px, im.width_px, 3)
                      for im in frame.images}
            seen = vision_measurements(
                images, {im.name: Intrinsics(*im.intrinsics_px, im.width_px, im.height_px) for im in frame.images},
                {j: marker_colour(j, 3)[:3] for j in range(3) if j != i}, marker_radius_m=0.3,
                marker_offset_body_m=frame.marker_offset_body_m, rotation_world_body=rotation,
                mounts={im.name: CameraMount(im.mount_position_body_m,
                                             np.asarray(im.mount_rotation_body_camera).reshape(3, 3))
                        for im in frame.images})
            assert {m.neighbour for m in seen} == {0, 1, 2} - {i}
            for m in seen:  # the bearing the reports imply, in robot i's body frame
                delta = rotation.T @ (POSITIONS[m.neighbour] - POSITIONS[i])
                expected = delta / np.linalg.norm(delta)
                assert np.degrees(np.arccos(min(1.0, float(expected @ m.bearing_body)))) < 1.5
                assert m.range_m == pytest.approx(np.linalg.norm(delta), rel=0.08)
        # control: a vehicle whose report went stale is out of the volume: no frame of it
        world.reported_wall_s[2] = -np.inf
        before = len(transport.sent["zf/ext/vehicle/2/camera"])
        world._publish()
        assert len(transport.sent["zf/ext/vehicle/2/camera"]) == before
    finally:
        world.scene.close()


def test_without_vision_the_external_world_imports_no_scene_and_measures_bearings():
    world, transport = _world("geometric")
    world._publish()
    assert world.scene is None and not any("/camera" in key for key in transport.sent)
    sense = decode(transport.sent["zf/ext/vehicle/0/sense"][-1], SenseMsg)
    assert {m.neighbour for m in sense.measurements} == {1, 2} and sense.vehicle_time_s == 100.0
