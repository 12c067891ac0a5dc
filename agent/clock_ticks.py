"""The world's clock ticks for the lockstep agents of one process: one subscription, decoded once, read by each."""

from __future__ import annotations

import asyncio
import collections

from transport.bridge import Received
from transport.decode_cache import SharedDecodes
from transport.keys import Keys
from transport.messages import ClockTick, Counters
from transport.session import Transport

CLOCK_TICKS_KEPT = 16  # what each agent's own subscription to world/clock held: the ticks a reader may fall behind


class ClockTicks:
    """`world/clock` taken in once for the lockstep agents of a process.

    Measured (issue 35): fifty agents each with their own subscription cost fifty loop wake-ups and fifty decodes per
    world step. Each agent's `reader()` is handed the ticks that came since it last read, at most CLOCK_TICKS_KEPT
    (older ones counted in its `dropped_overflow`), as its own subscription made when the reader was would have held
    them; each payload is decoded once, a bad one counted in every reader's counters.
    """

    def __init__(self, transport: Transport, keys: Keys) -> None:
        self._inbox = transport.subscribe(keys.world_clock(), maxlen=CLOCK_TICKS_KEPT, wakeup=self)
        self._kept: collections.deque[Received] = collections.deque(maxlen=CLOCK_TICKS_KEPT)
        self.taken = 0  # ticks ever taken off the subscription
        self._readers: list[ClockReader] = []
        self.decodes = SharedDecodes(ClockTick, max_entries=4 * CLOCK_TICKS_KEPT)

    def set(self) -> None:
        """A tick arrived (the subscription's Inbox calls this on the loop): wake every reader."""
        for reader in self._readers:
            if reader.wakeup is not None:
                reader.wakeup.set()

    def reader(self, wakeup: asyncio.Event | None) -> ClockReader:
        """A reader for one agent, woken by `wakeup` at each tick; it sees the ticks from now on."""
        self.pump()
        reader = ClockReader(self, wakeup)
        self._readers.append(reader)
        return reader

    def pump(self) -> None:
        items = self._inbox.drain()
        if items:
            self._kept.extend(items)
            self.taken += len(items)

    def since(self, taken: int) -> list[Received]:
        """The kept ticks after the first `taken`, oldest first."""
        new = self.taken - taken
        if new <= 0:
            return []
        kept = self._kept
        return list(kept)[-new:] if new < len(kept) else list(kept)

    @property
    def dropped_overflow(self) -> int:
        return self._inbox.dropped_overflow

    def remove(self, reader: ClockReader) -> None:
        if reader in self._readers:
            self._readers.remove(reader)


class ClockReader:
    """One agent's view of the process's ClockTicks."""

    def __init__(self, ticks: ClockTicks, wakeup: asyncio.Event | None) -> None:
        self._ticks, self.wakeup = ticks, wakeup
        self._read = ticks.taken
        self._behind = 0  # ticks that were no longer kept when this reader came to read them
        self.closed = False

    def take(self, counters: Counters) -> list[ClockTick]:
        """The ticks that came since the last take, decoded (a bad one counted in `counters` and left out)."""
        if self.closed:
            return []
        ticks = self._ticks
        ticks.pump()
        new = ticks.taken - self._read
        if new <= 0:
            return []
        items = ticks.since(self._read)
        self._behind += new - len(items)
        self._read = ticks.taken
        decode = ticks.decodes.decode_counted
        return [tick for tick in (decode(item.payload, counters) for item in items) if tick is not None]

    @property
    def dropped_overflow(self) -> int:
        return self._ticks.dropped_overflow + self._behind

    def catch_up(self) -> None:
        """The ticks so far were taken for this reader by another (agent.array_team's): it reads from now on."""
        self._ticks.pump()
        self._read = self._ticks.taken

    def close(self) -> None:
        """The agent is gone (killed): it reads nothing more and is woken no more."""
        self.closed = True
        self._ticks.remove(self)
