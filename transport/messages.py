"""Typed payloads of every key (msgspec structs, MessagePack on the wire) and their validation."""

from __future__ import annotations

import math
import re
from typing import Annotated, Any

import msgspec

SCHEMA_VERSION = 1
MAX_ABS_VALUE = 1.0e6  # |x| above this in any float field is rejected (metres, m/s, rad/s...)
MAX_AGENT_ID = 100_000

# Bounds live in the schema, so msgspec checks them while decoding (NaN fails `>=`, inf fails `<=`).
Real = Annotated[float, msgspec.Meta(ge=-MAX_ABS_VALUE, le=MAX_ABS_VALUE)]
Vec3 = tuple[Real, Real, Real]
Quat = tuple[Real, Real, Real, Real]
AgentId = Annotated[int, msgspec.Meta(ge=0, lt=MAX_AGENT_ID)]
Step = Annotated[int, msgspec.Meta(ge=0)]


class Message(msgspec.Struct, kw_only=True, omit_defaults=False):
    """Base of every payload: `v` is the schema version, checked on decode."""

    v: int = SCHEMA_VERSION


class ClockTick(Message, kw_only=True):
    """`world/clock`: sim step k starts at time_s; agents act on it (lockstep) or follow it."""

    step: Step
    time_s: Real
    dt_s: Annotated[float, msgspec.Meta(gt=0, le=MAX_ABS_VALUE)]
    lockstep: bool = True


class VehicleStateMsg(Message, kw_only=True):
    """`vehicle/<i>/state`: own odometry, attitude and IMU, as an autopilot reports it."""

    agent: AgentId
    step: Step
    time_s: Real
    position_m: Vec3
    velocity_world_mps: Vec3
    quaternion_wxyz: Quat
    angular_velocity_body_rps: Vec3
    specific_force_body_mps2: Vec3
    armed: bool = True
    landed: bool = False
    holding: bool = False
    # the attitude's instant on the vehicle's autopilot clock (s since its boot; -1: not known): an external world
    # stamps what it measures from this report with it (SenseMsg.vehicle_time_s)
    vehicle_time_s: Real = -1.0


class RelativeMeasurement(msgspec.Struct, kw_only=True, array_like=True):
    """One neighbour as seen by the observer: unit bearing in the observer's body frame, range or NaN."""

    neighbour: AgentId
    bearing_body: Vec3
    range_m: float = math.nan


class SensedRobot(msgspec.Struct, kw_only=True, array_like=True):
    """One robot the proximity sensor sees (formation neighbour or not): unit bearing in the observer's body frame and
    range. Its fields are unbounded here on purpose: the receiver checks each entry and drops (and counts) a bad
    one alone (agent.links.sim.sense_reading), so one bad entry does not cost the robot its whole sense."""

    neighbour: int
    bearing_body: tuple[float, float, float]
    range_m: float


class SenseMsg(Message, kw_only=True):
    """`vehicle/<i>/sense`: synthetic relative measurements for agent i (geometric sensing): along the formation
    graph's edges (`measurements`), and of every robot within sensing.proximity_radius_m (`proximity`)."""

    agent: AgentId
    step: Step
    time_s: Real
    measurements: list[RelativeMeasurement]
    proximity: Annotated[list[SensedRobot], msgspec.Meta(max_length=MAX_AGENT_ID)] = []
    # [target]: the measurement iteration k taken at this step (-1: none) and this robot's noisy measurement of the
    # target at it, relative: a unit bearing in its body frame and a range (empty and NaN: out of sensing range)
    target_k: Annotated[int, msgspec.Meta(ge=-1)] = -1
    target_bearing_body: Annotated[list[Real], msgspec.Meta(max_length=3)] = []
    target_range_m: float = math.nan
    # the exposure on the clock of the robot's autopilot (s since its boot; -1: not known), as an autopilot-triggered
    # camera's capture is stamped (MAVLink CAMERA_TRIGGER): the attitude of that instant rotates its bearings
    vehicle_time_s: Real = -1.0


MAX_IMAGE_SIDE_PX = 4096


class CameraImage(msgspec.Struct, kw_only=True):
    """One camera's exposure: RGB pixels row-major top to bottom, pinhole K, and where the camera sits on the body.

    intrinsics_px = (fx, fy, cx, cy); mount_rotation_body_camera is the 3x3 camera (OpenCV axes) -> body rotation,
    row-major.
    """

    name: str
    width_px: Annotated[int, msgspec.Meta(ge=1, le=MAX_IMAGE_SIDE_PX)]
    height_px: Annotated[int, msgspec.Meta(ge=1, le=MAX_IMAGE_SIDE_PX)]
    intrinsics_px: tuple[Real, Real, Real, Real]
    mount_position_body_m: Vec3
    mount_rotation_body_camera: tuple[Real, Real, Real, Real, Real, Real, Real, Real, Real]
    rgb: bytes


class CameraMsg(Message, kw_only=True):
    """`vehicle/<i>/camera`: every camera of vehicle i exposed at one instant, with the attitude at exposure.

    marker_offset_body_m is where a vehicle's marker sits on its body (the same for every vehicle of the world), so
    perception can turn a marker bearing into a body-to-body one.
    """

    agent: AgentId
    step: Step
    time_s: Real
    quaternion_wxyz: Quat
    marker_offset_body_m: Vec3
    images: list[CameraImage]
    # the exposure on the clock of the vehicle's autopilot (s since its boot; -1: not known), as SenseMsg's: over
    # MAVLink the agent rotates what it sees with the attitude its autopilot reported for that instant
    vehicle_time_s: Real = -1.0
    # [target]: the measurement iteration the exposure belongs to (-1: none); the target is found in the images
    target_k: Annotated[int, msgspec.Meta(ge=-1)] = -1


class MarkerSeen(msgspec.Struct, kw_only=True, array_like=True):
    """One neighbour's marker as perception matched it in one camera's frame: the fitted ellipse (pixels, full axis
    lengths, angle of the first axis from image x in degrees) and the smoothed range the agent used."""

    neighbour: AgentId
    camera: Annotated[str, msgspec.Meta(max_length=64)]
    centre_px: tuple[Real, Real]
    axes_px: tuple[Real, Real]
    angle_deg: Real
    range_m: float = math.nan


class DetectionsMsg(Message, kw_only=True):
    """`vehicle/<i>/detections`: what agent i's perception used from its frame of `step` (the CameraMsg's step and
    time_s), one row per neighbour matched; empty when it matched none."""

    agent: AgentId
    step: Step
    time_s: Real
    detections: Annotated[list[MarkerSeen], msgspec.Meta(max_length=1024)]


class CompressedFrameMsg(Message, kw_only=True):
    """`vehicle/<i>/camera_jpeg`: one frame of robot i's own camera (the camera link), JPEG-compressed, stamped at
    capture (the agent's monotonic clock), with the attitude at capture; foxglove.CompressedImage's data and format.
    What `zenflock agent --camera log.mcap` replays."""

    agent: AgentId
    camera: Annotated[str, msgspec.Meta(max_length=64)]
    index: Step
    time_s: Real
    quaternion_wxyz: Quat = (1.0, 0.0, 0.0, 0.0)
    format: str = "jpeg"
    data: bytes


class CommandMsg(Message, kw_only=True):
    """`vehicle/<i>/cmd`: a setpoint. mode: velocity | hold | takeoff | land | arm | disarm."""

    agent: AgentId
    step: Step
    time_s: Real
    mode: str = "velocity"
    velocity_world_mps: Vec3 = (0.0, 0.0, 0.0)
    yaw_rate_rps: Real = 0.0
    altitude_m: Real = 0.0


class CommandBatchMsg(Message, kw_only=True):
    """`batch/<first>-<last>/cmd`: the setpoints agents first..last of one process sent since the last batch,
    in the order they were sent (each CommandMsg names its vehicle, which must lie in first..last)."""

    first: AgentId
    last: AgentId
    commands: list[CommandMsg]


class VehicleBatchMsg(Message, kw_only=True):
    """`batch/<first>-<last>/state`: one step's `vehicle/<i>/state` and `/sense` of vehicles first..last.

    One message per agent process and step instead of two per vehicle: a 50-agent process then takes one
    sample per step, and the world makes one put per process. senses is empty when the world renders cameras.
    """

    first: AgentId
    last: AgentId
    step: Step
    time_s: Real
    states: list[VehicleStateMsg]
    senses: list[SenseMsg] = []


class SharedBearing(msgspec.Struct, kw_only=True, array_like=True):
    """Agent i's own measured bearing to neighbour j, in the world frame (t~_ij, Tron eq. 20)."""

    neighbour: AgentId
    bearing_world: Vec3
    range_m: float = math.nan


MAX_SHARE_NAMES = 16
MAX_SHARE_FLOATS = 64
ShareName = Annotated[str, msgspec.Meta(pattern=r"^[A-Za-z_][A-Za-z0-9_.]{0,31}$")]
ShareValues = Annotated[dict[ShareName, Annotated[list[Real], msgspec.Meta(max_length=MAX_SHARE_FLOATS)]],
                        msgspec.Meta(max_length=MAX_SHARE_NAMES)]


class ShareMsg(Message, kw_only=True):
    """`agent/<i>/share`: what neighbours need from agent i at step `step` (seq increases by one per publish):
    its measured bearings, and `values`, what its law and estimators share (agent.algorithm: at most 16 names,
    64 finite floats each)."""

    agent: AgentId
    step: Step
    seq: Step
    time_s: Real
    bearings: list[SharedBearing]
    velocity_world_mps: Vec3 = (0.0, 0.0, 0.0)
    values: ShareValues = {}


class ShareBatchMsg(Message, kw_only=True):
    """`batch/<first>-<last>/share`: the shares agents first..last of one process published in one tick.

    What `agent/<i>/share` carries, one message per process instead of one per agent: each ShareMsg
    names its agent, which must lie in first..last.
    """

    first: AgentId
    last: AgentId
    shares: list[ShareMsg]


class ShareBatchEnvelope(Message, kw_only=True):
    """A ShareBatchMsg as its receiver first reads it: the batch's own fields, each share left encoded. A process
    decodes only the shares of the senders it follows (issue 35: a neighbour process's batch of 100 shares decoded
    whole took 375 µs, of which a process following a third of its senders needs 195)."""

    first: AgentId
    last: AgentId
    shares: list[msgspec.Raw]


class ShareSender(msgspec.Struct, kw_only=True):
    """The `agent` of an encoded ShareMsg, read without the rest (any int: the receiver checks it)."""

    agent: int


class Counters(msgspec.Struct, kw_only=True):
    """Message and loop counters an agent reports."""

    sent: Step = 0
    received: Step = 0
    dropped_injected: int = 0
    dropped_partition: int = 0
    dropped_overflow: int = 0
    decode_errors: int = 0
    rejected: int = 0
    ticks: int = 0
    deadline_misses: int = 0
    plugin_errors: int = 0  # ticks on which the law or an estimator raised or returned something unusable
    superseded: int = 0  # inputs a newer one replaced before the loop read them, not decoded (vehicle batches)


class HoldSpan(msgspec.Struct, array_like=True):
    """A time an agent held (its clock's s): from start_s to end_s, and why."""

    start_s: Real
    end_s: Real
    reason: Annotated[str, msgspec.Meta(max_length=200)] = ""


class StatusMsg(Message, kw_only=True):
    """`agent/<i>/status`: health for the supervisor. state: starting | ready | running | holding | stopped."""

    agent: AgentId
    step: Step
    time_s: Real
    state: str
    counters: Counters
    live_neighbours: list[AgentId]
    loop_ms_p50: Real = 0.0
    loop_ms_max: Real = 0.0
    final: bool = False
    reason: str = ""  # why the agent holds, when it does
    perception_ms_per_frame: Real = 0.0  # vision: mean time to turn one exposure into measurements
    frames_skipped: int = 0  # vision: frames replaced by a newer one before perception got to them
    perception_errors: int = 0  # vision: frames perception failed on (dropped, counted)
    # [estimation]: the agent's own estimates, at `step`: R_i (common frame -> its odometry, row-major 9 floats) and
    # its position in the common frame; empty when not estimated
    estimated_rotation: Annotated[list[Real], msgspec.Meta(max_length=9)] = []
    estimated_position_m: Annotated[list[Real], msgspec.Meta(max_length=3)] = []
    # flocking / safety cbf: median and p99 of the recent QP solve times (ms) and how many QPs were solved
    qp_ms_p50: Real = 0.0
    qp_ms_p99: Real = 0.0
    qp_solves: Annotated[int, msgspec.Meta(ge=0)] = 0
    # the agent's latest holds after it had started running (the newest 16; an open one ends at time_s)
    holds: Annotated[list[HoldSpan], msgspec.Meta(max_length=16)] = []


class TruthMsg(Message, kw_only=True):
    """`world/truth`: every vehicle's pose and velocity at a step (index = vehicle id)."""

    step: Step
    time_s: Real
    positions_m: list[Vec3]
    velocities_world_mps: list[Vec3]
    quaternions_wxyz: list[Quat]
    holding: list[bool]
    # [target]: the true target (x, y) and the latest measurement iteration k (-1 before the first); empty without
    target_m: Annotated[list[Real], msgspec.Meta(max_length=3)] = []
    target_k: Annotated[int, msgspec.Meta(ge=-1)] = -1
    # the least distance between two vehicles over every physics step since the previous truth (-1: not tracked)
    closest_pair_m: Real = -1.0


class OpsMsg(Message, kw_only=True):
    """`ops/<verb>`: operator commands (start, stop, leader velocity...)."""

    verb: str
    time_s: Real = 0.0
    velocity_world_mps: Vec3 = (0.0, 0.0, 0.0)
    agents: list[AgentId] = []
    groups: list[list[AgentId]] = []  # ops/partition: agents in different groups hear nothing from each other


class DecodeError(ValueError):
    """Bytes that are not a valid message of the expected type (counted as decode_errors)."""


class RejectedMessage(ValueError):
    """A well-formed message whose content is unusable: wrong schema version, non-finite or huge values, bad ids."""


_ENCODER = msgspec.msgpack.Encoder()
_DECODERS: dict[type, msgspec.msgpack.Decoder] = {}


def encode(message: Message) -> bytes:
    """Message -> MessagePack bytes."""
    return _ENCODER.encode(message)


_BOUND_FAILURE = re.compile(r"^Expected `(?:float|int)` (?:<=|>=|<|>) ")


def _field_path(kind: type, error: str) -> str:
    """msgspec's '... - at `$.a[0].b`' -> 'Kind.a[0].b: ...'."""
    text, _, where = error.rpartition(" - at `")
    path = where.rstrip("`").removeprefix("$").lstrip(".") if where else ""
    return f"{kind.__name__}{'.' if path and not path.startswith('[') else ''}{path}: {text or error}"


def decode(payload: bytes, kind: type[Message], *, agent_count: int | None = None) -> Any:
    """Bytes -> message of `kind`, validated. Raises DecodeError (bytes) or RejectedMessage (content).

    Types and value bounds (finite, |x| <= MAX_ABS_VALUE, ids >= 0) are checked by msgspec while
    decoding; a bound failure is `rejected`, anything else `decode_errors`.
    """
    message = decode_nested(payload, kind)
    validate(message, agent_count=agent_count)
    return message


def decode_nested(payload: bytes | msgspec.Raw, kind: type[Message]) -> Any:
    """decode() without validate(): for a message read out of another (a ShareBatchEnvelope's share), whose receiver
    checks what validate() would (agent.shares.check_nested_share). The same errors for the schema and bounds."""
    decoder = _DECODERS.get(kind)
    if decoder is None:
        decoder = _DECODERS[kind] = msgspec.msgpack.Decoder(kind)
    try:
        return decoder.decode(payload)
    except msgspec.ValidationError as exc:
        text = str(exc)
        if _BOUND_FAILURE.match(text):
            raise RejectedMessage(_field_path(kind, text)) from None
        raise DecodeError(_field_path(kind, text)) from None
    except (msgspec.DecodeError, ValueError, TypeError) as exc:
        raise DecodeError(f"{kind.__name__}: {exc}") from None


_SENDER = msgspec.msgpack.Decoder(ShareSender)


def share_sender(share: msgspec.Raw) -> int | None:
    """The sender (`agent`) of an encoded ShareMsg, or None when that cannot be read."""
    try:
        return _SENDER.decode(share).agent
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None


def decode_counted(payload: bytes, kind: type[Message], counters: Any, *, agent_count: int | None = None,
                   check=None) -> Any:
    """decode() for a receive path: the message, or None after counting it in counters.decode_errors or
    counters.rejected. `check(message)` may raise RejectedMessage for what only the receiver knows."""
    try:
        message = decode(payload, kind, agent_count=agent_count)
        if check is not None:
            check(message)
        return message
    except DecodeError:
        counters.decode_errors += 1
    except RejectedMessage:
        counters.rejected += 1
    return None


def validate(message: Message, *, agent_count: int | None = None) -> None:
    """What the schema cannot say: schema version, ids below the swarm size, ranges finite or NaN."""
    name = type(message).__name__
    if message.v != SCHEMA_VERSION:
        raise RejectedMessage(f"{name}.v: schema version {message.v}, expected {SCHEMA_VERSION}")
    agent = getattr(message, "agent", None)
    if agent_count is not None and isinstance(agent, int) and agent >= agent_count:
        raise RejectedMessage(f"{name}.agent: id {agent} outside [0, {agent_count})")
    rows = (getattr(message, "measurements", None) or getattr(message, "bearings", None)
            or getattr(message, "detections", None) or ())
    for k, row in enumerate(rows):
        if agent_count is not None and row.neighbour >= agent_count:
            raise RejectedMessage(f"{name}[{k}].neighbour: id {row.neighbour} outside [0, {agent_count})")
        r = row.range_m
        if r == r and not (0.0 <= r <= MAX_ABS_VALUE):  # NaN means "not measured"
            raise RejectedMessage(f"{name}[{k}].range_m: {r} is not a range in [0, {MAX_ABS_VALUE}]")


class WorldStatusMsg(Message, kw_only=True):
    """`world/status`: the world's own counters; `final` once the run's duration is reached."""

    step: Step
    time_s: Real
    wall_s: Real
    realtime_factor: Real
    published: int = 0
    commands: int = 0
    late_commands: int = 0
    commands_missed: int = 0           # lockstep: a live agent's command not in when the deadline passed (per step)
    decode_errors: int = 0
    rejected: int = 0
    watchdog_holds: int = 0
    step_overruns: int = 0             # realtime: steps begun more than a control period late
    longest_step_gap_s: Real = 0.0     # longest wall time between two steps
    stall_s: Real = 0.0                # wall time of the gaps between steps longer than a step may take (+0.5 s)
    camera_frames: int = 0             # vision mode: images rendered
    render_ms_per_frame: Real = 0.0
    steps_skipped: int = 0             # external vehicles: wall-clock steps the world had no time for (not measured)
    # realtime vision: exposures due that the world had no time to draw (not rendered): while its render thread drew
    # the last, or in the steps a world of external vehicles dropped
    camera_exposures_dropped: int = 0
    hidden: list[AgentId] = []         # vision: vehicles whose marker is hidden from every camera (fault)
    final: bool = False
