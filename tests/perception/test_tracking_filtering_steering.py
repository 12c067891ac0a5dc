"""IoU tracking (IDs kept, dropped after 3 missed frames), range Kalman, levelling, relative yaw, steering, halt."""

import math

import numpy as np
import pytest

from perception.levelling import (camera_to_body, level_bearings, relative_yaw_from_mutual_bearings,
                                  roll_pitch_from_rotation, yaw_rotation)
from perception.marker_detection import MarkerDetection
from perception.range_filter import RangeFilterParams, RangeKalman
from perception.steering import SteeringParams, centre_steering_yaw_rate, lost_contact_halt
from perception.tracking import IouTracker, box_iou


def _detection(identity: int, x: int, y: int, size: int = 10) -> MarkerDetection:
    return MarkerDetection(identity, np.array([0.0, 0.0, 1.0]), 0.05, 2.0, 2.0, 2.0, (x + size / 2, y + size / 2),
                           (size, size), 0.0, (x, y, x + size, y + size), size * size, 1.0, 1, False)


def test_box_iou():
    assert box_iou((0, 0, 10, 10), (0, 0, 10, 10)) == 1.0
    assert box_iou((0, 0, 10, 10), (5, 0, 15, 10)) == pytest.approx(50 / 150)
    assert box_iou((0, 0, 10, 10), (20, 20, 30, 30)) == 0.0


def test_crossing_markers_keep_their_ids_and_a_track_dies_after_three_missed_frames():
    tracker = IouTracker()
    ids = {}
    for step in range(30):
        # Two colours cross each other in the image: IoU alone would swap them, colour identity does not.
        detections = [_detection(1, 10 + 4 * step, 50), _detection(2, 130 - 4 * step, 52)]
        for track in tracker.update(detections):
            ids.setdefault(track.identity, set()).add(track.track_id)
    assert ids == {1: {0}, 2: {1}}
    for _ in range(2):
        tracker.update([_detection(2, 10, 52)])
    assert tracker.track_of(1) is not None  # two misses: still alive
    tracker.update([_detection(2, 10, 52)])
    assert tracker.track_of(1) is None  # the third miss deletes it
    (track,) = [t for t in tracker.update([_detection(1, 120, 50), _detection(2, 10, 52)]) if t.identity == 1]
    assert track.track_id == 2  # re-appearing gets a new id


def test_range_kalman_smooths_noise_and_q_r_are_configurable():
    rng = np.random.default_rng(0)
    truth = 3.0 + 0.2 * np.arange(100) * 0.1
    measured = truth * (1 + rng.normal(0, 0.03, 100))
    kalman = RangeKalman(RangeFilterParams(process_noise_m2ps3=0.05, measurement_std_rel=0.03))
    smoothed = []
    for z in measured:
        kalman.predict(0.1)
        smoothed.append(kalman.update(z))
    raw_error = np.abs(measured[20:] - truth[20:]).mean()
    assert np.abs(np.array(smoothed[20:]) - truth[20:]).mean() < 0.6 * raw_error
    clean = RangeKalman()
    for z in truth:
        clean.predict(0.1)
        clean.update(z)
    assert clean.range_rate_mps == pytest.approx(0.2, abs=1e-3)
    assert math.isfinite(kalman.update(math.nan))
    with pytest.raises(ValueError, match="process_noise"):
        RangeFilterParams(process_noise_m2ps3=-1.0)


def _rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return yaw_rotation(yaw) @ ry @ rx


def test_levelling_removes_roll_and_pitch():
    rotation = _rotation(0.2, -0.15, 1.1)
    roll, pitch = roll_pitch_from_rotation(rotation)
    assert (roll, pitch) == pytest.approx((0.2, -0.15))
    world_bearing = np.array([0.6, 0.7, 0.3])
    world_bearing /= np.linalg.norm(world_bearing)
    body = rotation.T @ world_bearing
    levelled = level_bearings(body, roll, pitch)[0]
    assert levelled == pytest.approx(yaw_rotation(1.1).T @ world_bearing)
    assert camera_to_body(np.array([0.0, 0.0, 1.0]))[0] == pytest.approx([1.0, 0.0, 0.0])


def test_relative_yaw_from_mutual_bearings_fig_6():
    p1, p2 = np.array([0.0, 0.0, 1.0]), np.array([3.0, 2.0, 1.4])
    yaw1, yaw2 = 0.4, -2.1
    b12 = yaw_rotation(yaw1).T @ (p2 - p1)
    b21 = yaw_rotation(yaw2).T @ (p1 - p2)
    psi21 = relative_yaw_from_mutual_bearings(b12, b21)
    assert math.cos(psi21 - (yaw2 - yaw1)) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="vertical"):
        relative_yaw_from_mutual_bearings(np.array([0, 0, 1.0]), b21)


def test_centre_steering_and_lost_contact_halt():
    params = SteeringParams(gain_per_s=2.0, max_yaw_rate_rps=0.5)
    left = np.array([[1.0, 0.3, 0.0], [1.0, 0.1, 0.0]])
    assert centre_steering_yaw_rate(left, SteeringParams(gain_per_s=1.0)) > 0.0
    assert centre_steering_yaw_rate(left * [1.0, -1.0, 1.0], SteeringParams()) < 0.0
    assert centre_steering_yaw_rate(np.array([[0.0, 1.0, 0.0]]), params) == 0.5
    assert centre_steering_yaw_rate(np.zeros((0, 3)), params) == 0.0
    assert lost_contact_halt({1, 2}, {1}) is True
    assert lost_contact_halt({1, 2}, {1, 2, 5}) is False
    with pytest.raises(ValueError, match="gain_per_s"):
        SteeringParams(gain_per_s=0.0)
