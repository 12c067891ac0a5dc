"""The target's relative measurement placed with the robot's own estimates (agent/target_placement.py): robots in
different odometry frames put it in one place once their rotations and positions are those of one common frame,
and in different places with their odometry's own (the control)."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from agent.algorithm import Observation, TargetMeasurement
from agent.plugins import make_estimators
from agent.target_placement import TargetPlacement
from agent.target_tracking import TargetConsensus

from tests.agent.conftest import agent_config

TARGET_WORLD = np.array([4.0, -1.0, 2.0])
ROBOTS = [  # world position, world yaw of the body, odometry frame (yaw, origin) in the world
    (np.array([0.0, 0.0, 2.0]), 0.3, (1.2, np.array([2.0, 1.0, 0.0]))),
    (np.array([1.5, 2.5, 1.8]), -2.0, (-2.5, np.array([-3.0, 0.5, 0.0]))),
]


def _rz(yaw: float) -> np.ndarray:
    return Rotation.from_euler("z", yaw).as_matrix()


def _observation(position, attitude) -> Observation:
    return Observation(0.0, 0, tuple(position), (0.0, 0.0, 0.0), attitude, (), {})


def _measured(position, yaw):
    """What robot measures of the target: a unit bearing in its (tilted) body frame and the range."""
    attitude = _rz(yaw) @ Rotation.from_euler("xy", [0.1, -0.05]).as_matrix()
    offset = attitude.T @ (TARGET_WORLD - position)
    return attitude, tuple(offset / np.linalg.norm(offset)), float(np.linalg.norm(offset))


def _placed(obs, bearing, range_m):
    stage = TargetPlacement(agent_id=0, neighbours=(), desired_positions_m=np.zeros((1, 3)), params={}, dimension=3)
    out = stage.estimate(obs.replace(target=TargetMeasurement(5, None, bearing, range_m)))
    assert out.target.iteration == 5
    return np.array(out.target.position_m)


def test_robots_in_their_own_frames_place_the_target_in_one_common_frame():
    common_yaw, common_origin = 0.7, np.array([10.0, -4.0, 0.0])  # the common frame in the world: nobody knows it
    in_common, in_odometry = [], []
    for position, yaw, (odo_yaw, odo_origin) in ROBOTS:
        attitude, bearing, range_m = _measured(position, yaw)
        # what the estimators give once converged: attitude and position in the common frame
        to_common = _rz(common_yaw).T
        in_common.append(_placed(_observation(to_common @ (position - common_origin), to_common @ attitude),
                                 bearing, range_m))
        # the odometry's own (frame = local, no estimator): its yaw and origin
        to_odometry = _rz(odo_yaw).T
        in_odometry.append(_placed(_observation(to_odometry @ (position - odo_origin), to_odometry @ attitude),
                                   bearing, range_m))
    assert in_common[0] == pytest.approx(in_common[1], abs=1e-9)
    assert in_common[0] == pytest.approx(_rz(common_yaw).T @ (TARGET_WORLD - common_origin), abs=1e-9)
    assert np.linalg.norm(in_odometry[0] - in_odometry[1]) > 1.0  # control: one place per robot


def test_the_world_frame_placement_is_the_world_measurement_and_nothing_seen_stays_unplaced():
    position, yaw, _ = ROBOTS[1]
    attitude, bearing, range_m = _measured(position, yaw)
    assert _placed(_observation(position, attitude), bearing, range_m) == pytest.approx(TARGET_WORLD, abs=1e-9)
    stage = TargetPlacement(agent_id=0, neighbours=(), desired_positions_m=np.zeros((1, 3)), params={}, dimension=3)
    unseen = _observation(position, attitude).replace(target=TargetMeasurement(6, None, (), math.nan))
    assert stage.estimate(unseen).target.position_m is None


def test_placement_runs_after_the_rotation_and_position_estimators_and_before_the_filter():
    config = agent_config(0, 3, rotation="consensus", position="bearing", target="kcf")
    names = [type(e).__name__ for e in make_estimators(config)]
    assert names.index("RotationConsensus") < names.index("BearingLocalization") < names.index("TargetPlacement")
    assert names.index("TargetPlacement") + 1 == names.index("TargetConsensus")
    assert isinstance(make_estimators(config)[names.index("TargetConsensus")], TargetConsensus)
