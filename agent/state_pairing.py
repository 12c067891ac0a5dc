"""The vehicle state and the measurements a tick's law runs on, taken at the same sim step.

A wall-clock agent drains its vehicle and sensing inboxes one after the other; the world publishes a step's state and
measurements one after the other: a tick can fall between the two and find the state of step k + 1 beside the
measurements of step k (measured on main: 1 tick in 169 of quad3 in realtime; none in lockstep, whose agents wait for
both). Body-frame bearings rotated by the next step's attitude are wrong by the rotation over one step, so the agent
takes, from the last few states, the one of the measurements' step. Measurements newer than every state stay with
the newest state (the failsafes judge the newest measurements; their state has not come yet), and readings without
a step (hardware: step -1) pass as they come.

Over MAVLink the state has no step: a measurement stamped on the autopilot's clock (SenseMsg.vehicle_time_s) takes
the attitude of that instant from the link's reports (agent.links.attitude_history), beside the newest position.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np

from agent.links.readings import SenseReading, VehicleReading

KEPT = 8  # states kept: a vision exposure can be a few steps older than the newest state


class StateSensePairing:
    """`pair(state, sense)`: the sense, and the state of its step among the latest and those seen before."""

    def __init__(self, attitude_at: Callable[[float], np.ndarray | None] | None = None) -> None:
        self._states: deque[VehicleReading] = deque(maxlen=KEPT)
        self._attitude_at = attitude_at  # the vehicle link's Vehicle.attitude_at

    def pair(self, state: VehicleReading | None,
             sense: SenseReading | None) -> tuple[VehicleReading | None, SenseReading | None]:
        if state is None or sense is None:
            return state, sense
        if sense.vehicle_time_s >= 0.0 and self._attitude_at is not None:
            rotation = self._attitude_at(sense.vehicle_time_s)
            if rotation is not None:
                return state._replace(rotation_world_body=rotation), sense
        if not self._states or self._states[-1] is not state:
            self._states.append(state)
        if state.step <= sense.step or sense.step < 0:
            return state, sense
        # the state ran ahead of the measurements: the one of their step, if still held
        return next((s for s in reversed(self._states) if s.step == sense.step), state), sense
