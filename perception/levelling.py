"""IMU attitude compensation and relative yaw from mutual bearings (Tron, "Rotation Estimation from Bearings and IMU")."""

from __future__ import annotations

import math

import numpy as np

from control.camera_model import ROTATION_BODY_CAMERA


def roll_pitch_from_rotation(rotation_world_body: np.ndarray) -> tuple[float, float]:
    """(roll, pitch) in rad of R = Rz(yaw) Ry(pitch) Rx(roll), the part of the attitude gravity makes observable."""
    r = np.asarray(rotation_world_body, dtype=float)
    pitch = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    roll = math.atan2(r[2, 1], r[2, 2])
    return roll, pitch


def levelling_rotation(roll_rad: float, pitch_rad: float) -> np.ndarray:
    """R_level_body = Ry(pitch) Rx(roll): body vectors into the yaw-only frame whose z axis is up (against gravity)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return ry @ rx


def level_bearings(bearings_body: np.ndarray, roll_rad: float, pitch_rad: float) -> np.ndarray:
    """(M, 3) body-frame bearings -> bearing_levelled = Ry(pitch) Rx(roll) b (Tron, "IMU attitude compensation").

    The levelled frame shares the body's yaw but its third axis is parallel to gravity, so levelled bearings of
    different robots differ only by a rotation about z.
    """
    return np.asarray(bearings_body, dtype=float).reshape(-1, 3) @ levelling_rotation(roll_rad, pitch_rad).T


def camera_to_body(bearings_in_camera: np.ndarray, rotation_body_camera: np.ndarray = ROTATION_BODY_CAMERA) -> np.ndarray:
    """(M, 3) camera-frame (x right, y down, z forward) directions -> body frame (x forward, y left, z up)."""
    return np.asarray(bearings_in_camera, dtype=float).reshape(-1, 3) @ np.asarray(rotation_body_camera).T


def planar_angle_rad(bearing_levelled: np.ndarray) -> float:
    """theta = atan2(b_y, b_x) of a levelled bearing projected onto the level plane."""
    b = np.asarray(bearing_levelled, dtype=float).reshape(3)
    if math.hypot(b[0], b[1]) < 1e-9:
        raise ValueError("bearing is vertical: its level-plane angle is undefined (robots directly above each other)")
    return math.atan2(b[1], b[0])


def relative_yaw_from_mutual_bearings(bearing_12_levelled: np.ndarray, bearing_21_levelled: np.ndarray) -> float:
    """psi_21 = theta_12 + pi - theta_21, wrapped to (-pi, pi]: Tron Fig. 6.

    theta_12 is the level-plane angle of robot 2 seen by robot 1 (in 1's levelled frame), theta_21 that of robot 1
    seen by robot 2; psi_21 is robot 2's yaw in robot 1's frame, so R_12 = Rz(psi_21) maps 2's levelled frame to 1's.
    """
    psi = planar_angle_rad(bearing_12_levelled) + math.pi - planar_angle_rad(bearing_21_levelled)
    return math.atan2(math.sin(psi), math.cos(psi))


def yaw_rotation(yaw_rad: float) -> np.ndarray:
    """Rz(yaw) as a 3x3 matrix."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
