"""Polled subscriptions: a Zenoh ring channel per key, emptied on the loop when a reader drains (no callback thread)."""

from __future__ import annotations

import time

from transport.bridge import Inbox, Received

RING_CAPACITY = 256  # samples of one key held by Zenoh between two drains (12.8 s of a 20 Hz key)


class PolledSubscription:
    """One Zenoh subscriber whose samples wait in a drop-oldest ring inside Zenoh until `pump()`.

    A reader on its own clock (a wall-clock agent at 20 Hz) needs no wake-up per sample, so no Zenoh
    thread takes the GIL to run a Python callback: each tick's `Inbox.drain()` pumps its sources on the
    loop thread. Several inboxes of one process may share a subscription (fan-out at pump time).
    Received times are the pump's (at most one drain period after arrival).

    The ring drops its oldest sample silently when full; a pump that finds it full therefore counts
    one drop in each inbox's `dropped_overflow` (a lower bound: how many were lost is unknown).
    """

    def __init__(self, handle, key_expr: str, capacity: int = RING_CAPACITY) -> None:
        self._handle = handle
        self._exact = None if "*" in key_expr else key_expr  # an exact key: no need to format each sample's
        self._capacity = capacity
        self.inboxes: list[Inbox] = []

    def pump(self) -> None:
        """Move what arrived into every inbox (loop thread; at most `capacity` samples, never blocks)."""
        try_recv = self._handle.try_recv
        now = time.monotonic()
        taken = 0
        while taken < self._capacity:
            sample = try_recv()
            if sample is None:
                break
            taken += 1
            item = Received(self._exact or str(sample.key_expr), sample.payload.to_bytes(), now)
            for box in self.inboxes:
                box.push(item)
        if taken == self._capacity:
            for box in self.inboxes:
                box.dropped_overflow += 1
