"""Every message of a run into an MCAP file: JSON with JSON Schema per key (Foxglove reads it), undecodable bytes kept raw."""

from __future__ import annotations

from pathlib import Path

import msgspec
from mcap.writer import Writer

from transport.messages import (CameraMsg, ClockTick, CommandBatchMsg, CommandMsg, DecodeError, Message, OpsMsg,
                                RejectedMessage, SenseMsg, ShareBatchMsg, ShareMsg, StatusMsg, TruthMsg,
                                VehicleBatchMsg, VehicleStateMsg, WorldStatusMsg, decode)

# last two key chunks (or last one) -> payload type
_TYPES: dict[str, type[Message]] = {
    "world/clock": ClockTick, "world/truth": TruthMsg, "world/status": WorldStatusMsg,
    "state": VehicleStateMsg, "sense": SenseMsg, "cmd": CommandMsg, "share": ShareMsg, "status": StatusMsg,
    "camera": CameraMsg,
}
_BATCH_TYPES: dict[str, type[Message]] = {"state": VehicleBatchMsg, "cmd": CommandBatchMsg, "share": ShareBatchMsg}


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


class Recorder:
    """Writes (key, payload, time) triples to MCAP; call `close()` to finish the file."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file = open(path, "wb")
        self._writer = Writer(self._file)
        self._writer.start(profile="", library="zenflock")
        self._schemas: dict[type | None, int] = {}
        self._channels: dict[str, int] = {}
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
                schema = msgspec.json.encode(msgspec.json.schema(kind))
                schema_id = self._schemas[kind] = self._writer.register_schema(
                    name=f"zenflock.{kind.__name__}", encoding="jsonschema", data=schema)
            encoding = "json"
        channel = self._channels[topic] = self._writer.register_channel(topic, encoding, schema_id)
        return channel

    def record(self, key: str, payload: bytes, log_time_ns: int) -> None:
        kind = message_type(key)
        data, raw = payload, True
        if kind is not None:
            try:
                data, raw = self._json.encode(decode(payload, kind)), False
            except (DecodeError, RejectedMessage):
                pass
        self._writer.add_message(self._channel(key, kind, raw), log_time=log_time_ns, data=data,
                                 publish_time=log_time_ns, sequence=self.messages)
        self.messages += 1
        self.raw += raw

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.finish()
            self._file.close()
