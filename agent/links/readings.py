"""What a robot's links report and what an agent may ask of them: the Vehicle and Sensing protocols and their readings.

Every link of `agent/links/` implements one of the two protocols; the agent never asks which one it has.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np


# The readings are NamedTuples, as the plug-in contract's per-tick types are (agent/algorithm.py): immutable, and
# several times cheaper to build than a frozen dataclass, which a process of 50 robots does a thousand times a second.


class VehicleReading(NamedTuple):
    """Own state as an autopilot reports it, ENU world frame; `step` is the sim step (-1 on hardware).

    Position and velocity are 3 floats: an array, or the decoded tuple (the simulated vehicle's).
    """

    step: int
    time_s: float
    position_m: np.ndarray | tuple[float, float, float]
    velocity_world_mps: np.ndarray | tuple[float, float, float]
    rotation_world_body: np.ndarray
    armed: bool
    landed: bool
    holding: bool
    attitude_time_s: float = -1.0  # the attitude's instant on the autopilot's clock (MAVLink: its ATTITUDE's); -1 none
    # where this reading's frame has its origin in the swarm frame (external vehicles in local frames: the vehicle's
    # home), for the motion-capture stand-in the agent reports; (0, 0, 0): the reading is in the swarm frame
    frame_origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


class Measurement(NamedTuple):
    """One neighbour seen from this robot: unit bearing in the body frame (3 floats or an array), range in metres or NaN."""

    neighbour: int
    bearing_body: np.ndarray | tuple[float, float, float]
    range_m: float
    apparent_area_px2: float = math.nan  # vision: the marker's image area (IBVR eq. 4)


class SenseReading(NamedTuple):
    """Measurements of one instant: sim step and time of the source, and when they arrived (monotonic)."""

    step: int
    time_s: float
    measurements: tuple[Measurement, ...]
    received_monotonic_s: float = 0.0
    focal_px: float = math.nan  # vision: the camera's focal length, for areas
    target_k: int = -1              # [target]: the measurement iteration taken at this step (-1: none) ...
    target_bearing_body: tuple[float, ...] = ()  # ... the target's unit bearing in the body frame (() not seen) ...
    target_range_m: float = math.nan             # ... and its range, m
    vehicle_time_s: float = -1.0  # the instant on the autopilot's clock (SenseMsg.vehicle_time_s; -1: not known)
    # proximity sensing: every robot within sensing.proximity_radius_m (graph neighbour or not), body-frame bearing and
    # range; what safety acts on. Entries that failed their check are left out and counted in rejected_entries.
    proximity: tuple[Measurement, ...] = ()
    rejected_entries: int = 0


@dataclass(frozen=True)
class SensingStats:
    """What a sensing link reports about its own work (zero for links that compute nothing)."""

    perception_ms_per_frame: float = 0.0  # mean time to turn one exposure into measurements
    frames_skipped: int = 0               # frames replaced by a newer one before perception got to them
    perception_errors: int = 0            # frames perception failed on (dropped, counted)


NO_SENSING_STATS = SensingStats()


class Vehicle(Protocol):
    """What an agent may ask of its vehicle. Every call but `connect` is non-blocking; `poll` takes in what arrived."""

    status_reason: str  # why it cannot be flown yet, for the agent's status ("" when it can)

    async def connect(self, timeout_s: float) -> None:
        """Wait until the vehicle can be flown (an autopilot's link and state); a simulated one is at once."""
    def poll(self) -> None: ...
    def latest_state(self) -> VehicleReading | None: ...
    def attitude_at(self, vehicle_time_s: float) -> np.ndarray | None:
        """R_world_body at an instant on the autopilot's clock, from the attitudes it reported around it; None when
        the link cannot say (a simulated link's state and measurements are paired by step instead)."""
    def link_ok(self, now_monotonic_s: float) -> bool: ...
    def send_velocity(self, velocity_world_mps: np.ndarray, yaw_rate_rps: float, *, step: int, time_s: float) -> None: ...
    def hold(self, *, step: int, time_s: float) -> None: ...
    def arm(self) -> None: ...
    def takeoff(self, altitude_m: float) -> None: ...
    def land(self) -> None: ...
    def close(self) -> None: ...


class Sensing(Protocol):
    """Relative measurements of neighbours (synthetic from the world, or from perception)."""

    status_reason: str  # why the robot must hold because of its sensing ("camera stalled"; "" when it need not)

    def poll(self) -> None: ...
    def latest(self) -> SenseReading | None: ...
    def stats(self) -> SensingStats: ...
    def close(self) -> None: ...
