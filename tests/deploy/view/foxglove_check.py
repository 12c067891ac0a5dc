"""Read a log's foxglove.* channels and validate each message against Foxglove's published JSON schemas (the
vendored copies in deploy/view/foxglove_schemas/, checked against their recorded sha256 first)."""

from __future__ import annotations

import functools
import hashlib
import json
import re
from collections import defaultdict
from pathlib import Path

import jsonschema
import jsonschema_rs
from mcap.reader import make_reader

from deploy.view.foxglove_scene import SCHEMA_DIR


@functools.cache
def published_schema(name: str) -> dict:
    """foxglove.<name>'s JSON schema as @foxglove/schemas 2.1.0 publishes it (its sha256 as the README lists)."""
    path = SCHEMA_DIR / f"{name}.json"
    listed = dict(re.findall(r"\| (\w+)\.json \| ([0-9a-f]{64}) \|", (SCHEMA_DIR / "README.md").read_text()))
    assert hashlib.sha256(path.read_bytes()).hexdigest() == listed[name], f"{path} is not the published file"
    return json.loads(path.read_text())


@functools.cache
def _validators(name: str) -> tuple[jsonschema_rs.Validator, jsonschema.protocols.Validator]:
    """jsonschema-rs to check every message fast, jsonschema to word the errors of one that fails."""
    schema = published_schema(name)
    cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft202012Validator)
    cls.check_schema(schema)
    return jsonschema_rs.validator_for(schema), cls(schema)


def _unknown_fields(schema: dict, value, path: str = "") -> list[str]:
    """Keys of `value` its schema does not name: the published schemas allow extra properties, so a misspelt
    optional field would pass unseen (the viewer would use its default)."""
    problems = []
    if isinstance(value, dict) and "properties" in schema:
        for key, item in value.items():
            if key in schema["properties"]:
                problems += _unknown_fields(schema["properties"][key], item, f"{path}/{key}")
            else:
                problems.append(f"{path}/{key} is not a field of {schema.get('title', 'its schema')}")
    elif isinstance(value, list) and isinstance(schema.get("items"), dict):
        for k, item in enumerate(value):
            problems += _unknown_fields(schema["items"], item, f"{path}/{k}")
    return problems


def published_errors(name: str, payload: dict) -> list[str]:
    """Why `payload` is not a valid foxglove.<name> message (empty when it is), or has a field its schema lacks."""
    fast, worded = _validators(name)
    unknown = _unknown_fields(published_schema(name), payload, "")
    if fast.is_valid(payload):
        return unknown
    return [f"{e.message} at {list(e.absolute_path)}" for e in worded.iter_errors(payload)] + unknown or ["invalid"]


def foxglove_messages(log: Path) -> dict[str, list[tuple[int, dict]]]:
    """Every foxglove.* message of `log` by topic, as (log_time ns, payload), each valid against its published
    schema, on a channel whose recorded schema is that published schema."""
    out: dict[str, list[tuple[int, dict]]] = defaultdict(list)
    with open(log, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema is None or not schema.name.startswith("foxglove."):
                continue
            name = schema.name.removeprefix("foxglove.")
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json", channel.topic
            assert json.loads(schema.data) == published_schema(name), f"{channel.topic}: not the published schema"
            payload = json.loads(message.data)
            errors = published_errors(name, payload)
            assert not errors, f"{channel.topic} ({schema.name}) at {message.log_time} ns: {errors[:3]}"
            out[channel.topic].append((message.log_time, payload))
    return dict(out)
