"""What the world process needs, built by deploy/ from a scenario (no MuJoCo import here)."""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, field

from control.ground_drive import GroundLimits
from sim.target import TargetSpec
from transport.session import SessionConfig

WATCHDOG_S = 0.5  # a vehicle whose command stream is silent this long (sim time) holds position (thesis §4.4.1)


@dataclass(frozen=True)
class WorldConfig:
    """Everything the world needs, built by deploy/ from a scenario. Positions ENU metres."""

    swarm: str
    vehicle: str                                   # point | quadrotor | omni | unicycle
    initial_positions_m: tuple[tuple[float, float, float], ...]
    neighbours: tuple[tuple[int, ...], ...]        # per agent: whom it measures
    range_pairs: frozenset[tuple[int, int]] = frozenset()
    proximity_radius_m: float = 0.0                # every vehicle this close is in a sense's proximity list; 0: none
    control_period_s: float = 0.05
    physics_hz: float = 500.0
    duration_s: float = 30.0
    lockstep: bool = True
    bearing_noise_rad: float = 0.0
    range_noise_rel: float = 0.0
    seed: int = 0
    lockstep_deadline_s: float = 5.0               # wall time to wait for a step's commands
    watchdog_s: float = WATCHDOG_S
    marker_radius_m: float = 0.1
    session: SessionConfig = field(default_factory=SessionConfig)
    mavlink_endpoints: tuple[str, ...] = ()        # per vehicle: the URL its simulated autopilot sends to
    autopilot: str = "ardupilot"
    sensing: str = "geometric"                     # geometric (sense from truth) | vision (camera frames)
    camera_every_steps: int = 2                    # vision: vehicle i exposes at steps k with (k + i) % this == 0
    cameras: int = 1                               # vision: cameras per vehicle, evenly spaced in yaw
    camera_fovy_deg: float = 90.0                  # vision: MuJoCo's vertical field of view
    camera_width_px: int = 320
    camera_height_px: int = 240
    camera_sky: bool = True                        # vision: draw the skybox (False: a black background, cheaper)
    initial_yaws_rad: tuple[float, ...] = ()       # per vehicle; empty = all 0
    vehicle_batches: tuple[tuple[int, int], ...] = ()  # (first, last): vehicles served over batch/<first>-<last>/*
    frame: str = "shared"                          # shared (states in the world frame) | local (sim.local_frames)
    local_offset_m: float = 5.0                    # local: odometry origins up to this far from the world's
    dimension: int = 3                             # local: 2 keeps the origin offsets horizontal
    track_closest_pair: bool = False               # flocking / safety cbf: the truth carries the closest pair per step
    target: TargetSpec | None = None               # [target]: the moving object every robot in range measures
    vehicles: str = "simulated"                    # simulated (MuJoCo) | external (sim.external_world: autopilots)
    ground_limits: GroundLimits = field(default_factory=GroundLimits)  # omni / unicycle bases' drive limits
    ros_namespaces: tuple[str, ...] = ()           # serve = ros: vehicle i is a ROS robot under this namespace
    ros_master_uri: str = ""                       # ... registered with this master

    def __post_init__(self) -> None:
        if self.sensing not in ("geometric", "vision"):
            raise ValueError(f"sensing must be geometric or vision: got {self.sensing!r}")
        if self.vehicles not in ("simulated", "external"):
            raise ValueError(f"vehicles must be simulated or external: got {self.vehicles!r}")
        if self.vehicles == "external" and (self.lockstep or self.frame != "shared" or self.target is not None):
            raise ValueError("external vehicles need realtime and the shared frame (the world measures in the swarm "
                             "frame), and no simulated target")
        if self.ros_namespaces and len(self.ros_namespaces) != self.count:
            raise ValueError(f"ros_namespaces has {len(self.ros_namespaces)} names for {self.count} vehicles")
        if self.frame not in ("shared", "local"):
            raise ValueError(f"frame must be shared or local: got {self.frame!r}")
        if not 0.0 <= self.proximity_radius_m < float("inf"):
            raise ValueError(f"proximity_radius_m must be finite and >= 0: got {self.proximity_radius_m}")
        if self.camera_every_steps < 1:
            raise ValueError(f"camera_every_steps must be >= 1: got {self.camera_every_steps}")
        if self.initial_yaws_rad and len(self.initial_yaws_rad) != self.count:
            raise ValueError(f"initial_yaws_rad has {len(self.initial_yaws_rad)} entries for {self.count} vehicles")
        covered: set[int] = set()
        for first, last in self.vehicle_batches:
            span = set(range(first, last + 1))
            if not 0 <= first <= last < self.count or span & covered:
                raise ValueError(f"vehicle_batches: ({first}, {last}) is empty, outside 0..{self.count - 1} "
                                 "or overlaps another batch")
            covered |= span

    def exposes(self, vehicle: int, step: int) -> bool:
        """Vision: whether vehicle's cameras expose at `step` (exposures are staggered over vehicles)."""
        return (step + vehicle) % self.camera_every_steps == 0

    @property
    def count(self) -> int:
        return len(self.initial_positions_m)


def marker_colour(i: int, count: int) -> tuple[float, float, float, float]:
    """A distinct hue per vehicle (HSV wheel), opaque."""
    r, g, b = colorsys.hsv_to_rgb((i / max(count, 1)) % 1.0, 0.9, 0.95)
    return (r, g, b, 1.0)
