"""A robot's links to its hardware, one module per link, picked by name: `sim` (a vehicle of the MuJoCo world, per
robot), `sim_batch` (the same, batched for a process of many agents), `mavlink` (an autopilot), `ros` (a ROS 1 mobile
base: cmd_vel and odom); sensing `geometric`,
`geometric_batch` (the world's synthetic measurements), `vision` (the world's rendered frames through perception/) and
`camera` (the robot's own cameras: devices, streams, video files, recordings).

Every vehicle link implements `Vehicle`, every sensing link `Sensing` (readings.py); the agent never asks which one it
has. May import transport, perception and control; never sim/ (the world is another process) or deploy/.
"""

from __future__ import annotations

import asyncio
import importlib
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any

from agent.config import AgentConfig
from agent.links.readings import (NO_SENSING_STATS, Measurement, SenseReading, Sensing, SensingStats, Vehicle,
                                  VehicleReading)
from transport.bridge import Inbox
from transport.keys import Keys
from transport.messages import Counters
from transport.session import Transport

# name -> "module:factory"; a factory takes a LinkContext (the module is imported only when its link is used:
# vision pulls in OpenCV, MAVLink pymavlink)
VEHICLE_LINKS = {
    "sim": "agent.links.sim:SimVehicle",
    "sim_batch": "agent.links.sim_batch:BatchedSimVehicle",
    "mavlink": "agent.links.mavlink:open_vehicle",
    "ros": "agent.links.ros:open_vehicle",
}
SENSING_LINKS = {
    "geometric": "agent.links.sim:GeometricSensing",
    "geometric_batch": "agent.links.sim_batch:BatchedGeometricSensing",
    "vision": "agent.links.vision:VisionSensing",
    "camera": "agent.links.camera:open_camera_sensing",
}


class SharedSources:
    """What several agents of one process read, made once and polled once per round for all of them (a vehicle
    batch, the process's share traffic). An agent that runs its own loop polls them in its pump (a second poll in
    the same round finds nothing new); a process that ticks its agents together polls them once per tick."""

    def __init__(self) -> None:
        self._sources: dict[Hashable, Any] = {}
        self._kept: dict[Hashable, Any] = {}

    def kept(self, key: Hashable, make: Callable[[], Any]) -> Any:
        """What the process's agents share that is not polled (a decode memo), made by `make()` the first time."""
        kept = self._kept.get(key)
        if kept is None:
            kept = self._kept[key] = make()
        return kept

    def get(self, key: Hashable, make: Callable[[], Any]) -> Any:
        """The source under `key`, made by `make()` the first time (it must have `poll()`)."""
        source = self._sources.get(key)
        if source is None:
            source = self._sources[key] = make()
        return source

    def poll(self) -> None:
        for source in self._sources.values():
            source.poll()


@dataclass
class LinkContext:
    """What a link is opened with: the process's transport and shared sources, and one agent's config and counters.

    `wakeup` is set on each arrival for a lockstep agent (which waits on it); None for an agent on its own clock.
    `vehicle` is the agent's vehicle link once it is open (a sensing link may read its attitude), else None.
    """

    transport: Transport
    config: AgentConfig
    counters: Counters
    wakeup: asyncio.Event | None
    shared: SharedSources = field(default_factory=SharedSources)
    vehicle: Vehicle | None = None

    @property
    def keys(self) -> Keys:
        return Keys(self.config.swarm)

    def listen(self, key: str, maxlen: int) -> Inbox:
        """This agent's own key: woken on each arrival in lockstep, polled at each tick on the wall clock."""
        if self.wakeup is not None:
            return self.transport.subscribe(key, maxlen=maxlen, wakeup=self.wakeup)
        return self.transport.poll(key, maxlen=maxlen)


def _factory(table: dict[str, str], kind: str, name: str) -> Callable[[LinkContext], Any]:
    spec = table.get(name)
    if spec is None:
        raise ValueError(f"unknown {kind} link {name!r}: expected one of {', '.join(table)}")
    module, _, attr = spec.partition(":")
    return getattr(importlib.import_module(module), attr)


def open_vehicle(name: str, ctx: LinkContext) -> Vehicle:
    """The vehicle link `name` (a key of VEHICLE_LINKS) for the agent of `ctx`."""
    return _factory(VEHICLE_LINKS, "vehicle", name)(ctx)


def open_sensing(name: str, ctx: LinkContext) -> Sensing:
    """The sensing link `name` (a key of SENSING_LINKS) for the agent of `ctx`."""
    return _factory(SENSING_LINKS, "sensing", name)(ctx)


__all__ = ["NO_SENSING_STATS", "SENSING_LINKS", "VEHICLE_LINKS", "LinkContext", "Measurement", "SenseReading",
           "Sensing", "SensingStats", "SharedSources", "Vehicle", "VehicleReading", "open_sensing", "open_vehicle"]
