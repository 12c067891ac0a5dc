"""The asyncio bridge: Zenoh callbacks hand samples to the event loop through bounded drop-oldest inboxes."""

from __future__ import annotations

import asyncio
import collections
import threading
import time
from collections.abc import Callable
from typing import NamedTuple


class Received(NamedTuple):
    """One sample as the loop sees it: key, payload bytes, monotonic receive time, and kind ('put' | 'delete')."""

    key: str
    payload: bytes
    received_monotonic_s: float
    kind: str = "put"


class Inbox:
    """Bounded, drop-oldest, thread-safe hand-off from Zenoh's threads to one asyncio loop, in one of two modes.

    - woken (default): each arrival wakes the loop, setting the inbox's own event (`wait()`) and `wakeup`, an
      optional event several inboxes share ("something arrived somewhere"). `Transport.subscribe` makes these.
    - polled: nothing wakes the loop; the reader drains on its own clock (e.g. a wall-clock agent at 20 Hz), which
      saves a loop wake-up per sample. `Transport.poll` makes these: samples wait in a Zenoh ring until `drain()`.

    `push` runs on a Zenoh thread and never blocks: it appends under a short lock (evicting the
    oldest item when full, counted in `dropped_overflow`) and, when woken, wakes the loop at most once per
    batch with `call_soon_threadsafe`, so a stalled loop costs bounded memory, not a blocked Zenoh thread.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, maxlen: int = 256,
                 wakeup: asyncio.Event | None = None, *, polled: bool = False) -> None:
        if maxlen < 1:
            raise ValueError(f"inbox maxlen must be >= 1: got {maxlen}")
        if polled and wakeup is not None:
            raise ValueError("a polled inbox wakes nobody: give it no wakeup event")
        self._loop = loop
        self._items: collections.deque[Received] = collections.deque(maxlen=maxlen)
        self._lock = threading.Lock()
        self._wake_pending = False
        self._event = asyncio.Event()
        self._wakeup = wakeup
        self.polled = polled
        self._sources: list = []  # polled subscriptions (transport.polled), pumped by drain()
        self.dropped_overflow = 0
        self.pushed = 0
        self.closed = False

    def close(self) -> None:
        """Its reader is gone (one agent of a process killed): drop what is queued and everything pushed from now on.
        The subscription that feeds it stays for the other inboxes of its key (a flag: Zenoh threads push)."""
        with self._lock:
            self.closed = True
            self._items.clear()

    @property
    def maxlen(self) -> int:
        return self._items.maxlen

    def add_source(self, source) -> None:
        """A polled subscription whose `pump()` moves what arrived into its inboxes (loop thread)."""
        if source not in self._sources:
            self._sources.append(source)

    def push(self, item: Received) -> None:
        """Called from any thread."""
        with self._lock:
            if self.closed:
                return
            if len(self._items) == self._items.maxlen:
                self.dropped_overflow += 1
            self._items.append(item)
            self.pushed += 1
            if self._wake_pending or self.polled:
                return
            self._wake_pending = True
        try:
            self._loop.call_soon_threadsafe(self._wake)
        except RuntimeError:  # the loop is closed: the process is shutting down
            pass

    def _wake(self) -> None:
        with self._lock:
            self._wake_pending = False
        self._event.set()
        if self._wakeup is not None:
            self._wakeup.set()

    def drain(self) -> list[Received]:
        """Everything queued now, oldest first (loop thread, never blocks)."""
        if not self._items and not self._sources:  # a woken inbox with nothing in it: the common case, lock-free
            self._event.clear()  # (an item pushed meanwhile still wakes the loop: its _wake runs after this)
            return []
        for source in self._sources:
            source.pump()
        with self._lock:
            items = list(self._items)
            self._items.clear()
        self._event.clear()
        return items

    def peek(self) -> list[Received]:
        """What `drain()` would return now, left queued (loop thread)."""
        for source in self._sources:
            source.pump()
        with self._lock:
            return list(self._items)

    async def wait(self, timeout_s: float | None = None) -> list[Received]:
        """Wait until something is queued (or timeout), then drain."""
        if not self._items:
            self._event.clear()
            if not self._items:
                if not await wait_event(self._event, timeout_s):
                    return []
        return self.drain()

    def __len__(self) -> int:
        return len(self._items)


def now_monotonic_s() -> float:
    return time.monotonic()


async def wait_event(event: asyncio.Event, timeout_s: float | None) -> bool:
    """Wait until `event` is set or timeout_s passes; True if set. Cheaper than wait_for (no new task)."""
    if event.is_set():
        return True
    if timeout_s is not None and timeout_s <= 0:
        return False
    try:
        async with asyncio.timeout(timeout_s):
            await event.wait()
        return True
    except TimeoutError:
        return False


def _never() -> bool:
    return False


async def pump_until(pump: Callable[[], None], predicate: Callable[[], bool], timeout_s: float | None, *,
                     wakeup: asyncio.Event, stopped: Callable[[], bool] = _never,
                     max_sleep_s: float | None = None) -> bool:
    """Take in what arrived (`pump()`) until `predicate()` holds (True), or `stopped()` holds or `timeout_s` of wall
    time pass (False); None waits without bound.

    Between rounds it sleeps on `wakeup` (set by the inboxes `pump` drains), cleared before each pump so that a
    sample landing during the pump still wakes the next round; `max_sleep_s` bounds each sleep for a reader whose
    inboxes do not wake it (polled subscriptions). The predicate is tested after each pump, so a wait whose
    condition already holds costs one pump and no sleep.
    """
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while True:
        wakeup.clear()
        pump()
        if predicate():
            return True
        if stopped():
            return False
        remaining = None if deadline is None else deadline - time.monotonic()
        if remaining is not None and remaining <= 0:
            return False
        if max_sleep_s is not None:
            remaining = max_sleep_s if remaining is None else min(remaining, max_sleep_s)
        await wait_event(wakeup, remaining)
