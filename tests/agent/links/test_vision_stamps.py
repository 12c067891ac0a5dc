"""The vision link over MAVLink and with a [target]: a frame stamped on the autopilot's clock is read with the
attitude the autopilot reported for that instant; the target's black sphere is found in the frame (bearing, range)."""

import math
import os
from typing import NamedTuple

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from agent.links import open_sensing
from perception.vision_pipeline import vision_measurements
from sim.cameras import CameraRig
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec
from sim.world_config import marker_colour
from transport.messages import CameraImage, CameraMsg, Counters, encode

from tests.agent.conftest import link_context

COUNT = 3
RADIUS_M = 0.15
TARGET_RADIUS_M = 0.25
TARGET_M = np.array([5.0, 0.8, 1.0])


class _Item(NamedTuple):
    key: str
    payload: bytes
    received_monotonic_s: float = 0.0


class _Inbox:
    def __init__(self) -> None:
        self.items: list[_Item] = []

    def drain(self) -> list[_Item]:
        items, self.items = self.items, []
        return items


class _Publisher:
    def put(self, payload: bytes) -> None:
        pass


class _Transport:
    """What the vision link asks of a transport: an inbox per key it listens on, publishers."""

    def __init__(self) -> None:
        self.inboxes: dict[str, _Inbox] = {}

    def poll(self, key: str, maxlen: int) -> _Inbox:
        return self.inboxes.setdefault(key, _Inbox())

    def publisher(self, key: str) -> _Publisher:
        return _Publisher()


class _Autopilot:
    """A vehicle link's attitude history: one attitude for one instant of its clock."""

    def __init__(self, time_s: float, rotation: np.ndarray) -> None:
        self.time_s, self.rotation, self.asked = time_s, rotation, []

    def attitude_at(self, vehicle_time_s: float):
        self.asked.append(vehicle_time_s)
        return self.rotation if abs(vehicle_time_s - self.time_s) < 1e-9 else None


@pytest.fixture(scope="module")
def scene():
    """Observer 1 at (0, 0, 1) looking along +x; neighbours 0 and 2 and the target's sphere in front of it."""
    positions = [(3.0, 1.0, 1.0), (0.0, 0.0, 1.0), (4.0, -1.5, 1.0)]
    spec = WorldSpec(tuple(VehicleSpec(i, "point", p, marker_colour(i, COUNT), RADIUS_M) for i, p in enumerate(positions)),
                     camera_fov_deg=75.0, target_marker_radius_m=TARGET_RADIUS_M, target_marker_height_m=TARGET_M[2])
    world = PhysicsWorld(spec)
    world.move_target(*TARGET_M[:2])
    with CameraRig(world) as rig:
        frame, mount = rig.render(1), rig.camera_mount(1)
    k = frame.intrinsics
    image = CameraImage(name="front", width_px=k.width_px, height_px=k.height_px,
                        intrinsics_px=(k.fx_px, k.fy_px, k.cx_px, k.cy_px),
                        mount_position_body_m=tuple(float(v) for v in mount.position_body_m),
                        mount_rotation_body_camera=tuple(float(v) for v in np.asarray(mount.rotation_body_camera).ravel()),
                        rgb=frame.image.tobytes())
    offset = tuple(float(v) for v in world.marker_offsets_body_m[0])
    truth = world.positions_m()
    world.close()
    return image, offset, truth, frame, mount


def _sensing(vehicle=None, target_radius_m: float = TARGET_RADIUS_M):
    transport, counters = _Transport(), Counters()
    colours = tuple(marker_colour(j, COUNT)[:3] for j in range(COUNT))
    ctx = link_context(transport, 1, COUNT, counters=counters, swarm="stamps", sensing="vision",
                       marker_colours=colours, marker_radius_m=RADIUS_M, target_marker_radius_m=target_radius_m)
    ctx.vehicle = vehicle
    sensing = open_sensing("vision", ctx)

    def feed(msg: CameraMsg):
        transport.inboxes["zf/stamps/vehicle/1/camera"].items.append(_Item("camera", encode(msg)))
        sensing.poll()
        return sensing.latest()
    return feed, counters


def _frame(scene, **fields) -> CameraMsg:
    image, offset, *_ = scene
    fields = {"step": 4, **fields}
    return CameraMsg(agent=1, time_s=0.05 * fields["step"], quaternion_wxyz=(1.0, 0.0, 0.0, 0.0),
                     marker_offset_body_m=offset, images=[image], **fields)


def test_a_frame_stamped_on_the_autopilot_clock_is_read_with_that_instant_s_attitude(scene):
    image, offset, truth, frame, mount = scene
    tilted = Rotation.from_euler("xyz", [25.0, -15.0, 0.0], degrees=True).as_matrix()
    autopilot = _Autopilot(12.345, tilted)
    feed, counters = _sensing(autopilot)
    reading = feed(_frame(scene, vehicle_time_s=12.345))
    assert counters.rejected + counters.decode_errors == 0 and autopilot.asked == [12.345]
    assert reading.vehicle_time_s == 12.345  # the agent's state pairing takes the attitude of this instant too

    def bearings(rotation):
        rows = vision_measurements({"front": frame.image}, {"front": frame.intrinsics},
                                   {j: marker_colour(j, COUNT)[:3] for j in (0, 2)}, marker_radius_m=RADIUS_M,
                                   marker_offset_body_m=offset, mounts={"front": mount}, rotation_world_body=rotation)
        return {m.neighbour: m.bearing_body for m in rows}
    with_autopilot, with_frame = bearings(tilted), bearings(np.eye(3))
    for m in reading.measurements:  # the lever arm is removed with the autopilot's attitude, not the frame's
        assert np.allclose(m.bearing_body, with_autopilot[m.neighbour], atol=1e-3)
        assert not np.allclose(m.bearing_body, with_frame[m.neighbour], atol=1e-3)  # control: they differ
    # unstamped (a simulated vehicle over Zenoh), or an instant the autopilot cannot say: the frame's own attitude
    for stamp in (-1.0, 99.0):
        reading = feed(_frame(scene, vehicle_time_s=stamp, step=5))
        for m in reading.measurements:
            assert np.allclose(m.bearing_body, with_frame[m.neighbour], atol=1e-3)


def test_the_target_sphere_is_found_in_the_frame_as_a_body_bearing_and_range(scene):
    _, _, truth, _, _ = scene
    feed, _ = _sensing()
    reading = feed(_frame(scene, target_k=7))
    delta = TARGET_M - truth[1]
    expected = delta / np.linalg.norm(delta)
    assert reading.target_k == 7 and len(reading.target_bearing_body) == 3
    error_deg = math.degrees(math.acos(min(1.0, float(np.dot(reading.target_bearing_body, expected)))))
    assert error_deg < 0.5 and reading.target_range_m == pytest.approx(np.linalg.norm(delta), rel=0.03)
    assert {m.neighbour for m in reading.measurements} == {0, 2}  # the black sphere is no neighbour
    # a frame of no target iteration carries no target; a robot not told of a target does not look for one
    assert feed(_frame(scene, target_k=-1, step=5)).target_k == -1
    feed, _ = _sensing(target_radius_m=0.0)
    reading = feed(_frame(scene, target_k=7))
    assert reading.target_k == 7 and reading.target_bearing_body == () and math.isnan(reading.target_range_m)


def test_a_frame_without_the_sphere_in_view_has_the_iteration_but_no_target(scene):
    image, offset, truth, frame, mount = scene
    # the same frame with the sphere painted over by the sky colour of its surroundings: nothing dark and round left
    rgb = frame.image.copy()
    dark = rgb.max(axis=2) < 40
    rgb[dark] = rgb[~dark].mean(axis=0).astype(np.uint8)
    feed, _ = _sensing()
    blank = CameraMsg(agent=1, step=4, time_s=0.2, quaternion_wxyz=(1.0, 0.0, 0.0, 0.0), marker_offset_body_m=offset,
                      images=[CameraImage(name=image.name, width_px=image.width_px, height_px=image.height_px,
                                          intrinsics_px=image.intrinsics_px,
                                          mount_position_body_m=image.mount_position_body_m,
                                          mount_rotation_body_camera=image.mount_rotation_body_camera,
                                          rgb=rgb.tobytes())], target_k=3)
    reading = feed(blank)
    assert reading.target_k == 3 and reading.target_bearing_body == ()
