"""The neighbour table: latest share of each neighbour, its age, and whether it is alive."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from transport.messages import ShareMsg


@dataclass
class NeighbourEntry:
    share: ShareMsg | None = None
    received_s: float = -np.inf     # receiver's clock (sim time in lockstep, wall in realtime)
    last_seq: int = -1
    seen_step: int = -1             # newest step seen on the wire, before fault injection
    alive: bool = True
    duplicates: int = 0


@dataclass
class NeighbourTable:
    """Per-neighbour state. Time is whatever clock the agent runs on, in seconds."""

    ids: tuple[int, ...]
    entries: dict[int, NeighbourEntry] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.entries = {j: NeighbourEntry() for j in self.ids}
        self._live: list[int] | None = None  # cached: liveliness changes seldom, the loop asks several times a tick
        self._live_set: frozenset[int] = frozenset()

    def seen(self, j: int, step: int) -> None:
        entry = self.entries.get(j)
        if entry is not None and step > entry.seen_step:
            entry.seen_step = step

    def take(self, share: ShareMsg, now_s: float) -> bool:
        """`seen` and `update` at once, for a share delivered the moment it arrives (one look-up, not two)."""
        entry = self.entries.get(share.agent)
        if entry is None:
            return False
        if share.step > entry.seen_step:
            entry.seen_step = share.step
        if share.seq <= entry.last_seq:
            entry.duplicates += 1
            return False
        entry.share, entry.received_s, entry.last_seq = share, now_s, share.seq
        return True

    def update(self, share: ShareMsg, now_s: float) -> bool:
        """Store a delivered share; returns False for an unknown sender, a duplicate or an old one."""
        entry = self.entries.get(share.agent)
        if entry is None:
            return False
        if share.seq <= entry.last_seq:
            entry.duplicates += 1
            return False
        entry.share, entry.received_s, entry.last_seq = share, now_s, share.seq
        return True

    def update_all(self, shares: list[ShareMsg], now_s: float) -> int:
        """`update(share, now_s)` for each share in order, in one call (a lockstep agent releases a few a tick);
        returns how many each update was asked about (every one, as `received` counts them)."""
        entries = self.entries
        for share in shares:
            entry = entries.get(share.agent)
            if entry is None:
                continue
            if share.seq <= entry.last_seq:
                entry.duplicates += 1
                continue
            entry.share, entry.received_s, entry.last_seq = share, now_s, share.seq
        return len(shares)

    def seen_all(self, shares: list[ShareMsg]) -> None:
        """`seen(share.agent, share.step)` for each share, in one call."""
        entries = self.entries
        for share in shares:
            entry = entries.get(share.agent)
            if entry is not None and share.step > entry.seen_step:
                entry.seen_step = share.step

    def set_alive(self, j: int, alive: bool, now_s: float | None = None) -> None:
        """Liveliness of j; a neighbour that comes back (restarted) starts with a fresh entry."""
        entry = self.entries.get(j)
        if entry is None:
            return
        self._live = None
        if alive and not entry.alive:
            fresh = self.entries[j] = NeighbourEntry()
            if now_s is not None:
                fresh.received_s = now_s  # not stale the moment it rejoins
            return
        entry.alive = alive
        if not alive:
            entry.share = None

    def live(self) -> list[int]:
        """The neighbours alive now, in id order (the same list until liveliness changes: do not mutate it)."""
        if self._live is None:
            self._live = [j for j in self.ids if self.entries[j].alive]
            self._live_set = frozenset(self._live)
        return self._live

    def live_set(self) -> frozenset[int]:
        self.live()
        return self._live_set

    def age_s(self, j: int, now_s: float) -> float:
        return now_s - self.entries[j].received_s

    def stale(self, now_s: float, staleness_s: float) -> list[int]:
        """Live neighbours whose last delivered share is older than staleness_s."""
        return [j for j in self.live() if now_s - self.entries[j].received_s > staleness_s]
