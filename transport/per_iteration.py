"""Coalesce what one event-loop iteration produces into one message: one put per process and tick, not per agent."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Generic, TypeVar

Item = TypeVar("Item")


class PerIteration(Generic[Item]):
    """Items added while the loop runs one pass of its ready callbacks, handed to `send(items)` once, when the loop
    next runs its ready callbacks: after every agent woken in this pass has acted. `flush()` sends at once
    (at close, so a final item is not lost)."""

    def __init__(self, send: Callable[[list[Item]], None], loop: asyncio.AbstractEventLoop | None = None) -> None:
        self._send = send
        self._loop = loop or asyncio.get_running_loop()
        self._items: list[Item] = []
        self._handle: asyncio.Handle | None = None

    def add(self, item: Item) -> None:
        self._items.append(item)
        if self._handle is None:
            self._handle = self._loop.call_soon(self.flush)

    def flush(self) -> None:
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None
        if self._items:
            items, self._items = self._items, []
            self._send(items)
