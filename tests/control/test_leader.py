"""Tests for control.leader."""

import numpy as np
import pytest

from control.leader import leader_pose_velocity, leader_velocity


def test_leader_follows_command_and_2d_drops_z():
    np.testing.assert_allclose(leader_velocity([0.1, 0.2, 0.3], 3), [0.1, 0.2, 0.3])
    np.testing.assert_allclose(leader_velocity([0.1, 0.2, 0.3], 2), [0.1, 0.2, 0.0])
    np.testing.assert_allclose(leader_velocity([0.1, 0.2], 3), [0.1, 0.2, 0.0])
    np.testing.assert_array_equal(leader_velocity([np.nan, 0.0, 0.0], 3), np.zeros(3))


def test_pose_leader_moves_toward_target():
    np.testing.assert_allclose(leader_pose_velocity(np.zeros(3), np.array([1.0, 0, 2]), 0.5, 3), [0.5, 0, 1.0])
    with pytest.raises(ValueError, match="gain must be > 0"):
        leader_pose_velocity(np.zeros(3), np.zeros(3), 0.0, 3)
    with pytest.raises(ValueError, match="dimension"):
        leader_velocity([0, 0, 0], 1)
