"""Reading a finished run's log.mcap in tests: truth positions over time, and every message of some channels."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.reader import make_reader


def truth_positions(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(times_s (T,), positions_m (T, N, 3)) of every world/truth sample in the run's log, in time order."""
    times, positions = [], []
    with open(Path(run_dir) / "log.mcap", "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic.endswith("/world/truth"):
                truth = json.loads(message.data)
                times.append(truth["time_s"])
                positions.append([list(p) + [0.0] * (3 - len(p)) for p in truth["positions_m"]])
    order = np.argsort(times, kind="stable")
    return np.asarray(times)[order], np.asarray(positions, dtype=float)[order]


def at(times_s: np.ndarray, values: np.ndarray, t_s: float) -> np.ndarray:
    """The sample nearest t_s."""
    return values[int(np.argmin(np.abs(times_s - t_s)))]


def channel_messages(run_dir: Path, suffix: str):
    """(topic, schema name, message encoding, data bytes) of every message on a topic ending with suffix."""
    with open(Path(run_dir) / "log.mcap", "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.topic.endswith(suffix):
                yield channel.topic, (schema.name if schema else ""), channel.message_encoding, message.data
