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
    # the share as plug-ins read it (agent.algorithm.Share), made once per share, not per tick
    values: dict = field(default_factory=dict)
    bearings_world: dict = field(default_factory=dict)  # the neighbour's measured bearings: their id -> unit vector
    ranges_m: dict = field(default_factory=dict)


@dataclass
class NeighbourTable:
    """Per-neighbour state. Time is whatever clock the agent runs on, in seconds."""

    ids: tuple[int, ...]
    entries: dict[int, NeighbourEntry] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.entries = {j: NeighbourEntry() for j in self.ids}

    def seen(self, j: int, step: int) -> None:
        entry = self.entries.get(j)
        if entry is not None and step > entry.seen_step:
            entry.seen_step = step

    def update(self, share: ShareMsg, now_s: float) -> bool:
        """Store a delivered share; returns False for an unknown sender, a duplicate or an old one."""
        entry = self.entries.get(share.agent)
        if entry is None:
            return False
        if share.seq <= entry.last_seq:
            entry.duplicates += 1
            return False
        entry.share, entry.received_s, entry.last_seq = share, now_s, share.seq
        bearings, ranges = {}, {}
        for b in share.bearings:  # the first row about a neighbour counts, as it always did
            if b.neighbour not in bearings:
                bearings[b.neighbour], ranges[b.neighbour] = b.bearing_world, b.range_m
        entry.values, entry.bearings_world, entry.ranges_m = share.values, bearings, ranges
        return True

    def set_alive(self, j: int, alive: bool, now_s: float | None = None) -> None:
        """Liveliness of j; a neighbour that comes back (restarted) starts with a fresh entry."""
        entry = self.entries.get(j)
        if entry is None:
            return
        if alive and not entry.alive:
            fresh = self.entries[j] = NeighbourEntry()
            if now_s is not None:
                fresh.received_s = now_s  # not stale the moment it rejoins
            return
        entry.alive = alive
        if not alive:
            entry.share = None

    def live(self) -> list[int]:
        return [j for j in self.ids if self.entries[j].alive]

    def age_s(self, j: int, now_s: float) -> float:
        return now_s - self.entries[j].received_s

    def stale(self, now_s: float, staleness_s: float) -> list[int]:
        """Live neighbours whose last delivered share is older than staleness_s."""
        return [j for j in self.live() if now_s - self.entries[j].received_s > staleness_s]
