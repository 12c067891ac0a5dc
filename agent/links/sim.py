"""The per-robot link to a vehicle simulated by the world process: state from `vehicle/<i>/state`, setpoints to
`vehicle/<i>/cmd`, synthetic measurements from `vehicle/<i>/sense` (no MuJoCo here: the world is another process)."""

from __future__ import annotations

import math

import numpy as np

from agent.links.readings import NO_SENSING_STATS, Measurement, SenseReading, SensingStats, VehicleReading
from agent.links.receive_checks import check_unit_quaternion, rotation_from_wxyz
from transport.messages import (MAX_ABS_VALUE, SCHEMA_VERSION, CommandMsg, Counters, RejectedMessage, SenseMsg,
                                VehicleStateMsg, decode_counted, encode)

LINK_TIMEOUT_S = 2.0  # no state for this long (wall time) = link lost
SENSE_BEARING_TOLERANCE = 0.5  # a synthetic bearing is normalised on arrival; only a norm far from 1 is refused


def check_state(msg: VehicleStateMsg) -> None:
    """What a receiver checks in a vehicle's state beyond the schema (RejectedMessage naming the field)."""
    check_unit_quaternion(msg.quaternion_wxyz, "VehicleStateMsg.quaternion_wxyz")


_new_measurement = tuple.__new__  # Measurement(...) through its generated __new__ costs a Python frame per bearing
UNIT_SQUARED_NORM_TOLERANCE = 1e-12  # a bearing this close to unit (the world's are, to rounding) is kept as sent


def sense_reading(received_monotonic_s: float, msg: SenseMsg, agent_count: int | None = None) -> SenseReading:
    """A SenseMsg as the agent's reading, checked beyond the schema in the same pass (RejectedMessage naming the
    field otherwise): what transport.messages.validate checks of it (schema version, neighbour ids below
    `agent_count`, ranges in [0, MAX_ABS_VALUE] or NaN), and each bearing's norm within SENSE_BEARING_TOLERANCE of 1,
    normalised unless it is unit to rounding; kept as floats. A bad proximity entry is dropped alone
    (proximity_entries) and counted in the reading's rejected_entries."""
    if msg.v != SCHEMA_VERSION:
        raise RejectedMessage(f"SenseMsg.v: schema version {msg.v}, expected {SCHEMA_VERSION}")
    low, high = (1.0 - SENSE_BEARING_TOLERANCE) ** 2, (1.0 + SENSE_BEARING_TOLERANCE) ** 2
    count = math.inf if agent_count is None else agent_count
    measurements = []
    for k, m in enumerate(msg.measurements):
        j, bearing, r = m.neighbour, m.bearing_body, m.range_m
        if j >= count:
            raise RejectedMessage(f"SenseMsg[{k}].neighbour: id {j} outside [0, {agent_count})")
        if r == r and not 0.0 <= r <= MAX_ABS_VALUE:  # NaN means "not measured"
            raise RejectedMessage(f"SenseMsg[{k}].range_m: {r} is not a range in [0, {MAX_ABS_VALUE}]")
        x, y, z = bearing
        squared = x * x + y * y + z * z
        if not low <= squared <= high:  # NaN fails too
            raise RejectedMessage(f"SenseMsg.measurements.bearing_body: norm {math.sqrt(squared):.3g} is not ~1")
        if not -UNIT_SQUARED_NORM_TOLERANCE < squared - 1.0 < UNIT_SQUARED_NORM_TOLERANCE:
            n = math.sqrt(squared)
            bearing = (x / n, y / n, z / n)
        measurements.append(_new_measurement(Measurement, (j, bearing, r, math.nan)))
    bearing, range_m = target_relative(msg.target_bearing_body, msg.target_range_m, "SenseMsg")
    proximity, rejected = proximity_entries(msg, count, low, high) if msg.proximity else ((), 0)
    return SenseReading(msg.step, msg.time_s, tuple(measurements), received_monotonic_s,
                        target_k=msg.target_k, target_bearing_body=bearing, target_range_m=range_m,
                        vehicle_time_s=msg.vehicle_time_s, proximity=proximity, rejected_entries=rejected)


def proximity_entries(msg: SenseMsg, count: float, low: float, high: float) -> tuple[tuple[Measurement, ...], int]:
    """The sense's proximity list as Measurements, and how many entries were dropped: an entry whose id is not
    another robot's in [0, count), whose range is not in (0, MAX_ABS_VALUE] or whose bearing's squared norm is
    outside [low, high] (NaN fails every test) is left out alone; the rest of the sense stands."""
    kept, rejected, me = [], 0, msg.agent
    for entry in msg.proximity:
        j, (x, y, z), r = entry.neighbour, entry.bearing_body, entry.range_m
        squared = x * x + y * y + z * z
        if not (0 <= j < count and j != me and 0.0 < r <= MAX_ABS_VALUE and low <= squared <= high):
            rejected += 1
            continue
        if not -UNIT_SQUARED_NORM_TOLERANCE < squared - 1.0 < UNIT_SQUARED_NORM_TOLERANCE:
            n = math.sqrt(squared)
            x, y, z = x / n, y / n, z / n
        kept.append(_new_measurement(Measurement, (j, (x, y, z), r, math.nan)))
    return tuple(kept), rejected


def target_relative(bearing_body, range_m: float, what: str) -> tuple[tuple[float, ...], float]:
    """A [target] measurement's unit bearing and range as a reading holds them ((), nan: none), checked
    (RejectedMessage naming the field): 3 components of norm ~1 (normalised) with a range in (0, MAX_ABS_VALUE]."""
    if not bearing_body:
        return (), math.nan
    if len(bearing_body) != 3:
        raise RejectedMessage(f"{what}.target_bearing_body: {len(bearing_body)} components, expected 3 or none")
    x, y, z = bearing_body
    norm = math.sqrt(x * x + y * y + z * z)
    if not abs(norm - 1.0) <= SENSE_BEARING_TOLERANCE:
        raise RejectedMessage(f"{what}.target_bearing_body: norm {norm:.3g} is not ~1")
    if not 0.0 < range_m <= MAX_ABS_VALUE:  # NaN fails too
        raise RejectedMessage(f"{what}.target_range_m: {range_m} is not a range in (0, {MAX_ABS_VALUE}]")
    return (x / norm, y / norm, z / norm), float(range_m)


class StateReadings:
    """Checked VehicleStateMsgs of one vehicle turned into VehicleReadings; a rotation is converted once per attitude."""

    def __init__(self) -> None:
        self.state: VehicleReading | None = None
        self.last_rx_monotonic_s = -np.inf
        self._quaternion: tuple | None = None
        self._rotation = np.eye(3)

    def take(self, received_monotonic_s: float, msg: VehicleStateMsg) -> None:
        self.last_rx_monotonic_s = received_monotonic_s
        if msg.quaternion_wxyz != self._quaternion:  # a point robot never turns: convert once
            self._quaternion = msg.quaternion_wxyz
            self._rotation = rotation_from_wxyz(msg.quaternion_wxyz, "VehicleStateMsg.quaternion_wxyz")
        # position and velocity stay the decoded tuples: the agent's loop needs no array of them
        self.state = VehicleReading(msg.step, msg.time_s, msg.position_m, msg.velocity_world_mps, self._rotation,
                                    msg.armed, msg.landed, msg.holding)


class SimSetpoints:
    """The Vehicle calls of a simulated vehicle as CommandMsgs; a subclass says where they go (`_send`)."""

    index: int
    counters: Counters
    readings: StateReadings
    status_reason = ""

    async def connect(self, timeout_s: float) -> None:
        """A simulated vehicle needs no connecting: the world serves it from the start."""

    def latest_state(self) -> VehicleReading | None:
        return self.readings.state

    def attitude_at(self, vehicle_time_s: float) -> np.ndarray | None:
        return None  # state and measurements of the world come paired by step (agent.state_pairing)

    def link_ok(self, now_monotonic_s: float) -> bool:
        return now_monotonic_s - self.readings.last_rx_monotonic_s < LINK_TIMEOUT_S

    def _send(self, msg: CommandMsg) -> None:
        raise NotImplementedError

    def send_velocity(self, velocity_world_mps: np.ndarray, yaw_rate_rps: float, *, step: int, time_s: float) -> None:
        x, y, z = velocity_world_mps
        self._send(CommandMsg(agent=self.index, step=step, time_s=time_s, mode="velocity",
                              velocity_world_mps=(float(x), float(y), float(z)), yaw_rate_rps=float(yaw_rate_rps)))

    def hold(self, *, step: int, time_s: float) -> None:
        self._send(CommandMsg(agent=self.index, step=step, time_s=time_s, mode="hold"))

    def arm(self) -> None:
        self._send(CommandMsg(agent=self.index, step=0, time_s=0.0, mode="arm"))

    def takeoff(self, altitude_m: float) -> None:
        self._send(CommandMsg(agent=self.index, step=0, time_s=0.0, mode="takeoff", altitude_m=altitude_m))

    def land(self) -> None:
        self._send(CommandMsg(agent=self.index, step=0, time_s=0.0, mode="land"))


class SimVehicle(SimSetpoints):
    """Vehicle i of the MuJoCo world over its own keys (one agent per process: what a robot runs)."""

    def __init__(self, ctx) -> None:
        self.index, self.counters = ctx.config.agent_id, ctx.counters
        self._count = ctx.config.count
        self._inbox = ctx.listen(ctx.keys.vehicle_state(self.index), 8)
        self._cmd = ctx.transport.publisher(ctx.keys.vehicle_cmd(self.index))
        self.readings = StateReadings()

    def poll(self) -> None:
        newest = None
        for item in self._inbox.drain():  # every payload is checked (and counted); only the newest is used
            msg = decode_counted(item.payload, VehicleStateMsg, self.counters, agent_count=self._count,
                                 check=self._check)
            if msg is not None:
                newest = (item.received_monotonic_s, msg)
        if newest is not None:
            self.readings.take(*newest)

    def _check(self, msg: VehicleStateMsg) -> None:
        if msg.agent != self.index:
            raise RejectedMessage(f"VehicleStateMsg.agent: {msg.agent} on vehicle {self.index}'s key")
        check_state(msg)

    def _send(self, msg: CommandMsg) -> None:
        self._cmd.put(encode(msg))
        self.counters.sent += 1

    def close(self) -> None:
        pass


class GeometricSensing:
    """Synthetic bearings/ranges for agent i from `vehicle/i/sense` (the world computes them from truth)."""

    status_reason = ""

    def __init__(self, ctx) -> None:
        self.index, self._counters = ctx.config.agent_id, ctx.counters
        self._count = ctx.config.count
        self._inbox = ctx.listen(ctx.keys.vehicle_sense(self.index), 8)
        self._latest: SenseReading | None = None

    def poll(self) -> None:
        for item in self._inbox.drain():
            msg = decode_counted(item.payload, SenseMsg, self._counters, agent_count=self._count, check=self._check)
            if msg is not None:
                try:
                    self._latest = sense_reading(item.received_monotonic_s, msg, self._count)
                    self._counters.rejected += self._latest.rejected_entries
                except RejectedMessage:
                    self._counters.rejected += 1

    def _check(self, msg: SenseMsg) -> None:
        if msg.agent != self.index:
            raise RejectedMessage(f"SenseMsg.agent: {msg.agent} on agent {self.index}'s key")

    def latest(self) -> SenseReading | None:
        return self._latest

    def stats(self) -> SensingStats:
        return NO_SENSING_STATS

    def close(self) -> None:
        pass
