"""agent's Vehicle and Sensing for a vehicle simulated by the world process, over vehicle/<i>/* keys
(or the batch/<first>-<last>/* keys a process of many agents shares: sim/vehicle_batch.py)."""

from __future__ import annotations

import asyncio
import math

import numpy as np

from agent.vehicle import Measurement, SenseReading, VehicleReading
from sim.vehicle_batch import VehicleBatchLink, check_sense, check_state
from transport.keys import Keys
from transport.messages import (CommandMsg, Counters, RejectedMessage, SenseMsg, VehicleStateMsg, decode_counted,
                                encode)
from transport.session import Transport

LINK_TIMEOUT_S = 2.0  # no state for this long (wall time) = link lost


def rotation_from_wxyz(q: tuple[float, float, float, float]) -> np.ndarray:
    """Unit quaternion (w, x, y, z) -> 3x3 rotation matrix body -> world (normalised first).

    Written out rather than through scipy's Rotation: importing scipy.spatial costs an agent process
    ~0.2 s of start-up and ~25 MB of memory for one conversion.
    """
    w, x, y, z = q
    norm = (w * w + x * x + y * y + z * z) ** 0.5
    if not 0.5 < norm < 1.5:
        raise RejectedMessage(f"quaternion_wxyz: norm {norm:.3g} is not ~1")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ])


class SimVehicle:
    """Vehicle i of the MuJoCo world: state from `vehicle/i/state`, setpoints to `vehicle/i/cmd`.

    `wakeup` is set on each arrival (lockstep agents wait on it); None means the owner polls on its own clock.
    """

    def __init__(self, transport: Transport, keys: Keys, index: int, counters: Counters,
                 wakeup: asyncio.Event | None = None, count: int | None = None,
                 batch: VehicleBatchLink | None = None) -> None:
        self.index = index
        self._counters = counters
        self._count = count
        self._batch = batch
        self._inbox = self._cmd = None
        if batch is None:
            self._inbox = transport.subscribe(keys.vehicle_state(index), maxlen=8,
                                              inbox=transport.inbox(8, wakeup, notify=wakeup is not None))
            self._cmd = transport.publisher(keys.vehicle_cmd(index))
        else:
            batch.register(index, counters, wakeup)
        self._taken: tuple | None = None  # the (received, message) last converted
        self._state: VehicleReading | None = None
        self._last_rx = -np.inf
        self._last_quaternion: tuple | None = None
        self._rotation = np.eye(3)

    def poll(self) -> None:
        newest = None
        if self._batch is not None:
            self._batch.poll()
            newest = self._batch.states.get(self.index)
            if newest is self._taken:
                return
        else:
            for item in self._inbox.drain():  # every payload is checked (and counted); only the newest is used
                msg = decode_counted(item.payload, VehicleStateMsg, self._counters, agent_count=self._count,
                                     check=self._check)
                if msg is not None:
                    newest = (item.received_monotonic_s, msg)
        if newest is not None:
            self._taken = newest
            self._last_rx, msg = newest
            if msg.quaternion_wxyz != self._last_quaternion:  # a point robot never turns: convert once
                self._last_quaternion = msg.quaternion_wxyz
                self._rotation = rotation_from_wxyz(msg.quaternion_wxyz)
            # position and velocity stay the decoded tuples: the agent's loop needs no array of them
            self._state = VehicleReading(msg.step, msg.time_s, msg.position_m, msg.velocity_world_mps,
                                         self._rotation, msg.armed, msg.landed, msg.holding)

    def _check(self, msg: VehicleStateMsg) -> None:
        if msg.agent != self.index:
            raise RejectedMessage(f"VehicleStateMsg.agent: {msg.agent} on vehicle {self.index}'s key")
        check_state(msg)

    @property
    def batch_link(self) -> VehicleBatchLink | None:
        """The vehicle batch this vehicle is served through (shared with the process's other agents), if any."""
        return self._batch

    def latest_state(self) -> VehicleReading | None:
        return self._state

    def link_ok(self, now_monotonic_s: float) -> bool:
        return now_monotonic_s - self._last_rx < LINK_TIMEOUT_S

    def _send(self, msg: CommandMsg) -> None:
        if self._batch is not None:
            self._batch.send(msg)
        else:
            self._cmd.put(encode(msg))
        self._counters.sent += 1

    def send_velocity(self, velocity_world_mps: np.ndarray, yaw_rate_rps: float, *, step: int, time_s: float) -> None:
        x, y, z = velocity_world_mps
        v = (float(x), float(y), float(z))
        self._send(CommandMsg(agent=self.index, step=step, time_s=time_s, mode="velocity",
                              velocity_world_mps=v, yaw_rate_rps=float(yaw_rate_rps)))

    def hold(self, *, step: int, time_s: float) -> None:
        self._send(CommandMsg(agent=self.index, step=step, time_s=time_s, mode="hold"))

    def arm(self) -> None:
        self._send(CommandMsg(agent=self.index, step=0, time_s=0.0, mode="arm"))

    def takeoff(self, altitude_m: float) -> None:
        self._send(CommandMsg(agent=self.index, step=0, time_s=0.0, mode="takeoff", altitude_m=altitude_m))

    def land(self) -> None:
        self._send(CommandMsg(agent=self.index, step=0, time_s=0.0, mode="land"))

    def close(self) -> None:
        if self._batch is not None:
            self._batch.flush()  # a final hold or land queued in this iteration must still leave


class GeometricSensing:
    """Synthetic bearings/ranges for agent i from `vehicle/i/sense` (the world computes them from truth)."""

    def __init__(self, transport: Transport, keys: Keys, index: int, counters: Counters,
                 wakeup: asyncio.Event | None = None, count: int | None = None,
                 batch: VehicleBatchLink | None = None) -> None:
        self.index = index
        self._counters = counters
        self._count = count
        self._batch = batch
        self._inbox = None
        if batch is None:
            self._inbox = transport.subscribe(keys.vehicle_sense(index), maxlen=8,
                                              inbox=transport.inbox(8, wakeup, notify=wakeup is not None))
        self._taken: tuple | None = None
        self._latest: SenseReading | None = None

    def poll(self) -> None:
        if self._batch is not None:
            self._batch.poll()
            newest = self._batch.senses.get(self.index)
            if newest is not None and newest is not self._taken:
                self._taken = newest
                self._convert(*newest)
            return
        for item in self._inbox.drain():
            msg = decode_counted(item.payload, SenseMsg, self._counters, agent_count=self._count, check=self._check)
            if msg is not None:
                self._convert(item.received_monotonic_s, msg)

    def _convert(self, received_s: float, msg: SenseMsg) -> None:
        measurements = []
        for m in msg.measurements:
            x, y, z = m.bearing_body
            n = math.sqrt(x * x + y * y + z * z)
            measurements.append(Measurement(m.neighbour, (x / n, y / n, z / n), m.range_m))  # floats: no array per row
        self._latest = SenseReading(msg.step, msg.time_s, tuple(measurements), received_s)

    def _check(self, msg: SenseMsg) -> None:
        if msg.agent != self.index:
            raise RejectedMessage(f"SenseMsg.agent: {msg.agent} on agent {self.index}'s key")
        check_sense(msg)

    def latest(self) -> SenseReading | None:
        return self._latest
