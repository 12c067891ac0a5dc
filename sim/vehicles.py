"""Vehicle builders that add a point vehicle or an X quadrotor (marker, camera, actuators) to an MJCF model."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from sim.mjcf_builder import MjcfModel, format_values

# Camera frame in the body frame: the image right is body -y, image up is body +z, so the camera
# (which looks along its own -z) looks along body +x.
CAMERA_XYAXES_IN_BODY = (0.0, -1.0, 0.0, 0.0, 0.0, 1.0)
# Geom group for airframe details (arms, rotors): MuJoCo renders groups 0-2 by default, so onboard
# cameras do not see their own propellers unless a renderer enables this group.
AIRFRAME_DETAIL_GROUP = 3
# Vehicles collide with the world (contype 1, conaffinity 1) but never with each other.
VEHICLE_CONTYPE = 2
VEHICLE_CONAFFINITY = 1


@dataclass(frozen=True)
class PointParams:
    """A velocity-driven body: three world-aligned slides and a yaw hinge, gravity compensated."""

    mass_kg: float = 1.0
    yaw_inertia_kgm2: float = 0.01
    velocity_time_constant_s: float = 0.001
    body_half_size_m: tuple[float, float, float] = (0.08, 0.08, 0.02)
    body_rgba: tuple[float, float, float, float] = (0.2, 0.2, 0.2, 1.0)
    camera_forward_m: float = 0.09

    def __post_init__(self) -> None:
        for name in ("mass_kg", "yaw_inertia_kgm2", "velocity_time_constant_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0: got {getattr(self, name)}")

    @property
    def linear_damping_nspm(self) -> float:
        """Velocity actuator gain kv for the slides (N per m/s)."""
        return self.mass_kg / self.velocity_time_constant_s

    @property
    def yaw_damping_nmspr(self) -> float:
        """Velocity actuator gain kv for the yaw hinge (N m per rad/s)."""
        return self.yaw_inertia_kgm2 / self.velocity_time_constant_s

    @property
    def rest_height_m(self) -> float:
        """Height of the body origin when the body rests on the floor."""
        return self.body_half_size_m[2]


@dataclass(frozen=True)
class QuadrotorParams:
    """An X-layout quadrotor airframe: mass, inertia, arms, motor limits and landing feet."""

    mass_kg: float = 1.3
    inertia_kgm2: tuple[float, float, float] = (0.0123, 0.0123, 0.0224)
    arm_length_m: float = 0.17
    max_thrust_per_motor_n: float = 8.0
    yaw_torque_per_thrust_m: float = 0.016
    hub_half_size_m: tuple[float, float, float] = (0.08, 0.08, 0.03)
    leg_length_m: float = 0.07
    foot_radius_m: float = 0.015
    rotor_radius_m: float = 0.11
    rotor_half_thickness_m: float = 0.004
    body_rgba: tuple[float, float, float, float] = (0.15, 0.15, 0.18, 1.0)
    rotor_rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 0.5)
    camera_forward_m: float = 0.095

    def __post_init__(self) -> None:
        for name in ("mass_kg", "arm_length_m", "max_thrust_per_motor_n", "yaw_torque_per_thrust_m"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0: got {getattr(self, name)}")
        if min(self.inertia_kgm2) <= 0.0:
            raise ValueError(f"inertia_kgm2 must be > 0 on every axis: got {self.inertia_kgm2}")
        if 4.0 * self.max_thrust_per_motor_n <= self.mass_kg * 9.81:
            raise ValueError(
                f"max thrust {4.0 * self.max_thrust_per_motor_n} N cannot lift {self.mass_kg} kg"
            )

    def motor_positions_body_m(self) -> np.ndarray:
        """(4, 3) motor sites in body frame (x forward, y left, z up): front-right, rear-left, front-left, rear-right."""
        offset_m = self.arm_length_m / math.sqrt(2.0)
        return np.array(
            [
                [offset_m, -offset_m, 0.0],
                [-offset_m, offset_m, 0.0],
                [offset_m, offset_m, 0.0],
                [-offset_m, -offset_m, 0.0],
            ]
        )

    def motor_reaction_signs(self) -> np.ndarray:
        """(4,) sign of each motor's yaw reaction torque about body +z (CCW props push the body CW)."""
        return np.array([-1.0, -1.0, 1.0, 1.0])

    @property
    def feet_depth_m(self) -> float:
        """Depth of the foot centres below the body origin."""
        return self.hub_half_size_m[2] + self.leg_length_m

    @property
    def rest_height_m(self) -> float:
        """Height of the body origin when the feet stand on the floor."""
        return self.feet_depth_m + self.foot_radius_m


MAX_CAMERAS_PER_VEHICLE = 8


def camera_name(vehicle_name: str, camera: int) -> str:
    """Camera `camera` of a vehicle: `<vehicle>_cam` for camera 0 (the forward one), `<vehicle>_cam<k>` for the others."""
    return f"{vehicle_name}_cam" if camera == 0 else f"{vehicle_name}_cam{camera}"


def camera_yaw_in_body_rad(camera: int, camera_count: int) -> float:
    """Yaw of camera `camera` about body +z: 2 pi k / n (camera 0 looks along body +x)."""
    return 2.0 * math.pi * camera / camera_count


def camera_position_body_m(
    yaw_in_body_rad: float, body_half_size_m: tuple[float, float, float], camera_forward_m: float
) -> tuple[float, float, float]:
    """A camera's optical centre on the body's rim along its own viewing direction d = (cos yaw, sin yaw, 0).

    Distance from the body origin: the box's support h(d) = hx |cos| + hy |sin| (every point of the box lies at or
    behind the plane d . p = h(d)) plus the forward camera's clearance camera_forward_m - hx, so each camera, like the
    forward one (yaw 0, distance camera_forward_m), has its own body behind its image plane.
    """
    c, s = math.cos(yaw_in_body_rad), math.sin(yaw_in_body_rad)
    half_x_m, half_y_m = body_half_size_m[0], body_half_size_m[1]
    distance_m = half_x_m * abs(c) + half_y_m * abs(s) + (camera_forward_m - half_x_m)
    return (distance_m * c, distance_m * s, 0.0)


def _add_marker_and_cameras(
    body: ET.Element,
    name: str,
    marker_height_m: float,
    marker_radius_m: float,
    marker_rgba: tuple[float, float, float, float],
    body_half_size_m: tuple[float, float, float],
    camera_forward_m: float,
    camera_fovy_deg: float,
    camera_count: int,
) -> tuple[str, tuple[str, ...]]:
    """A coloured sphere on top of the body and `camera_count` cameras around it; returns (marker geom, camera names).

    Camera k is the forward camera (CAMERA_XYAXES_IN_BODY) turned by yaw 2 pi k / n about body +z, on the body rim.
    """
    marker_name = f"{name}_marker"
    ET.SubElement(
        body,
        "geom",
        name=marker_name,
        type="sphere",
        size=repr(float(marker_radius_m)),
        pos=format_values((0.0, 0.0, marker_height_m)),
        rgba=format_values(marker_rgba),
        contype="0",
        conaffinity="0",
    )
    names = []
    for camera in range(camera_count):
        yaw_rad = camera_yaw_in_body_rad(camera, camera_count)
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        # Image right (body -y) and image up (body +z) turned by the camera's yaw.
        xyaxes = (s, -c, 0.0, 0.0, 0.0, 1.0)
        names.append(camera_name(name, camera))
        ET.SubElement(
            body,
            "camera",
            name=names[-1],
            pos=format_values(camera_position_body_m(yaw_rad, body_half_size_m, camera_forward_m)),
            xyaxes=format_values(xyaxes),
            fovy=repr(float(camera_fovy_deg)),
        )
    return marker_name, tuple(names)


def _check_camera_count(camera_count: int) -> int:
    """camera_count as an int, or a ValueError when it is outside 1..MAX_CAMERAS_PER_VEHICLE."""
    if not 1 <= int(camera_count) <= MAX_CAMERAS_PER_VEHICLE:
        raise ValueError(f"camera_count must be in 1..{MAX_CAMERAS_PER_VEHICLE}: got {camera_count}")
    return int(camera_count)


class _MarkedVehicleBuilder:
    """What every vehicle builder shares: a name, a marker of its own colour, cameras, and the spawn pose."""

    default_params = None  # each kind's parameters when none are given

    def __init__(self, name: str, initial_position_m: tuple[float, float, float],
                 marker_rgba: tuple[float, float, float, float], marker_radius_m: float, camera_fovy_deg: float,
                 params=None, *, camera_count: int = 1, initial_yaw_rad: float = 0.0) -> None:
        params = self.default_params if params is None else params
        if not marker_radius_m > 0.0:
            raise ValueError(f"marker_radius_m must be > 0: got {marker_radius_m}")
        if not math.isfinite(initial_yaw_rad):
            raise ValueError(f"initial_yaw_rad must be finite: got {initial_yaw_rad}")
        self.name = name
        self.camera_count = _check_camera_count(camera_count)
        self.initial_yaw_rad = float(initial_yaw_rad)
        self.initial_position_m = tuple(float(value) for value in initial_position_m)
        self.marker_rgba = marker_rgba
        self.marker_radius_m = float(marker_radius_m)
        self.camera_fovy_deg = camera_fovy_deg
        self.params = params
        self.body_name = name
        self.marker_name = ""
        self.camera_names: tuple[str, ...] = ()
        self._configure(params)

    def _configure(self, params) -> None:
        """What a kind derives from its parameters (joint and actuator names, marker offset...)."""

    @property
    def camera_name(self) -> str:
        """The forward camera's name (camera 0)."""
        return self.camera_names[0] if self.camera_names else ""


class PointVehicleBuilder(_MarkedVehicleBuilder):
    """Adds one point vehicle: a body on x/y/z slides and a yaw hinge, each with a velocity actuator.

    MJCF has no initial joint value outside keyframes, so `initial_yaw_rad` is for the world to write into the yaw
    hinge's qpos after compiling (PhysicsWorld does).
    """

    default_params = PointParams()

    def _configure(self, params: PointParams) -> None:
        name = self.name
        self.joint_names = tuple(f"{name}_{axis}" for axis in ("x", "y", "z", "yaw"))
        self.actuator_names = tuple(f"{joint}_velocity" for joint in self.joint_names)
        self.marker_offset_body_m = (0.0, 0.0, params.body_half_size_m[2] + self.marker_radius_m)

    def add_to(self, model: MjcfModel) -> None:
        """Add the body, joints, marker, camera and velocity actuators to `model`."""
        params = self.params
        body = ET.SubElement(
            model.worldbody,
            "body",
            name=self.body_name,
            pos=format_values(self.initial_position_m),
            gravcomp="1",
        )
        for joint_name, axis in zip(self.joint_names[:3], ((1, 0, 0), (0, 1, 0), (0, 0, 1))):
            ET.SubElement(body, "joint", name=joint_name, type="slide", axis=format_values(axis))
        ET.SubElement(body, "joint", name=self.joint_names[3], type="hinge", axis="0 0 1")
        ET.SubElement(
            body,
            "inertial",
            pos="0 0 0",
            mass=repr(params.mass_kg),
            diaginertia=format_values((params.yaw_inertia_kgm2,) * 3),
        )
        ET.SubElement(
            body,
            "geom",
            name=f"{self.name}_body",
            type="box",
            size=format_values(params.body_half_size_m),
            rgba=format_values(params.body_rgba),
            contype="0",
            conaffinity="0",
        )
        self.marker_name, self.camera_names = _add_marker_and_cameras(
            body,
            self.name,
            self.marker_offset_body_m[2],
            self.marker_radius_m,
            self.marker_rgba,
            params.body_half_size_m,
            params.camera_forward_m,
            self.camera_fovy_deg,
            self.camera_count,
        )
        for joint_name, actuator_name in zip(self.joint_names, self.actuator_names):
            gain = params.yaw_damping_nmspr if joint_name.endswith("yaw") else params.linear_damping_nspm
            ET.SubElement(
                model.actuator, "velocity", name=actuator_name, joint=joint_name, kv=repr(gain)
            )


class QuadrotorBuilder(_MarkedVehicleBuilder):
    """Adds one free-flying X quadrotor: hub, arms, rotors, feet, four thrust motors and an IMU site."""

    default_params = QuadrotorParams()

    def _configure(self, params: QuadrotorParams) -> None:
        name = self.name
        x_m, y_m, z_m = self.initial_position_m
        # A spawn below the standing height would start inside the floor: stand on it instead.
        self.initial_position_m = (x_m, y_m, max(z_m, params.rest_height_m))
        self.joint_name = f"{name}_free"
        self.motor_names = tuple(f"{name}_motor{index}" for index in range(4))
        self.imu_site_name = f"{name}_imu"
        self.marker_offset_body_m = (0.0, 0.0, params.hub_half_size_m[2] + self.marker_radius_m)

    def add_to(self, model: MjcfModel) -> None:
        """Add the free body, its geoms, sites, marker, camera and motor actuators to `model`."""
        params = self.params
        half_yaw_rad = 0.5 * self.initial_yaw_rad
        body = ET.SubElement(
            model.worldbody,
            "body",
            name=self.body_name,
            pos=format_values(self.initial_position_m),
            quat=format_values((math.cos(half_yaw_rad), 0.0, 0.0, math.sin(half_yaw_rad))),
        )
        ET.SubElement(body, "freejoint", name=self.joint_name)
        ET.SubElement(
            body,
            "inertial",
            pos="0 0 0",
            mass=repr(params.mass_kg),
            diaginertia=format_values(params.inertia_kgm2),
        )
        collide = {"contype": str(VEHICLE_CONTYPE), "conaffinity": str(VEHICLE_CONAFFINITY)}
        no_collide = {"contype": "0", "conaffinity": "0"}
        detail = {**no_collide, "group": str(AIRFRAME_DETAIL_GROUP)}
        rgba = format_values(params.body_rgba)
        ET.SubElement(
            body, "geom", name=f"{self.name}_hub", type="box",
            size=format_values(params.hub_half_size_m), rgba=rgba, **collide,
        )
        hub_x_m, hub_y_m, hub_z_m = params.hub_half_size_m
        for foot_index, (sign_x, sign_y) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
            foot_m = (sign_x * hub_x_m, sign_y * hub_y_m, -params.feet_depth_m)
            ET.SubElement(
                body, "geom", name=f"{self.name}_leg{foot_index}", type="capsule",
                fromto=format_values((foot_m[0], foot_m[1], -hub_z_m) + foot_m),
                size=repr(params.foot_radius_m / 2.0), rgba=rgba, **no_collide,
            )
            ET.SubElement(
                body, "geom", name=f"{self.name}_foot{foot_index}", type="sphere",
                pos=format_values(foot_m), size=repr(params.foot_radius_m), rgba=rgba, **collide,
            )
        for motor_name, motor_m in zip(self.motor_names, params.motor_positions_body_m()):
            ET.SubElement(
                body, "geom", name=f"{motor_name}_arm", type="capsule",
                fromto=format_values((0.0, 0.0, 0.0) + tuple(motor_m)),
                size=repr(params.rotor_half_thickness_m), rgba=rgba, **detail,
            )
            ET.SubElement(
                body, "geom", name=f"{motor_name}_rotor", type="cylinder",
                pos=format_values(motor_m + np.array([0.0, 0.0, hub_z_m])),
                size=format_values((params.rotor_radius_m, params.rotor_half_thickness_m)),
                rgba=format_values(params.rotor_rgba), **detail,
            )
            ET.SubElement(body, "site", name=motor_name, pos=format_values(motor_m))
        ET.SubElement(body, "site", name=self.imu_site_name, pos="0 0 0")
        self.marker_name, self.camera_names = _add_marker_and_cameras(
            body,
            self.name,
            self.marker_offset_body_m[2],
            self.marker_radius_m,
            self.marker_rgba,
            params.hub_half_size_m,
            params.camera_forward_m,
            self.camera_fovy_deg,
            self.camera_count,
        )
        for motor_name, reaction_sign in zip(self.motor_names, params.motor_reaction_signs()):
            gear = (0.0, 0.0, 1.0, 0.0, 0.0, reaction_sign * params.yaw_torque_per_thrust_m)
            ET.SubElement(
                model.actuator, "motor", name=motor_name, site=motor_name,
                gear=format_values(gear),
                ctrlrange=format_values((0.0, params.max_thrust_per_motor_n)),
            )
