"""What a world is made of, before MuJoCo loads it: vehicle and world specs, state records, and the MJCF text."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.mjcf_builder import FloorParams, MjcfModel, ModelOptions, SurroundingsParams
from sim.vehicles import MAX_CAMERAS_PER_VEHICLE, PointParams, PointVehicleBuilder, QuadrotorBuilder, QuadrotorParams

VEHICLE_KINDS = ("point", "quadrotor", "omni", "unicycle")  # omni, unicycle: ground bases on a point body
MIN_PHYSICS_HZ = 200.0
# A vehicle spawned this close above its standing height starts on the ground, disarmed.
GROUND_SPAWN_TOLERANCE_M = 0.05
# Offscreen buffer at least this large, so later renderers can also make overview images.
MIN_OFFSCREEN_WIDTH_PX = 640
MIN_OFFSCREEN_HEIGHT_PX = 480


@dataclass(frozen=True)
class VehicleSpec:
    index: int
    kind: str  # "point" | "quadrotor" | "omni" | "unicycle"
    initial_position_m: tuple[float, float, float]
    marker_rgba: tuple[float, float, float, float]
    marker_radius_m: float = 0.1
    initial_yaw_rad: float = 0.0  # heading at spawn, about world +z; the vehicle spawns holding it

    def __post_init__(self) -> None:
        if self.kind not in VEHICLE_KINDS:
            raise ValueError(f"vehicle {self.index}: kind must be one of {VEHICLE_KINDS}: got {self.kind!r}")
        if len(self.initial_position_m) != 3 or not all(math.isfinite(v) for v in self.initial_position_m):
            raise ValueError(
                f"vehicle {self.index}: initial_position_m must be 3 finite numbers: got {self.initial_position_m}"
            )
        if len(self.marker_rgba) != 4 or not all(0.0 <= v <= 1.0 for v in self.marker_rgba):
            raise ValueError(f"vehicle {self.index}: marker_rgba must be 4 numbers in [0, 1]: got {self.marker_rgba}")
        if not self.marker_radius_m > 0.0:
            raise ValueError(f"vehicle {self.index}: marker_radius_m must be > 0: got {self.marker_radius_m}")
        if not math.isfinite(self.initial_yaw_rad):
            raise ValueError(f"vehicle {self.index}: initial_yaw_rad must be finite: got {self.initial_yaw_rad}")


@dataclass(frozen=True)
class WorldSpec:
    vehicles: tuple[VehicleSpec, ...]
    physics_hz: float = 500.0  # must be >= 200
    camera_fov_deg: float = 90.0
    camera_width: int = 320
    camera_height: int = 240
    cameras_per_vehicle: int = 1  # camera k looks along body yaw 360 deg * k / n; camera 0 forward
    target_marker_radius_m: float = 0.0  # [target] in vision mode: a sphere of this radius cameras see (0: none)
    target_marker_height_m: float = 0.0  # ... at this height

    def __post_init__(self) -> None:
        if not self.physics_hz >= MIN_PHYSICS_HZ:
            raise ValueError(f"physics_hz must be >= {MIN_PHYSICS_HZ}: got {self.physics_hz}")
        if not 0.0 < self.camera_fov_deg < 180.0:
            raise ValueError(f"camera_fov_deg must be in (0, 180): got {self.camera_fov_deg}")
        if self.camera_width < 1 or self.camera_height < 1:
            raise ValueError(f"camera size must be >= 1 px: got {self.camera_width}x{self.camera_height}")
        if not 1 <= self.cameras_per_vehicle <= MAX_CAMERAS_PER_VEHICLE:
            raise ValueError(
                f"cameras_per_vehicle must be in 1..{MAX_CAMERAS_PER_VEHICLE}: got {self.cameras_per_vehicle}"
            )
        indices = sorted(vehicle.index for vehicle in self.vehicles)
        if indices != list(range(len(self.vehicles))):
            raise ValueError(f"vehicle indices must be 0..{len(self.vehicles) - 1}, each once: got {indices}")


@dataclass
class VehicleState:
    """What an autopilot would report, in ENU world and FLU body frames."""

    position_m: np.ndarray  # (3,) world
    velocity_world_mps: np.ndarray  # (3,)
    rotation_world_body: np.ndarray  # (3, 3) body -> world
    quaternion_wxyz: np.ndarray  # (4,) body -> world
    angular_velocity_body_rps: np.ndarray  # (3,)
    specific_force_body_mps2: np.ndarray  # (3,) what an accelerometer reads: +g up at rest
    armed: bool
    landed: bool


@dataclass
class VehicleStates:
    """VehicleState of every vehicle: row i of each (N, ...) array is vehicle i's."""

    positions_m: np.ndarray  # (N, 3) world
    velocities_world_mps: np.ndarray  # (N, 3)
    quaternions_wxyz: np.ndarray  # (N, 4) body -> world
    angular_velocities_body_rps: np.ndarray  # (N, 3)
    specific_forces_body_mps2: np.ndarray  # (N, 3)
    armed: np.ndarray  # (N,) bool
    landed: np.ndarray  # (N,) bool


TARGET_RGBA = (0.05, 0.05, 0.05, 1.0)  # black: no marker hue (markers are saturated colours of the HSV wheel)


def assemble_mjcf(
    spec: WorldSpec,
    point_params: PointParams,
    quadrotor_params: QuadrotorParams,
    floor_params: FloorParams,
    surroundings_params: SurroundingsParams,
) -> tuple[str, dict[int, PointVehicleBuilder | QuadrotorBuilder]]:
    """MJCF text for a WorldSpec (floor, boxes around the vehicles, vehicles points first) and each vehicle's builder."""
    mjcf = MjcfModel(
        "zenflock_world",
        ModelOptions(
            timestep_s=1.0 / spec.physics_hz,
            offscreen_width_px=max(spec.camera_width, MIN_OFFSCREEN_WIDTH_PX),
            offscreen_height_px=max(spec.camera_height, MIN_OFFSCREEN_HEIGHT_PX),
        ),
    )
    mjcf.add_floor(floor_params)
    positions_m = np.array([v.initial_position_m for v in spec.vehicles]).reshape(-1, 3)
    centre_xy_m = positions_m[:, :2].mean(axis=0) if len(positions_m) else np.zeros(2)
    spread_m = float(np.linalg.norm(positions_m[:, :2] - centre_xy_m, axis=1).max()) if len(positions_m) else 0.0
    mjcf.add_surroundings((float(centre_xy_m[0]), float(centre_xy_m[1])), spread_m, surroundings_params)
    builders: dict[int, PointVehicleBuilder | QuadrotorBuilder] = {}
    # Point bodies (points and ground bases) first, then quadrotors, each in index order, so each kind's joints and
    # actuators are contiguous.
    for vehicle in sorted(spec.vehicles, key=lambda v: (v.kind == "quadrotor", v.index)):
        builder_class = QuadrotorBuilder if vehicle.kind == "quadrotor" else PointVehicleBuilder
        builders[vehicle.index] = builder_class(
            f"vehicle{vehicle.index}",
            vehicle.initial_position_m,
            vehicle.marker_rgba,
            vehicle.marker_radius_m,
            spec.camera_fov_deg,
            quadrotor_params if vehicle.kind == "quadrotor" else point_params,
            camera_count=spec.cameras_per_vehicle,
            initial_yaw_rad=vehicle.initial_yaw_rad,
        )
        builders[vehicle.index].add_to(mjcf)
    if spec.target_marker_radius_m > 0:
        mjcf.add_target_marker((0.0, 0.0, spec.target_marker_height_m), spec.target_marker_radius_m, TARGET_RGBA)
    return mjcf.to_xml_string(), builders
