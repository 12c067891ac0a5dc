"""Typed payloads of every key (msgspec structs, MessagePack on the wire) and their validation."""

from __future__ import annotations

import math
from typing import Any

import msgspec

SCHEMA_VERSION = 1
MAX_ABS_VALUE = 1.0e6  # |x| above this in any float field is rejected (metres, m/s, rad/s...)
MAX_AGENT_ID = 100_000

Vec3 = tuple[float, float, float]


class Message(msgspec.Struct, kw_only=True, omit_defaults=False):
    """Base of every payload: `v` is the schema version, checked on decode."""

    v: int = SCHEMA_VERSION


class ClockTick(Message, kw_only=True):
    """`world/clock`: sim step k starts at time_s; agents act on it (lockstep) or follow it."""

    step: int
    time_s: float
    dt_s: float
    lockstep: bool = True


class VehicleStateMsg(Message, kw_only=True):
    """`vehicle/<i>/state`: own odometry, attitude and IMU, as an autopilot reports it."""

    agent: int
    step: int
    time_s: float
    position_m: Vec3
    velocity_world_mps: Vec3
    quaternion_wxyz: tuple[float, float, float, float]
    angular_velocity_body_rps: Vec3
    specific_force_body_mps2: Vec3
    armed: bool = True
    landed: bool = False
    holding: bool = False


class RelativeMeasurement(msgspec.Struct, kw_only=True, array_like=True):
    """One neighbour as seen by the observer: unit bearing in the observer's body frame, range or NaN."""

    neighbour: int
    bearing_body: Vec3
    range_m: float = math.nan


class SenseMsg(Message, kw_only=True):
    """`vehicle/<i>/sense`: synthetic relative measurements for agent i (geometric sensing)."""

    agent: int
    step: int
    time_s: float
    measurements: list[RelativeMeasurement]


class CommandMsg(Message, kw_only=True):
    """`vehicle/<i>/cmd`: a setpoint. mode: velocity | hold | takeoff | land | arm | disarm."""

    agent: int
    step: int
    time_s: float
    mode: str = "velocity"
    velocity_world_mps: Vec3 = (0.0, 0.0, 0.0)
    yaw_rate_rps: float = 0.0
    altitude_m: float = 0.0


class SharedBearing(msgspec.Struct, kw_only=True, array_like=True):
    """Agent i's own measured bearing to neighbour j, in the world frame (t~_ij, Tron eq. 20)."""

    neighbour: int
    bearing_world: Vec3
    range_m: float = math.nan


class ShareMsg(Message, kw_only=True):
    """`agent/<i>/share`: what neighbours need from agent i at step `step` (seq increases by one per publish)."""

    agent: int
    step: int
    seq: int
    time_s: float
    bearings: list[SharedBearing]
    velocity_world_mps: Vec3 = (0.0, 0.0, 0.0)


class Counters(msgspec.Struct, kw_only=True):
    """Message and loop counters an agent reports."""

    sent: int = 0
    received: int = 0
    dropped_injected: int = 0
    dropped_overflow: int = 0
    decode_errors: int = 0
    rejected: int = 0
    ticks: int = 0
    deadline_misses: int = 0


class StatusMsg(Message, kw_only=True):
    """`agent/<i>/status`: health for the supervisor. state: starting | ready | running | holding | stopped."""

    agent: int
    step: int
    time_s: float
    state: str
    counters: Counters
    live_neighbours: list[int]
    loop_ms_p50: float = 0.0
    loop_ms_max: float = 0.0
    final: bool = False


class TruthMsg(Message, kw_only=True):
    """`world/truth`: every vehicle's pose and velocity at a step (index = vehicle id)."""

    step: int
    time_s: float
    positions_m: list[Vec3]
    velocities_world_mps: list[Vec3]
    quaternions_wxyz: list[tuple[float, float, float, float]]
    holding: list[bool]


class OpsMsg(Message, kw_only=True):
    """`ops/<verb>`: operator commands (start, stop, leader velocity...)."""

    verb: str
    time_s: float = 0.0
    velocity_world_mps: Vec3 = (0.0, 0.0, 0.0)
    agents: list[int] = []


class DecodeError(ValueError):
    """Bytes that are not a valid message of the expected type (counted as decode_errors)."""


class RejectedMessage(ValueError):
    """A well-formed message whose content is unusable: wrong schema version, non-finite or huge values, bad ids."""


_ENCODER = msgspec.msgpack.Encoder()
_DECODERS: dict[type, msgspec.msgpack.Decoder] = {}


def encode(message: Message) -> bytes:
    """Message -> MessagePack bytes."""
    return _ENCODER.encode(message)


def decode(payload: bytes, kind: type[Message], *, agent_count: int | None = None) -> Any:
    """Bytes -> message of `kind`, validated. Raises DecodeError (bytes) or RejectedMessage (content)."""
    decoder = _DECODERS.get(kind)
    if decoder is None:
        decoder = _DECODERS[kind] = msgspec.msgpack.Decoder(kind)
    try:
        message = decoder.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError, ValueError, TypeError) as exc:
        raise DecodeError(f"{kind.__name__}: {exc}") from None
    validate(message, agent_count=agent_count)
    return message


def validate(message: Message, *, agent_count: int | None = None) -> None:
    """Raise RejectedMessage naming the field when a value is unusable."""
    if message.v != SCHEMA_VERSION:
        raise RejectedMessage(f"{type(message).__name__}.v: schema version {message.v}, expected {SCHEMA_VERSION}")
    limit = agent_count if agent_count is not None else MAX_AGENT_ID
    for name in message.__struct_fields__:
        _check_value(type(message).__name__ + "." + name, getattr(message, name), limit)


def _check_value(path: str, value: Any, id_limit: int) -> None:
    if isinstance(value, bool):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            if path.endswith("range_m") and math.isnan(value):
                return  # NaN range means "not measured"
            raise RejectedMessage(f"{path}: non-finite value {value}")
        if abs(value) > MAX_ABS_VALUE:
            raise RejectedMessage(f"{path}: |{value}| exceeds {MAX_ABS_VALUE}")
    elif isinstance(value, int):
        if path.endswith((".agent", ".neighbour")) and not 0 <= value < id_limit:
            raise RejectedMessage(f"{path}: id {value} outside [0, {id_limit})")
        if path.endswith((".step", ".seq")) and value < 0:
            raise RejectedMessage(f"{path}: negative {value}")
    elif isinstance(value, (tuple, list)):
        for k, item in enumerate(value):
            _check_value(f"{path}[{k}]", item, id_limit)
    elif isinstance(value, msgspec.Struct):
        for name in value.__struct_fields__:
            _check_value(f"{path}.{name}", getattr(value, name), id_limit)


class WorldStatusMsg(Message, kw_only=True):
    """`world/status`: the world's own counters; `final` once the run's duration is reached."""

    step: int
    time_s: float
    wall_s: float
    realtime_factor: float
    published: int = 0
    commands: int = 0
    late_commands: int = 0
    decode_errors: int = 0
    rejected: int = 0
    watchdog_holds: int = 0
    step_overruns: int = 0
    final: bool = False
