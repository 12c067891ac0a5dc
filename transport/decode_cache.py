"""Decode a payload once per process when several of its readers receive the same sample."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from transport.messages import DecodeError, Message, RejectedMessage, decode

_DECODE_ERROR, _REJECTED = object(), object()


class SharedDecodes:
    """decode_counted() with a per-process memo: the agents of one process that follow the same neighbour are
    handed the same payload object, which is then decoded and checked once, not once per agent.

    Every reader still counts what it received: a bad payload is counted in each reader's counters, as if
    each had decoded it. The decoded message is shared, so readers must not mutate it (shares are read-only).
    The memo forgets everything once it holds `max_entries` payloads.
    """

    def __init__(self, kind: type[Message], *, agent_count: int | None = None,
                 check: Callable[[Any], None] | None = None, max_entries: int = 4096) -> None:
        if max_entries < 1:
            raise ValueError(f"max_entries must be >= 1: got {max_entries}")
        self.kind = kind
        self._agent_count = agent_count
        self._check = check
        self._max_entries = max_entries
        self._memo: dict[bytes, Any] = {}
        self.decoded = 0  # payloads actually decoded (the rest came from the memo)

    def decode_counted(self, payload: bytes, counters: Any) -> Any:
        """The message, or None after counting it in counters.decode_errors or counters.rejected."""
        outcome = self._memo.get(payload)
        if outcome is None:
            self.decoded += 1
            try:
                outcome = decode(payload, self.kind, agent_count=self._agent_count)
                if self._check is not None:
                    self._check(outcome)
            except DecodeError:
                outcome = _DECODE_ERROR
            except RejectedMessage:
                outcome = _REJECTED
            if len(self._memo) >= self._max_entries:
                self._memo.clear()
            self._memo[payload] = outcome
        if outcome is _DECODE_ERROR:
            counters.decode_errors += 1
            return None
        if outcome is _REJECTED:
            counters.rejected += 1
            return None
        return outcome
