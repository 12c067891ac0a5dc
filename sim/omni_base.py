"""A three-omni-wheel holonomic base with a three-prismatic-joint arm and gripper, as MJCF, plus its wheel drive."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from control.carry_geometry import body_to_world_velocity, omni_body_velocity, omni_wheel_speeds


def _v(values) -> str:
    return " ".join(repr(float(v)) for v in values)


@dataclass(frozen=True)
class OmniBaseParams:
    """Base and arm: sizes [m], masses [kg], wheel limits, drive and servo gains (SI)."""

    base_radius_m: float = 0.22
    base_height_m: float = 0.25
    base_mass_kg: float = 20.0
    wheel_distance_m: float = 0.18          # L of thesis eq. 3.1-3.2
    wheel_speed_max_mps: float = 0.6
    drive_gain_ns_per_m: float = 20000.0     # velocity actuator kv on the planar joints
    drive_yaw_gain_nms_per_rad: float = 4000.0
    arm_link_mass_kg: float = 0.4
    arm_kp_n_per_m: float = 3000.0
    arm_kv_ns_per_m: float = 150.0
    arm_travel_m: float = 0.15               # +- travel of every prismatic joint about its home
    arm_force_max_n: float = 150.0

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not value > 0:
                raise ValueError(f"{name} must be > 0: got {value}")


def omni_base_mjcf(index: int, xy_m: np.ndarray, yaw_rad: float, ee_home_in_base_m: np.ndarray,
                   params: OmniBaseParams) -> tuple[str, str]:
    """(index, base pose, EE home in base frame) -> (body XML, actuator XML) for one mobile manipulator.

    The model is defined at the grasp configuration: each joint's ref makes qpos read absolute values (world x, y,
    yaw for the base; EE x, y, z in the base frame for the arm), so connect anchors are satisfied at qpos0.
    Planar slides carry world axes expressed in the (yawed) body frame.
    """
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    ax_x, ax_y = (c, -s, 0.0), (s, c, 0.0)  # world x and y seen from the body frame
    hx, hy, hz = (float(v) for v in ee_home_in_base_m)
    p = params
    wheels = []
    for k in range(3):
        angle = math.pi / 3.0 + k * 2.0 * math.pi / 3.0
        wx, wy = p.wheel_distance_m * math.cos(angle), p.wheel_distance_m * math.sin(angle)
        wheels.append(f'<geom type="cylinder" size="0.05 0.015" pos="{wx} {wy} 0.05" '
                      f'euler="{math.pi / 2} 0 {angle + math.pi / 2}" rgba="0.1 0.1 0.1 1" contype="0" '
                      f'conaffinity="0" mass="0"/>')
    body = f"""
    <body name="base{index}" pos="{xy_m[0]} {xy_m[1]} 0" euler="0 0 {yaw_rad}">
      <joint name="base{index}_x" type="slide" axis="{_v(ax_x)}" ref="{xy_m[0]}" damping="5"/>
      <joint name="base{index}_y" type="slide" axis="{_v(ax_y)}" ref="{xy_m[1]}" damping="5"/>
      <joint name="base{index}_yaw" type="hinge" axis="0 0 1" ref="{yaw_rad}" damping="2"/>
      <geom type="cylinder" size="{p.base_radius_m} {p.base_height_m / 2}" pos="0 0 {p.base_height_m / 2 + 0.05}"
            rgba="{0.2 + 0.3 * (index == 0)} {0.3 + 0.3 * (index == 1)} {0.4 + 0.4 * (index == 2)} 1"
            mass="{p.base_mass_kg}" contype="0" conaffinity="0"/>
      <geom type="box" size="0.04 0.04 {hz / 2}" pos="0 0 {hz / 2}" rgba="0.5 0.5 0.5 1" mass="1"
            contype="0" conaffinity="0"/>
      {''.join(wheels)}
      <body name="arm{index}_x" pos="0 0 0" gravcomp="1">
        <joint name="arm{index}_x" type="slide" axis="1 0 0" ref="{hx}" 
               range="{hx - p.arm_travel_m} {hx + p.arm_travel_m}"/>
        <geom type="box" size="{hx / 2} 0.02 0.02" pos="{hx / 2} 0 {hz}" rgba="0.8 0.5 0.1 1"
              mass="{p.arm_link_mass_kg}" contype="0" conaffinity="0"/>
        <body name="arm{index}_y" pos="0 0 0" gravcomp="1">
          <joint name="arm{index}_y" type="slide" axis="0 1 0" ref="{hy}" 
                 range="{hy - p.arm_travel_m} {hy + p.arm_travel_m}"/>
          <inertial pos="{hx} {hy} {hz}" mass="{p.arm_link_mass_kg}" diaginertia="0.001 0.001 0.001"/>
          <body name="arm{index}_z" pos="0 0 0" gravcomp="1">
            <joint name="arm{index}_z" type="slide" axis="0 0 1" ref="{hz}" 
                   range="{hz - p.arm_travel_m} {hz + p.arm_travel_m}"/>
            <inertial pos="{hx} {hy} {hz}" mass="{p.arm_link_mass_kg}" diaginertia="0.001 0.001 0.001"/>
            <body name="ee{index}" pos="{hx} {hy} {hz}" gravcomp="1">
              <geom type="box" size="0.02 0.04 0.01" pos="0 0 0.03" rgba="0.2 0.2 0.2 1" mass="0.1"
                    contype="0" conaffinity="0"/>
              <geom type="box" size="0.02 0.04 0.01" pos="0 0 -0.03" rgba="0.2 0.2 0.2 1" mass="0.1"
                    contype="0" conaffinity="0"/>
              <site name="ee{index}" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
    </body>"""
    servo = (f'kp="{p.arm_kp_n_per_m}" kv="{p.arm_kv_ns_per_m}" forcerange="{-p.arm_force_max_n} '
             f'{p.arm_force_max_n}" forcelimited="true"')
    actuators = f"""
    <velocity name="base{index}_vx" joint="base{index}_x" kv="{p.drive_gain_ns_per_m}"/>
    <velocity name="base{index}_vy" joint="base{index}_y" kv="{p.drive_gain_ns_per_m}"/>
    <velocity name="base{index}_wz" joint="base{index}_yaw" kv="{p.drive_yaw_gain_nms_per_rad}"/>
    <position name="arm{index}_x" joint="arm{index}_x" {servo}
              ctrlrange="{hx - p.arm_travel_m} {hx + p.arm_travel_m}" ctrllimited="true"/>
    <position name="arm{index}_y" joint="arm{index}_y" {servo}
              ctrlrange="{hy - p.arm_travel_m} {hy + p.arm_travel_m}" ctrllimited="true"/>
    <position name="arm{index}_z" joint="arm{index}_z" {servo}
              ctrlrange="{hz - p.arm_travel_m} {hz + p.arm_travel_m}" ctrllimited="true"/>"""
    return body, actuators


def omni_drive(v_body_cmd: np.ndarray, yaw_rad: float, params: OmniBaseParams) -> tuple[np.ndarray, np.ndarray]:
    """Body velocity command -> (wheel speeds (3,) [m/s], realised world velocity [vx, vy, wz]), eq. 3.1-3.3.

    The inner controller of §4.1: wheel speeds from eq. 3.2, scaled together so none exceeds the wheel limit,
    back to the body twist with eq. 3.1 and into the world with eq. 3.3.
    """
    wheels = omni_wheel_speeds(v_body_cmd, params.wheel_distance_m)
    peak = float(np.max(np.abs(wheels)))
    if peak > params.wheel_speed_max_mps:
        wheels = wheels * (params.wheel_speed_max_mps / peak)
    v_body = omni_body_velocity(wheels, params.wheel_distance_m)
    return wheels, body_to_world_velocity(v_body, yaw_rad)
