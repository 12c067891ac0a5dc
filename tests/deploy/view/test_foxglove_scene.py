"""The recorder's foxglove.* channels without processes: transforms and scene from truth at 10 Hz, from vehicle states
without truth, camera frames as JPEG; every message valid against Foxglove's published schemas, and a malformed one
not."""

import base64
import math

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from deploy.view.foxglove_scene import RED_AT_DEG, SceneSpec
from deploy.run.recorder import Recorder
from tests.deploy.view.foxglove_check import foxglove_messages, published_errors
from transport.messages import (CameraImage, CameraMsg, ClockTick, TruthMsg, VehicleBatchMsg, VehicleStateMsg,
                                encode)

PREFIX = "zf/unit"
DESIRED = np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [1.0, math.sqrt(3.0), 1.0]])  # a triangle, 2 m sides
COLOURS = ((1.0, 0.0, 0.0, 1.0), (0.0, 1.0, 0.0, 1.0), (0.0, 0.0, 1.0, 1.0))
SPEC = SceneSpec(prefix=PREFIX, edges=((0, 1), (0, 2), (1, 2)), desired_m=DESIRED, colours=COLOURS,
                 robot_diameter_m=0.2, up_to_yaw=False)
YAW_90 = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))  # wxyz: 90 deg about +z


def _truth(step: int, positions) -> TruthMsg:
    n = len(positions)
    return TruthMsg(step=step, time_s=0.05 * step, positions_m=[tuple(p) for p in np.asarray(positions).tolist()],
                    velocities_world_mps=[(0.0, 0.0, 0.0)] * n, quaternions_wxyz=[YAW_90] * n, holding=[False] * n,
                    target_m=[0.5, 0.5])


def _record_truths(path, positions_of_step, steps: int = 30) -> None:
    """Lockstep: clock and truth every 0.05 s for `steps` steps (1.5 s at 30: a timestamp's sec and nsec both count)."""
    recorder = Recorder(path, lockstep=True, scene=SPEC)
    for step in range(steps):
        recorder.record(f"{PREFIX}/world/clock", encode(ClockTick(step=step, time_s=0.05 * step, dt_s=0.05)), 0.0)
        recorder.record(f"{PREFIX}/world/truth", encode(_truth(step, positions_of_step(step))), 0.0)
    recorder.close()


def _moving(step: int) -> np.ndarray:
    return 3.0 * DESIRED + [0.1 * step, 0.0, 0.0]  # the formation at thrice its size, moving along +x


def test_truth_becomes_transforms_and_a_scene_at_10_hz_that_validate_against_the_published_schemas(tmp_path):
    _record_truths(tmp_path / "log.mcap", _moving)
    channels = foxglove_messages(tmp_path / "log.mcap")  # every message validated on the way
    transforms, scenes = channels[f"{PREFIX}/foxglove/transforms"], channels[f"{PREFIX}/foxglove/scene"]
    steps = list(range(0, 30, 2))  # 30 truths at 20 Hz, kept at 10 Hz
    assert [t for t, _ in transforms] == [t for t, _ in scenes] == [50_000_000 * k for k in steps]
    for k, (log_ns, message) in zip(steps, transforms):
        assert [t["child_frame_id"] for t in message["transforms"]] == ["robot_0", "robot_1", "robot_2"]
        assert {t["parent_frame_id"] for t in message["transforms"]} == {"world"}
        stamp = message["transforms"][0]["timestamp"]
        assert stamp["sec"] * 1_000_000_000 + stamp["nsec"] == log_ns
        translations = [[t["translation"][c] for c in "xyz"] for t in message["transforms"]]
        np.testing.assert_allclose(translations, _moving(k), atol=1e-4)
        rotation = message["transforms"][0]["rotation"]
        assert [rotation[c] for c in "xyzw"] == pytest.approx([0.0, 0.0, YAW_90[3], YAW_90[0]], abs=1e-6)
    entities = {e["id"]: e for e in scenes[-1][1]["entities"]}
    assert sorted(entities) == ["edges", "formation", "robot_0", "robot_1", "robot_2", "target"]
    robot = entities["robot_1"]
    assert robot["frame_id"] == "world" and robot["spheres"][0]["color"] == {"r": 0.0, "g": 1.0, "b": 0.0, "a": 1.0}
    assert [robot["spheres"][0]["pose"]["position"][c] for c in "xyz"] == pytest.approx(_moving(28)[1], abs=1e-4)
    # at the formation (scaled): every edge green; the ghost is the desired formation scaled onto the robots
    lines = entities["edges"]["lines"][0]
    assert len(lines["points"]) == 6 and {(c["r"], c["g"]) for c in lines["colors"]} == {(0.0, 1.0)}
    ghost = [[s["pose"]["position"][c] for c in "xyz"] for s in entities["formation"]["spheres"]]
    np.testing.assert_allclose(ghost, _moving(28), atol=1e-4)
    assert [entities["target"]["spheres"][0]["pose"]["position"][c] for c in "xyz"] == [0.5, 0.5, 0.0]


def test_an_edge_is_coloured_by_its_bearing_error(tmp_path):
    def bent(step):  # robot 2 moved off the formation: edges 0-2 and 1-2 err by 12.7 and 17 deg, 0-1 not
        return DESIRED + [[0, 0, 0], [0, 0, 0], [0.6, 0.0, 0.0]]
    _record_truths(tmp_path / "log.mcap", bent, steps=1)
    scene = foxglove_messages(tmp_path / "log.mcap")[f"{PREFIX}/foxglove/scene"][0][1]
    edges = next(e for e in scene["entities"] if e["id"] == "edges")
    errors = {m["key"]: float(m["value"].split()[0]) for m in edges["metadata"]}
    assert errors["0-1"] == pytest.approx(0.0, abs=1e-6) and errors["0-2"] > RED_AT_DEG and errors["1-2"] > 5.0
    colours = edges["lines"][0]["colors"]
    assert (colours[0]["r"], colours[0]["g"]) == (0.0, 1.0)  # edge 0-1: green
    assert (colours[2]["r"], colours[2]["g"]) == (1.0, 0.0)  # edge 0-2: past RED_AT_DEG, red


def test_without_truth_the_transforms_come_from_vehicle_states(tmp_path):
    recorder = Recorder(tmp_path / "log.mcap", lockstep=True, scene=SPEC)
    for step in range(14):  # 0.65 s: states stand in for truth from 0.5 s on
        t = 0.05 * step
        states = [VehicleStateMsg(agent=i, step=step, time_s=t, position_m=tuple((DESIRED[i] + [t, 0, 0]).tolist()),
                                  velocity_world_mps=(1.0, 0.0, 0.0), quaternion_wxyz=(1.0, 0.0, 0.0, 0.0),
                                  angular_velocity_body_rps=(0.0, 0.0, 0.0), specific_force_body_mps2=(0.0, 0.0, 9.81))
                  for i in range(3)]
        recorder.record(f"{PREFIX}/world/clock", encode(ClockTick(step=step, time_s=t, dt_s=0.05)), 0.0)
        recorder.record(f"{PREFIX}/vehicle/0/state", encode(states[0]), 0.0)
        recorder.record(f"{PREFIX}/batch/1-2/state", encode(VehicleBatchMsg(first=1, last=2, step=step, time_s=t,
                                                                            states=states[1:])), 0.0)
    recorder.close()
    transforms = foxglove_messages(tmp_path / "log.mcap")[f"{PREFIX}/foxglove/transforms"]
    # at 0.5 s and 0.6 s (10 Hz), each sent on the first state at or past its time: agent 0's of that step, the
    # others' of the step before
    assert [t for t, _ in transforms] == [500_000_000, 600_000_000]
    last = transforms[-1][1]["transforms"]
    assert [t["child_frame_id"] for t in last] == ["robot_0", "robot_1", "robot_2"]
    assert [last[0]["translation"][c] for c in "xyz"] == pytest.approx(DESIRED[0] + [0.6, 0, 0], abs=1e-4)
    assert [last[2]["translation"][c] for c in "xyz"] == pytest.approx(DESIRED[2] + [0.55, 0, 0], abs=1e-4)


def test_a_camera_frame_becomes_a_jpeg_with_its_calibration_and_mount(tmp_path):
    rgb = np.zeros((48, 64, 3), dtype=np.uint8)
    rgb[:, :32] = (255, 0, 0)  # left half red, right half blue (RGB)
    rgb[:, 32:] = (0, 0, 255)
    rotation_body_camera = (0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0)  # camera z (optical axis) = body x
    image = CameraImage(name="front", width_px=64, height_px=48, intrinsics_px=(50.0, 50.0, 32.0, 24.0),
                        mount_position_body_m=(0.1, 0.0, 0.0), mount_rotation_body_camera=rotation_body_camera,
                        rgb=rgb.tobytes())
    recorder = Recorder(tmp_path / "log.mcap", lockstep=True, scene=SPEC)
    recorder.record(f"{PREFIX}/vehicle/1/camera", encode(CameraMsg(
        agent=1, step=3, time_s=0.15, quaternion_wxyz=(1.0, 0.0, 0.0, 0.0), marker_offset_body_m=(0.0, 0.0, 0.0),
        images=[image])), 0.0)
    recorder.close()
    channels = foxglove_messages(tmp_path / "log.mcap")
    (_, compressed), = channels[f"{PREFIX}/foxglove/camera/1/front"]
    assert compressed["format"] == "jpeg" and compressed["frame_id"] == "robot_1/front"
    assert compressed["timestamp"] == {"sec": 0, "nsec": 150_000_000}
    decoded = cv2.cvtColor(cv2.imdecode(np.frombuffer(base64.b64decode(compressed["data"]), np.uint8),
                                        cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert decoded.shape == (48, 64, 3) and np.abs(decoded.astype(int) - rgb).mean() < 10  # JPEG: close, not equal
    (_, calibration), = channels[f"{PREFIX}/foxglove/camera/1/front/calibration"]
    assert calibration["K"] == [50.0, 0.0, 32.0, 0.0, 50.0, 24.0, 0.0, 0.0, 1.0] and calibration["width"] == 64
    (_, mount), = channels[f"{PREFIX}/foxglove/camera_transforms"]
    (transform,) = mount["transforms"]
    assert (transform["parent_frame_id"], transform["child_frame_id"]) == ("robot_1", "robot_1/front")
    mount_rotation = Rotation.from_quat([transform["rotation"][c] for c in "xyzw"])  # child (camera) -> parent (body)
    np.testing.assert_allclose(mount_rotation.apply([[0, 0, 1], [1, 0, 0]]), [[1, 0, 0], [0, -1, 0]], atol=1e-6)
    assert [transform["translation"][c] for c in "xyz"] == [0.1, 0.0, 0.0]


def test_the_published_schemas_refuse_a_malformed_message(tmp_path):
    """The control experiment: what the checks read would let through if they checked nothing."""
    _record_truths(tmp_path / "log.mcap", _moving, steps=1)
    channels = foxglove_messages(tmp_path / "log.mcap")
    transforms = channels[f"{PREFIX}/foxglove/transforms"][0][1]
    scene = channels[f"{PREFIX}/foxglove/scene"][0][1]
    assert not published_errors("FrameTransforms", transforms) and not published_errors("SceneUpdate", scene)
    bad_stamp = {"transforms": [dict(transforms["transforms"][0], timestamp={"sec": 0, "nsec": 1_000_000_000})]}
    assert published_errors("FrameTransforms", bad_stamp)  # nsec beyond 999999999
    as_tuple = {"transforms": [dict(transforms["transforms"][0], translation=[1.0, 2.0, 3.0])]}
    assert published_errors("FrameTransforms", as_tuple)  # a Vector3 is {x, y, z}
    entity = dict(scene["entities"][0])
    del entity["frame_locked"]
    assert published_errors("SceneUpdate", {"deletions": [], "entities": [entity]})  # a required field missing
    nan_sphere = dict(scene["entities"][0], spheres=[dict(scene["entities"][0]["spheres"][0], size=None)])
    assert published_errors("SceneUpdate", {"deletions": [], "entities": [nan_sphere]})
    edges = next(e for e in scene["entities"] if e["id"] == "edges")
    bad_line = dict(edges, lines=[dict(edges["lines"][0], type=7)])  # LINE_STRIP 0, LOOP 1, LIST 2 only
    assert published_errors("SceneUpdate", {"deletions": [], "entities": [bad_line]})
    misspelt = dict(scene["entities"][0], spheres=[dict(scene["entities"][0]["spheres"][0], colour={})])
    assert published_errors("SceneUpdate", {"deletions": [], "entities": [misspelt]}) == [
        "/entities/0/spheres/0/colour is not a field of foxglove.SpherePrimitive"]  # an extra field, which the
    # published schema lets through: checked by the test's own walk over its properties


@pytest.mark.parametrize("up_to_yaw", [True, False])
def test_without_a_common_frame_the_ghost_and_the_edge_errors_are_taken_up_to_one_yaw(tmp_path, up_to_yaw):
    """estimation.frame = "local": the formation turned 90 deg about +z is reached; with a shared frame it is not."""
    turned = 2.0 * DESIRED @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).T + [5.0, 0.0, 0.0]
    recorder = Recorder(tmp_path / "log.mcap", lockstep=True,
                        scene=SceneSpec(**{**SPEC.__dict__, "up_to_yaw": up_to_yaw}))
    recorder.record(f"{PREFIX}/world/truth", encode(_truth(0, turned)), 0.0)
    recorder.close()
    scene = foxglove_messages(tmp_path / "log.mcap")[f"{PREFIX}/foxglove/scene"][0][1]
    entities = {e["id"]: e for e in scene["entities"]}
    ghost = [[s["pose"]["position"][c] for c in "xyz"] for s in entities["formation"]["spheres"]]
    errors = [float(m["value"].split()[0]) for m in entities["edges"]["metadata"]]
    if up_to_yaw:
        np.testing.assert_allclose(ghost, turned, atol=1e-4)
        assert max(errors) < 1e-3
    else:
        assert np.abs(np.asarray(ghost) - turned).max() > 1.0 and min(errors) == pytest.approx(90.0, abs=1e-3)
