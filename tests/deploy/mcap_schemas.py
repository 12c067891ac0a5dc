"""Check a run's log.mcap against its own schemas: every message, every channel. `jsonschema-rs` validates (a 20 s
bearing7 log, 12k messages: 7.5 s with `jsonschema`, 0.6 s with it); `jsonschema` checks each schema against its
meta-schema and words the first failure of a message."""

from __future__ import annotations

import functools
import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import jsonschema
import jsonschema_rs
from mcap.reader import make_reader


@dataclass
class LogCheck:
    """What assert_log_validates read: messages per topic, (log_time, publish_time) in ns per topic."""

    messages: Counter = field(default_factory=Counter)
    times_ns: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    payloads: dict[str, list[dict]] = field(default_factory=dict)

    def topics_ending(self, suffix: str) -> list[str]:
        return sorted(t for t in self.messages if t.endswith("/" + suffix))

    @property
    def swarm(self) -> str:
        """The one swarm id of the run (zf/<swarm>/...): its name plus a random suffix unless the scenario pins it."""
        swarms = {t.split("/")[1] for t in self.messages}
        assert len(swarms) == 1, f"the log holds several swarms: {sorted(swarms)}"
        return next(iter(swarms))


@dataclass(frozen=True)
class _Validators:
    fast: jsonschema_rs.Validator  # is_valid on every message
    worded: jsonschema.protocols.Validator  # the error of one that fails


@functools.lru_cache(maxsize=64)  # the runs of one test session share their schemas: check each once
def _validator(schema_data: bytes, name: str) -> _Validators:
    schema = json.loads(schema_data)
    # Foxglove's rule: the root is an object schema with its properties (not a bare $ref)
    assert schema.get("type") == "object" and isinstance(schema.get("properties"), dict), \
        f"{name}: schema root is not an object with properties: {sorted(schema)}"
    cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft202012Validator)
    cls.check_schema(schema)
    return _Validators(jsonschema_rs.validator_for(schema), cls(schema))


def assert_log_validates(run_dir: Path, *, keep: tuple[str, ...] = ()) -> LogCheck:
    """Every message of run_dir/log.mcap is JSON valid against its channel's JSON Schema (0 failures), and no
    channel lacks a schema. Returns the counts and times per topic; payloads of topics ending in one of `keep`."""
    check = LogCheck()
    failures: Counter = Counter()
    first_error: dict[str, str] = {}
    with open(Path(run_dir) / "log.mcap", "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            topic = channel.topic
            assert schema is not None and schema.encoding == "jsonschema" and channel.message_encoding == "json", \
                f"{topic}: recorded without a JSON Schema ({channel.message_encoding})"
            validator = _validator(schema.data, schema.name)
            payload = json.loads(message.data)
            if not validator.fast.is_valid(payload):
                error = jsonschema.exceptions.best_match(validator.worded.iter_errors(payload))
                failures[schema.name] += 1
                first_error.setdefault(schema.name, f"{topic}: {error.message} at {list(error.absolute_path)}")
            check.messages[topic] += 1
            check.times_ns.setdefault(topic, []).append((message.log_time, message.publish_time))
            if keep and topic.endswith(keep):
                check.payloads.setdefault(topic, []).append(payload)
    total = sum(check.messages.values())
    assert total > 0, f"{run_dir}/log.mcap holds no message"
    assert not failures, (f"{sum(failures.values())} of {total} messages fail their schema: {dict(failures)}; "
                          f"first: {first_error}")
    return check


def assert_channels(check: LogCheck, *suffixes: str) -> None:
    """The log has at least one non-empty channel ending in each of `suffixes` (e.g. 'share', 'mavlink_cmd')."""
    missing = [s for s in suffixes if not check.topics_ending(s)]
    assert not missing, f"no channel ending in {missing}; channels: {sorted(check.messages)}"
