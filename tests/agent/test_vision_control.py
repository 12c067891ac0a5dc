"""The vision-specific parts of the loop: lost-contact halt, centre steering, and the IBVR law on measured areas."""

import math

import numpy as np
import pytest

from agent.algorithm import Measurement, Observation
from agent.laws import IbvrLaw
from agent.vision_control import VisualContact

RADIUS_M, FOCAL_PX = 0.15, 134.0


def _seen(j: int, bearing, range_m: float = 2.0) -> Measurement:
    b = np.asarray(bearing, dtype=float) / np.linalg.norm(bearing)
    return Measurement(j, tuple(b), range_m, math.pi * RADIUS_M ** 2 * FOCAL_PX ** 2 / range_m ** 2)


def _ibvr(rows, desired_distance_m: float = 2.0):
    """Robot 0 with neighbour 1 desired `desired_distance_m` ahead, seeing `rows` (world = body: no rotation)."""
    law = IbvrLaw(agent_id=0, neighbours=(1,), desired_positions_m=((0.0, 0.0, 0.0), (desired_distance_m, 0.0, 0.0)),
                  params={"gain": 1.0, "marker_radius_m": RADIUS_M}, dimension=2)
    obs = Observation(0.0, 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), np.eye(3), tuple(rows), {}, FOCAL_PX)
    return np.asarray(law.velocity(obs))


def test_missing_neighbours_are_named_and_steering_turns_toward_where_one_was_lost():
    desired = (1, 2)
    contact = VisualContact(desired, steer=True, max_yaw_rate_rps=1.0)
    rows = [_seen(1, (1.0, 0.2, 0.0)), _seen(2, (1.0, -0.2, 0.0))]
    missing, yaw = contact.update(rows, np.array([m.bearing_world for m in rows]), {1, 2}, np.eye(3))
    assert missing == [] and yaw == pytest.approx(0.0, abs=1e-9)  # centred: no turn
    # neighbour 2 vanishes; 1 is seen straight ahead: the robot halts and turns right, toward where 2 was
    rows = [_seen(1, (1.0, 0.0, 0.0))]
    missing, yaw = contact.update(rows, np.array([m.bearing_world for m in rows]), {1, 2}, np.eye(3))
    assert missing == [2] and yaw < 0.0
    # a dead neighbour (not live) is not required
    assert contact.update(rows, np.array([m.bearing_world for m in rows]), {1}, np.eye(3))[0] == []
    # several cameras around the body: no steering
    assert VisualContact(desired, steer=False, max_yaw_rate_rps=1.0).update(rows, np.array([[1.0, 0, 0]]), {1, 2},
                                                                             np.eye(3)) == ([2], 0.0)


def test_ibvr_moves_toward_a_far_neighbour_and_its_gain_is_the_linearised_one():
    v = _ibvr([_seen(1, (1.0, 0.0, 0.0), range_m=2.05)])
    assert v[0] > 0 and abs(v[1]) < 1e-12
    assert v[0] == pytest.approx(0.05, rel=0.2)  # |u| ~ gain (d - d*) near the desired distance
    assert _ibvr([_seen(1, (1.0, 0.0, 0.0), range_m=1.5)])[0] < 0
