"""Receive-side network impairments per src -> dst link: loss (Bernoulli, Gilbert-Elliott), latency, jitter, duplication, partitions."""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Impairment:
    """What one link does to the messages crossing it. Times in seconds of the receiver's clock.

    loss: i.i.d. drop probability. burst_loss / burst_length: Gilbert-Elliott loss with this mean
    drop rate and mean burst length in messages (replaces `loss` when burst_loss > 0).
    latency_s + jitter_s: delivery delay, jitter uniform in [-jitter_s, +jitter_s] (clipped at 0);
    reorder=False keeps the link FIFO. duplicate: probability of delivering a second copy.
    """

    loss: float = 0.0
    burst_loss: float = 0.0
    burst_length: float = 1.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    reorder: bool = False

    def __post_init__(self) -> None:
        for name in ("loss", "burst_loss", "duplicate"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1]: got {value}")
        if self.burst_loss >= 1.0:
            raise ValueError(f"burst_loss must be < 1: got {self.burst_loss}")
        if self.burst_length < 1.0:
            raise ValueError(f"burst_length must be >= 1 message: got {self.burst_length}")
        if self.latency_s < 0 or self.jitter_s < 0:
            raise ValueError(f"latency_s and jitter_s must be >= 0: got {self.latency_s}, {self.jitter_s}")

    @property
    def is_clean(self) -> bool:
        return (self.loss == 0 and self.burst_loss == 0 and self.latency_s == 0 and self.jitter_s == 0
                and self.duplicate == 0)


class LinkImpairment:
    """The seeded state of one src -> dst link: Gilbert-Elliott state, last release time."""

    def __init__(self, impairment: Impairment, rng: np.random.Generator) -> None:
        self.impairment = impairment
        self._rng = rng
        self._bad = False
        self._last_release_s = -np.inf
        self.clean = impairment.is_clean
        imp = impairment
        if imp.burst_loss > 0:
            self._p_bad_to_good = 1.0 / imp.burst_length
            self._p_good_to_bad = imp.burst_loss * self._p_bad_to_good / (1.0 - imp.burst_loss)
        else:
            self._p_bad_to_good = self._p_good_to_bad = 0.0

    def lost(self) -> bool:
        """Draw whether the next message is lost."""
        imp = self.impairment
        if imp.burst_loss > 0:
            flip = self._rng.random()
            if self._bad:
                self._bad = flip >= self._p_bad_to_good
            else:
                self._bad = flip < self._p_good_to_bad
            return self._bad
        return imp.loss > 0 and self._rng.random() < imp.loss

    def release_time(self, now_s: float, earliest_s: float | None = None) -> float:
        """When a message sent at now_s is delivered: now_s + latency (+ jitter), not before earliest_s."""
        imp = self.impairment
        delay = imp.latency_s
        if imp.jitter_s > 0:
            delay = max(0.0, delay + self._rng.uniform(-imp.jitter_s, imp.jitter_s))
        release = now_s + delay
        if earliest_s is not None:
            release = max(release, earliest_s)
        if not imp.reorder:
            release = max(release, self._last_release_s)
            self._last_release_s = release
        return release

    def duplicated(self) -> bool:
        return self.impairment.duplicate > 0 and self._rng.random() < self.impairment.duplicate


@dataclass
class FaultCounters:
    offered: int = 0
    dropped_injected: int = 0
    duplicated: int = 0
    partitioned: int = 0


@dataclass
class FaultLayer:
    """All inbound links of one receiver `dst`. `offer` at receive time, `release` when due.

    Seeded per link from (seed, src, dst), so a run is reproducible whatever order links appear in.
    A partition set with `set_blocked` drops everything from the blocked sources (counted apart).
    """

    dst: int
    default: Impairment = field(default_factory=Impairment)
    per_link: dict[tuple[int, int], Impairment] = field(default_factory=dict)
    seed: int = 0
    counters: FaultCounters = field(default_factory=FaultCounters)

    def __post_init__(self) -> None:
        self._links: dict[int, LinkImpairment] = {}
        self._pending: list[tuple[float, int, Any]] = []
        self._order = itertools.count()
        self._blocked: frozenset[int] = frozenset()
        # no link into dst impaired: whatever is not partitioned off would be released at the offered time, untouched
        self.transparent = self.default.is_clean and all(
            imp.is_clean for (_, dst), imp in self.per_link.items() if dst == self.dst)

    def passes(self, src: int) -> bool:
        """Whether a message from src would leave `release` untouched at the time it is offered (no impairment on any
        link into dst, src not partitioned off): then it counts as offered and the receiver takes it at once instead
        of through offer() and release(). False: offer() it."""
        if self.transparent and src not in self._blocked:
            self.counters.offered += 1
            return True
        return False

    def _link(self, src: int) -> LinkImpairment:
        link = self._links.get(src)
        if link is None:
            imp = self.per_link.get((src, self.dst), self.default)
            rng = np.random.default_rng([self.seed, src, self.dst, 0x5EED])
            link = self._links[src] = LinkImpairment(imp, rng)
        return link

    def set_blocked(self, sources: set[int] | frozenset[int]) -> None:
        """Sources cut off from this receiver (a partition) until set again."""
        self._blocked = frozenset(sources)

    def offer(self, src: int, item: Any, now_s: float, earliest_s: float | None = None) -> None:
        """A message from src sent (or received) at now_s: dropped, or queued for release at now_s + its delay,
        and never before earliest_s (lockstep: the receiver's next step, where a message of this step is used
        first; a latency shorter than a step then delays nothing, as on the wall clock)."""
        self.counters.offered += 1
        if src in self._blocked:
            self.counters.partitioned += 1
            return
        link = self._link(src)
        if link.clean:  # no draws: delivery at the offered time (lockstep: its next step)
            heapq.heappush(self._pending, (now_s if earliest_s is None else max(now_s, earliest_s),
                                           next(self._order), item))
            return
        if link.lost():
            self.counters.dropped_injected += 1
            return
        heapq.heappush(self._pending, (link.release_time(now_s, earliest_s), next(self._order), item))
        if link.duplicated():
            self.counters.duplicated += 1
            heapq.heappush(self._pending, (link.release_time(now_s, earliest_s), next(self._order), item))

    def offer_all(self, offers: Iterable[tuple[int, Any, float, float | None]]) -> None:
        """`offer(src, item, now_s, earliest_s)` for each (src, item, now_s, earliest_s) in order; a clean link's
        queued inline (a lockstep process offers each agent a hundred shares a step: the call per share was the cost).
        The same queue, counters and release order as one offer() each."""
        pending, order, blocked, links, counters = self._pending, self._order, self._blocked, self._links, self.counters
        push = heapq.heappush
        for src, item, now_s, earliest_s in offers:
            link = links.get(src)
            if link is None or not link.clean or src in blocked:
                self.offer(src, item, now_s, earliest_s)
                continue
            counters.offered += 1
            push(pending, (now_s if earliest_s is None else max(now_s, earliest_s), next(order), item))

    def release(self, now_s: float) -> list[Any]:
        """Items whose delivery time has come, in delivery order."""
        out = []
        while self._pending and self._pending[0][0] <= now_s + 1e-9:  # float sums of dt
            out.append(heapq.heappop(self._pending)[2])
        return out

    def __len__(self) -> int:
        return len(self._pending)
