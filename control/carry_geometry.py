"""Collaborative-carrying geometry (thesis eq. 2.16-2.17, 3.1-3.3, 4.1-4.7, 4.17-4.18): pure numpy."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

TWO_PI_OVER_3 = 2.0 * math.pi / 3.0


def gma(theta_rad):
    """R -> (-pi, pi]: get-minimum-angle, thesis eq. 4.6 (applied until in range, so any input is wrapped).

    Works on scalars and arrays; pi stays pi and -pi maps to pi.
    """
    theta = np.asarray(theta_rad, dtype=float)
    wrapped = theta - 2.0 * math.pi * np.floor((theta + math.pi) / (2.0 * math.pi))
    wrapped = np.where(wrapped <= -math.pi, wrapped + 2.0 * math.pi, wrapped)
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def rotation_2d(theta_rad: float) -> np.ndarray:
    """R -> SO(2): the 2x2 rotation R(theta) of thesis eq. 4.4."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[c, -s], [s, c]])


def rotation_z(theta_rad: float) -> np.ndarray:
    """R -> SO(3): rotation about z, R_z(theta) of thesis eq. 3.3 (body -> world)."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ---- omni-wheel base kinematics, thesis eq. 3.1-3.3 ------------------------------------------------------------

def omni_wheel_speeds(v_body: np.ndarray, wheel_radius_arm_m: float) -> np.ndarray:
    """(V_x^m, V_y^m, omega_p) [m/s, m/s, rad/s] -> wheel rim speeds (V_1, V_2, V_3) [m/s], thesis eq. 3.2.

    wheel_radius_arm_m is L, the distance from the base centre to each wheel.
    """
    vx, vy, w = np.asarray(v_body, dtype=float)
    lw = wheel_radius_arm_m * w
    s3 = math.sqrt(3.0)
    return np.array([-vx / 2.0 - s3 * vy / 2.0 + lw, vx + lw, -vx / 2.0 + s3 * vy / 2.0 + lw])


def omni_body_velocity(wheel_speeds_mps: np.ndarray, wheel_radius_arm_m: float) -> np.ndarray:
    """(V_1, V_2, V_3) [m/s] -> body velocity (V_x^m, V_y^m, omega_p), thesis eq. 3.1 (inverse of eq. 3.2)."""
    v1, v2, v3 = np.asarray(wheel_speeds_mps, dtype=float)
    s3 = math.sqrt(3.0)
    return np.array([(2.0 * v2 - v1 - v3) / 3.0, (s3 * v3 - s3 * v1) / 3.0,
                     (v1 + v2 + v3) / (3.0 * wheel_radius_arm_m)])


def body_to_world_velocity(v_body: np.ndarray, theta_rad: float) -> np.ndarray:
    """V^B -> V^W = R_z(theta) V^B, thesis eq. 3.3 (planar: x, y, yaw rate)."""
    return rotation_z(theta_rad) @ np.asarray(v_body, dtype=float)


def world_to_body_velocity(v_world: np.ndarray, theta_rad: float) -> np.ndarray:
    """V^W -> V^B = R_z(theta)^T V^W, the inverse of thesis eq. 3.3."""
    return rotation_z(theta_rad).T @ np.asarray(v_world, dtype=float)


# ---- RK4, thesis eq. 2.16-2.17 -------------------------------------------------------------------------------------

def rk4_step(f: Callable, x, u, dt_s: float):
    """(f, x(k), u(k), dt) -> x(k+1) with a zero-order hold on u, thesis eq. 2.16.

    f(x, u) is the time-invariant right-hand side; works on numpy arrays and on CasADi expressions alike.
    """
    k1 = f(x, u)
    k2 = f(x + k1 * (dt_s / 2.0), u)
    k3 = f(x + k2 * (dt_s / 2.0), u)
    k4 = f(x + k3 * dt_s, u)
    return x + (k1 + 2.0 * k2 + 2.0 * k3 + k4) * (dt_s / 6.0)


def rk4_linear(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, B, dt) -> (A_d, B_d) with x(k+1) = A_d x(k) + B_d u(k): RK4 of x' = Ax + Bu, thesis eq. 2.17.

    The stages are k2 = k1 + dt/2 A k1, k3 = k1 + dt/2 A k2, k4 = k1 + dt A k3 (the thesis' shorthand
    k3 = (I + dt/2 A) k2 drops the k1 term; both agree for the A = 0 integrators used by all three MPCs).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n = a.shape[0]
    k1 = np.hstack([a, b])
    k2 = k1 + 0.5 * dt_s * a @ k1
    k3 = k1 + 0.5 * dt_s * a @ k2
    k4 = k1 + dt_s * a @ k3
    step = (k1 + 2.0 * k2 + 2.0 * k3 + k4) * (dt_s / 6.0)
    return np.eye(n) + step[:, :n], step[:, n:]


# ---- formation pose estimator and fixed geometry, thesis eq. 4.1-4.7 -----------------------------------------------

def vertex_offsets(d_m: float, count: int = 3) -> np.ndarray:
    """d -> a(i) = d [cos(pi/2 + i 2pi/3), sin(pi/2 + i 2pi/3)], i = 0..2, thesis eq. 4.4 (rows; object frame)."""
    angles = math.pi / 2.0 + np.arange(count) * (2.0 * math.pi / count)
    return d_m * np.column_stack([np.cos(angles), np.sin(angles)])


def circumradius_m(side_m: float) -> float:
    """Triangle side L -> vertex distance d = L / sqrt(3), thesis §4.1.2."""
    if not side_m > 0.0:
        raise ValueError(f"side_m must be > 0: got {side_m}")
    return side_m / math.sqrt(3.0)


def formation_pose(p_bases_m: np.ndarray) -> tuple[np.ndarray, float]:
    """(3, 2) base positions -> (p_formation (2,), theta_formation), thesis eq. 4.1-4.2.

    p_formation is the mean of the bases (eq. 4.1). Each base gives theta_i = angle(p_i - p_formation) - pi/2 - i 2pi/3
    (its bearing minus its fixed vertex angle from eq. 4.4), and theta_formation is their mean (eq. 4.2), taken on
    the circle with gma (eq. 4.6) so that bearings either side of +-pi average correctly. (Eq. 4.3's closed form is
    not used: it is not invariant to translating the formation.)
    """
    p = np.asarray(p_bases_m, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"p_bases_m must be (n, 2): got shape {p.shape}")
    centre = p.mean(axis=0)
    rel = p - centre
    n = len(p)
    theta_i = np.arctan2(rel[:, 1], rel[:, 0]) - math.pi / 2.0 - np.arange(n) * (2.0 * math.pi / n)
    offsets = gma(theta_i - theta_i[0])
    return centre, float(gma(theta_i[0] + np.mean(offsets)))


def base_position_targets(p_object_m: np.ndarray, theta_object_rad: float, d_m: float) -> np.ndarray:
    """(p_object (2,), theta_object, d) -> (3, 2) desired base positions p_object + R(theta_object) a(i), eq. 4.4."""
    return np.asarray(p_object_m, dtype=float)[:2] + vertex_offsets(d_m) @ rotation_2d(theta_object_rad).T


def base_heading_targets(p_object_m: np.ndarray, p_bases_m: np.ndarray, theta_bases_rad: np.ndarray) -> np.ndarray:
    """(p_object, (3,2) p_bases, (3,) theta_bases) -> (3,) theta_base^d, thesis eq. 4.5 with the gma wrap of eq. 4.7.

    Each base points at the object; the target is expressed next to the base's current heading (theta_i + gma(...))
    so a tracker never turns the long way round.
    """
    p_object = np.asarray(p_object_m, dtype=float)[:2]
    rel = p_object - np.asarray(p_bases_m, dtype=float)
    bearing = np.arctan2(rel[:, 1], rel[:, 0])
    theta = np.asarray(theta_bases_rad, dtype=float)
    return theta + gma(bearing - theta)


def base_pose_targets(p_object_m, theta_object_rad: float, theta_bases_rad, d_m: float) -> np.ndarray:
    """(p_object, theta_object, (3,) theta_bases, d) -> (3, 3) [x, y, theta]^d per base, eq. 4.4 + 4.5/4.7.

    The heading target is the bearing from the base's *target* vertex to the object (which equals eq. 4.5 once
    the base sits on its vertex), unwrapped next to the current heading as in eq. 4.7.
    """
    targets_xy = base_position_targets(p_object_m, theta_object_rad, d_m)
    theta_d = base_heading_targets(p_object_m, targets_xy, theta_bases_rad)
    return np.column_stack([targets_xy, theta_d])


# ---- grasp matrix, thesis eq. 4.17-4.18 and 4.20 ---------------------------------------------------------------

def grasp_matrix(grasp_points_in_object_m: np.ndarray) -> np.ndarray:
    """(n, 3) grasp points in the object frame -> G (n, 3): the stacked points, as the thesis builds it (§4.2.2)."""
    g = np.asarray(grasp_points_in_object_m, dtype=float)
    if g.ndim != 2 or g.shape[1] != 3:
        raise ValueError(f"grasp points must be (n, 3): got shape {g.shape}")
    return g.copy()


def arm_velocities_world(v_object_mps: np.ndarray, w_object_radps: np.ndarray, grasp_world_m: np.ndarray) -> np.ndarray:
    """(v_object (3,), omega_object (3,), (n,3) G^i in world axes) -> (n, 3) v_arm-i-WF = v + omega x G^i, eq. 4.17."""
    v = np.asarray(v_object_mps, dtype=float)
    w = np.asarray(w_object_radps, dtype=float)
    return v[None, :] + np.cross(w[None, :], np.asarray(grasp_world_m, dtype=float))


def arm_velocities_base(v_arm_world_mps: np.ndarray, theta_bases_rad: np.ndarray) -> np.ndarray:
    """((n,3) v_arm-i-WF, (n,) base headings) -> (n, 3) v_arm-i = R_{Bi-W} v_arm-i-WF in each base frame, eq. 4.18."""
    v = np.asarray(v_arm_world_mps, dtype=float)
    return np.stack([rotation_z(float(t)).T @ v[i] for i, t in enumerate(np.asarray(theta_bases_rad, dtype=float))])


def gripper_yaw_targets(theta_object_rad: float, theta_bases_rad: np.ndarray) -> np.ndarray:
    """(theta_object, (3,) theta_bases) -> (3,) gripper yaw references, thesis eq. 4.20 (+pi for arm 0)."""
    theta = np.asarray(theta_bases_rad, dtype=float)
    offset = np.zeros(len(theta))
    offset[0] = math.pi
    return gma(theta_object_rad - theta + offset)
