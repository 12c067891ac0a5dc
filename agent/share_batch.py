"""Shares of a process of many agents: one `batch/<first>-<last>/share` message per process and tick each way."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from transport.keys import Keys
from transport.messages import (Counters, RejectedMessage, ShareBatchMsg, ShareMsg, decode_counted, encode,
                                validate)
from transport.per_iteration import PerIteration
from transport.session import Transport


def check_share(share: ShareMsg) -> None:
    """What a receiver checks in a share beyond the schema: world bearings are unit vectors."""
    for b in share.bearings:
        x, y, z = b.bearing_world
        if abs(x * x + y * y + z * z - 1.0) > 2e-3:
            raise RejectedMessage("ShareMsg.bearings.bearing_world: not a unit vector")


class _Follower:
    __slots__ = ("deliver", "counters")

    def __init__(self, deliver: Callable[[ShareMsg], None], counters: Counters) -> None:
        self.deliver, self.counters = deliver, counters


class ShareHub:
    """The process's share traffic when every process's agents publish together (`AgentConfig.batches`).

    Each agent `follow()`s its neighbours and `publish()`es its own share. The hub subscribes once per
    batch that holds a followed neighbour; `poll()` decodes each arriving ShareBatchMsg once and hands
    every valid share to the agents that follow its sender (a bad share is counted in each follower's
    `rejected`, as if each had decoded it; a batch that does not decode, in the first follower's
    counters). Published shares leave as one ShareBatchMsg per batch when the loop next runs its ready
    callbacks, after every agent woken in this loop iteration has acted.
    """

    def __init__(self, transport: Transport, keys: Keys, batches: tuple[tuple[int, int], ...], *,
                 agent_count: int, lockstep: bool) -> None:
        self._transport, self._keys = transport, keys
        self._batches = tuple(batches)
        self._agent_count = agent_count
        self._lockstep = lockstep
        self._loop = asyncio.get_running_loop()
        self._inboxes: dict[tuple[int, int], object] = {}
        self._wakeups: list[asyncio.Event] = []
        self._followers: dict[int, list[_Follower]] = {}
        self._first_counters: Counters | None = None
        self._out: dict[tuple[int, int], PerIteration[ShareMsg]] = {}
        self.held = False

    def _span_of(self, agent: int) -> tuple[int, int]:
        for first, last in self._batches:
            if first <= agent <= last:
                return first, last
        raise ValueError(f"agent {agent} is in none of the batches {self._batches}")

    def set(self) -> None:
        """Wake every follower (an Inbox calls this when a batch arrives; lockstep agents wait on their event)."""
        for event in self._wakeups:
            event.set()

    def follow(self, neighbours: tuple[int, ...], deliver: Callable[[ShareMsg], None], counters: Counters,
               wakeup: asyncio.Event | None = None) -> None:
        """`deliver(share)` is called with each valid share of these neighbours (on the loop, inside `poll()`)."""
        if self._first_counters is None:
            self._first_counters = counters
        if wakeup is not None:
            self._wakeups.append(wakeup)
        follower = _Follower(deliver, counters)
        for j in neighbours:
            self._followers.setdefault(j, []).append(follower)
            span = self._span_of(j)
            if span not in self._inboxes:
                inbox = self._transport.inbox(16, self if self._lockstep else None, notify=self._lockstep)
                self._inboxes[span] = self._transport.subscribe(self._keys.batch_share(*span), inbox=inbox)

    def poll(self) -> None:
        """Take in every batch that arrived (cheap when none did: each agent calls it every tick).

        While `held` (a process ticking its agents together polled once for all of them), it does nothing.
        """
        if self.held:
            return
        for span, inbox in self._inboxes.items():
            for item in inbox.drain():
                self._take(span, item.payload)

    def _take(self, span: tuple[int, int], payload: bytes) -> None:
        def check(batch: ShareBatchMsg) -> None:
            if (batch.first, batch.last) != span:
                raise RejectedMessage(f"ShareBatchMsg.first/last: {batch.first}-{batch.last} on batch "
                                      f"{span[0]}-{span[1]}'s key")

        batch = decode_counted(payload, ShareBatchMsg, self._first_counters or Counters(),
                               agent_count=self._agent_count, check=check)
        if batch is None:
            return
        first, last = span
        for share in batch.shares:
            followers = self._followers.get(share.agent)
            if not followers:
                continue  # a sender nobody here follows (or an id outside the batch: nobody follows it here)
            try:
                if not first <= share.agent <= last:
                    raise RejectedMessage(f"ShareBatchMsg.shares.agent: {share.agent} outside {first}-{last}")
                validate(share, agent_count=self._agent_count)  # nested: decoding checked only the schema
                check_share(share)
            except RejectedMessage:
                for f in followers:
                    f.counters.rejected += 1
                continue
            for f in followers:
                f.deliver(share)

    def publish(self, share: ShareMsg) -> None:
        """Queue agent `share.agent`'s share; this loop iteration's shares of one batch leave together."""
        span = self._span_of(share.agent)
        out = self._out.get(span)
        if out is None:
            first, last = span
            publisher = self._transport.publisher(self._keys.batch_share(first, last))
            out = self._out[span] = PerIteration(lambda shares: publisher.put(encode(
                ShareBatchMsg(first=first, last=last, shares=shares))), self._loop)
        out.add(share)

    def flush(self) -> None:
        """Send what is queued now."""
        for out in self._out.values():
            out.flush()
