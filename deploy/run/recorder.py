"""Every message of a run into an MCAP file: JSON with a JSON Schema per key (Foxglove reads it), undecodable bytes
kept raw; log and publish times on the run's clock (sim time in lockstep, wall time in realtime)."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import msgspec
from mcap.writer import Writer

from deploy.view.foxglove_scene import FoxgloveScene, SceneSpec, foxglove_schema
from transport.messages import (CameraMsg, ClockTick, CommandBatchMsg, CommandMsg, CompressedFrameMsg, DecodeError,
                                DetectionsMsg, Message, OpsMsg, RejectedMessage, SenseMsg, ShareBatchMsg, ShareMsg,
                                StatusMsg, TruthMsg, VehicleBatchMsg, VehicleStateMsg, WorldStatusMsg, decode)

# last two key chunks (or last one) -> payload type
_TYPES: dict[str, type[Message]] = {
    "world/clock": ClockTick, "world/truth": TruthMsg, "world/status": WorldStatusMsg,
    "state": VehicleStateMsg, "sense": SenseMsg, "cmd": CommandMsg, "share": ShareMsg, "status": StatusMsg,
    "camera": CameraMsg, "mavlink_cmd": CommandMsg, "reported": VehicleStateMsg,
    "camera_jpeg": CompressedFrameMsg, "detections": DetectionsMsg,
}
_BATCH_TYPES: dict[str, type[Message]] = {"state": VehicleBatchMsg, "cmd": CommandBatchMsg, "share": ShareBatchMsg}
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"  # what msgspec emits (prefixItems)


def message_type(key: str) -> type[Message] | None:
    """The payload type carried on `key` (zf/<swarm>/...), or None."""
    parts = key.split("/")
    if len(parts) >= 4 and parts[2] == "world":
        return _TYPES.get("world/" + parts[3])
    if len(parts) >= 3 and parts[2] == "ops":
        return OpsMsg
    if len(parts) >= 5 and parts[2] == "batch":
        return _BATCH_TYPES.get(parts[-1])
    return _TYPES.get(parts[-1])


def _allow_null_where_unbounded(node: Any) -> None:
    """A float without both bounds may be NaN or infinite (ranges: NaN = not measured), which JSON writes as null."""
    if isinstance(node, list):
        for item in node:
            _allow_null_where_unbounded(item)
        return
    if not isinstance(node, dict):
        return
    if node.get("type") == "number" and not (({"minimum", "exclusiveMinimum"} & node.keys())
                                             and ({"maximum", "exclusiveMaximum"} & node.keys())):
        node["type"] = ["number", "null"]
        if isinstance(node.get("default"), float) and not math.isfinite(node["default"]):
            node["default"] = None  # as the JSON encoder writes it
    for value in node.values():
        _allow_null_where_unbounded(value)


def json_schema(kind: type[Message]) -> dict[str, Any]:
    """The JSON Schema of `kind` as recorded: msgspec's, with the root inlined (an object with its properties, as
    Foxglove requires; nested structs stay in $defs) and null allowed where the encoder writes NaN or inf."""
    schema = msgspec.json.schema(kind)
    defs = schema.pop("$defs", {})
    root = defs[schema.pop("$ref").rsplit("/", 1)[-1]]
    out = {"$schema": JSON_SCHEMA_DIALECT, **root, **schema}
    if defs:
        out["$defs"] = defs  # the root's own entry stays too: a struct may refer to its own kind
    _allow_null_where_unbounded(out)
    return out


def stamp_s(message: Message) -> float | None:
    """The sender's own time of `message` (its time_s; a batch's newest), or None where it has none."""
    if isinstance(message, CommandBatchMsg):
        return max((c.time_s for c in message.commands), default=None)
    if isinstance(message, ShareBatchMsg):
        return max((s.time_s for s in message.shares), default=None)
    if isinstance(message, OpsMsg):  # the supervisor's, sent without a time
        return None
    return getattr(message, "time_s", None)


def _ns(seconds: float) -> int:
    return max(0, round(seconds * 1e9))


class Recorder:
    """Writes each (key, payload, receive time) to MCAP; call `close()` to finish the file.

    log_time is when the recorder received a message, publish_time when its sender stamped it, both on the run's
    clock; a message without a stamp of its own (ops/*, an empty batch, raw bytes) has publish_time = log_time.
    Lockstep (ns of sim time): log_time is the sim time at receipt, the newest `world/clock` time received, but
    never before the message's own stamp (time_s; a batch's newest) nor before the channel's previous message;
    a message received after a later step began (a late command, one overtaken on the way) shows
    log_time > publish_time.
    With a `scene`, world/truth (or vehicle states) and camera frames also become foxglove.* channels under
    <prefix>/foxglove/ (deploy/view/foxglove_scene.py), each message at the log and publish time of the one it came from.
    Realtime (Unix ns): log_time is the receive time; publish_time is the stamp moved onto that clock by the
    smallest (receive - stamp) seen on its channel (its fastest delivery counts as instant): every sender stamps
    with its own clock (the world's sim time, an agent process's monotonic time), hence one offset per channel.
    """

    def __init__(self, path: Path, *, lockstep: bool = False, scene: SceneSpec | None = None) -> None:
        self.path = path
        self.lockstep = lockstep
        self._file = open(path, "wb")
        self._writer = Writer(self._file)
        self._writer.start(profile="", library="zenflock")
        self._schemas: dict[type | str | None, int] = {}
        self._scene = FoxgloveScene(scene) if scene is not None else None
        self._channels: dict[str, int] = {}
        self._last_log_ns: dict[int, int] = {}  # lockstep: per channel
        self._offset_ns: dict[int, int] = {}  # realtime: per channel, receive - stamp (min)
        self._sim_now_ns = 0
        self._wall_minus_monotonic_ns = time.time_ns() - time.monotonic_ns()
        self._json = msgspec.json.Encoder()
        self.messages = 0
        self.raw = 0
        self._closed = False

    def _channel(self, key: str, kind: type[Message] | None, raw: bool) -> int:
        topic = key + ("#raw" if raw else "")
        channel = self._channels.get(topic)
        if channel is not None:
            return channel
        if raw or kind is None:
            schema_id, encoding = 0, "application/octet-stream"
        else:
            schema_id = self._schemas.get(kind)
            if schema_id is None:
                schema_id = self._schemas[kind] = self._writer.register_schema(
                    name=f"zenflock.{kind.__name__}", encoding="jsonschema", data=msgspec.json.encode(json_schema(kind)))
            encoding = "json"
        channel = self._channels[topic] = self._writer.register_channel(topic, encoding, schema_id)
        return channel

    def _times_ns(self, channel: int, stamp: float | None, received_monotonic_s: float) -> tuple[int, int]:
        """(log_time, publish_time) of one message, see the class docstring."""
        stamp_ns = _ns(stamp) if stamp is not None and math.isfinite(stamp) else None
        if self.lockstep:
            log_ns = max(self._sim_now_ns, stamp_ns or 0, self._last_log_ns.get(channel, 0))
            self._last_log_ns[channel] = log_ns
            return log_ns, log_ns if stamp_ns is None else stamp_ns
        log_ns = round(received_monotonic_s * 1e9) + self._wall_minus_monotonic_ns
        if stamp_ns is None:
            return log_ns, log_ns
        offset = min(self._offset_ns.get(channel, log_ns - stamp_ns), log_ns - stamp_ns)
        self._offset_ns[channel] = offset
        return log_ns, max(0, stamp_ns + offset)

    def record(self, key: str, payload: bytes, received_monotonic_s: float) -> None:
        """One message as received (time.monotonic() seconds at receipt)."""
        kind = message_type(key)
        data, raw, stamp = payload, True, None
        if kind is not None:
            try:
                message = decode(payload, kind)
                data, raw, stamp = self._json.encode(message), False, stamp_s(message)
                if isinstance(message, ClockTick):
                    self._sim_now_ns = max(self._sim_now_ns, _ns(message.time_s))
            except (DecodeError, RejectedMessage):
                pass
        channel = self._channel(key, kind, raw)
        log_ns, publish_ns = self._times_ns(channel, stamp, received_monotonic_s)
        self._writer.add_message(channel, log_time=log_ns, data=data, publish_time=publish_ns, sequence=self.messages)
        self.messages += 1
        self.raw += raw
        if self._scene is not None and not raw:
            for topic, name, payload in self._scene.observe(message, publish_ns):
                self._writer.add_message(self._foxglove_channel(topic, name), log_time=log_ns, publish_time=publish_ns,
                                         data=self._json.encode(payload), sequence=self.messages)
                self.messages += 1

    def _foxglove_channel(self, topic: str, name: str) -> int:
        """The channel of a foxglove.<name> topic: its published JSON schema, JSON messages."""
        channel = self._channels.get(topic)
        if channel is None:
            schema_id = self._schemas.get("foxglove." + name)
            if schema_id is None:
                schema_id = self._schemas["foxglove." + name] = self._writer.register_schema(
                    name="foxglove." + name, encoding="jsonschema", data=foxglove_schema(name))
            channel = self._channels[topic] = self._writer.register_channel(topic, "json", schema_id)
        return channel

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.finish()
            self._file.close()
