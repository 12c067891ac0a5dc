"""How shares reach an agent and leave it: one interface (`Shares`), per key (`agent/<j>/share`, one agent per
process: what a robot runs) or in batches (`batch/<first>-<last>/share`, one message per process and tick each way)."""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Sequence
from typing import Protocol

from agent.links.receive_checks import check_unit_vectors
from transport.decode_cache import SharedDecodes
from transport.keys import Keys
from transport.messages import (MAX_ABS_VALUE, SCHEMA_VERSION, Counters, DecodeError, RejectedMessage,
                                ShareBatchEnvelope, ShareBatchMsg, ShareMsg, decode_counted, decode_nested, encode,
                                share_sender)
from transport.per_iteration import PerIteration
from transport.session import Transport

SHARE_BEARING_TOLERANCE = 1e-3  # a shared world bearing was normalised by its sender: only rounding is allowed


def check_share(share: ShareMsg) -> None:
    """What a receiver checks in a share beyond the schema: world bearings are unit vectors."""
    check_unit_vectors((b.bearing_world for b in share.bearings), "ShareMsg.bearings.bearing_world",
                       tolerance=SHARE_BEARING_TOLERANCE)


_SHARE_LOW, _SHARE_HIGH = (1.0 - SHARE_BEARING_TOLERANCE) ** 2, (1.0 + SHARE_BEARING_TOLERANCE) ** 2


def check_nested_share(share: ShareMsg, agent_count: int) -> None:
    """validate() and check_share() of a share decoded inside a batch, in one pass over its bearings (a process
    checks a hundred of them a tick): schema version, sender and neighbour ids below agent_count, ranges in
    [0, MAX_ABS_VALUE] or NaN, unit world bearings. RejectedMessage naming the field, with the same texts."""
    if share.v != SCHEMA_VERSION:
        raise RejectedMessage(f"ShareMsg.v: schema version {share.v}, expected {SCHEMA_VERSION}")
    if share.agent >= agent_count:
        raise RejectedMessage(f"ShareMsg.agent: id {share.agent} outside [0, {agent_count})")
    low, high = _SHARE_LOW, _SHARE_HIGH
    for k, row in enumerate(share.bearings):
        if row.neighbour >= agent_count:
            raise RejectedMessage(f"ShareMsg[{k}].neighbour: id {row.neighbour} outside [0, {agent_count})")
        r = row.range_m
        if r == r and not (0.0 <= r <= MAX_ABS_VALUE):  # NaN means "not measured"
            raise RejectedMessage(f"ShareMsg[{k}].range_m: {r} is not a range in [0, {MAX_ABS_VALUE}]")
        x, y, z = row.bearing_world
        squared = x * x + y * y + z * z
        if not low <= squared <= high:  # NaN fails too
            raise RejectedMessage(f"ShareMsg.bearings.bearing_world: norm {squared ** 0.5:.3g} is not ~1")


class Following(Protocol):
    """One agent's subscription to its neighbours' shares."""

    @property
    def dropped_overflow(self) -> int: ...


class Shares(Protocol):
    """The process's share traffic, whichever way it travels. Each agent `follow()`s its neighbours, its
    `deliver(share)` called with each valid share inside `poll()`; `publish()` sends its own share. A bad share is
    counted in each follower's decode_errors or rejected, and dropped. With `deliver_many`, a way may hand a follower
    several valid shares in one call instead (in the order `deliver` would have been called with them)."""

    def follow(self, agent_id: int, neighbours: Sequence[int], deliver: Callable[[ShareMsg], None],
               counters: Counters, wakeup: asyncio.Event | None,
               deliver_many: Callable[[list[ShareMsg]], None] | None = None) -> Following: ...
    def unfollow(self, following: Following) -> None: ...
    def publish(self, share: ShareMsg) -> None: ...
    def poll(self) -> None: ...
    def flush(self) -> None: ...


class _KeyFollower:
    __slots__ = ("inbox", "deliver", "counters", "sources")

    def __init__(self, inbox, deliver: Callable[[ShareMsg], None], counters: Counters) -> None:
        self.inbox, self.deliver, self.counters = inbox, deliver, counters
        self.sources: dict[str, int | None] = {}  # share key -> the agent id it names

    @property
    def dropped_overflow(self) -> int:
        return self.inbox.dropped_overflow if self.inbox is not None else 0


class KeyShares:
    """Shares per key: each agent subscribes to `agent/<j>/share` of each neighbour j (woken on arrival in lockstep,
    polled at each tick on the wall clock) and publishes on its own. A share several agents of one process follow
    is decoded once (transport.decode_cache); one that names another sender than its key is rejected."""

    def __init__(self, transport: Transport, keys: Keys, *, agent_count: int, lockstep: bool) -> None:
        self._transport, self._keys = transport, keys
        self._lockstep = lockstep
        self._decodes = SharedDecodes(ShareMsg, agent_count=agent_count, check=check_share)
        self._followers: list[_KeyFollower] = []
        self._out: dict[int, object] = {}

    def follow(self, agent_id: int, neighbours: Sequence[int], deliver: Callable[[ShareMsg], None],
               counters: Counters, wakeup: asyncio.Event | None,
               deliver_many: Callable[[list[ShareMsg]], None] | None = None) -> Following:
        t, maxlen, inbox = self._transport, 64 * max(1, len(neighbours)), None
        for j in neighbours:
            key = self._keys.agent_share(j)
            inbox = (t.subscribe(key, maxlen=maxlen, wakeup=wakeup, inbox=inbox) if self._lockstep
                     else t.poll(key, maxlen=maxlen, inbox=inbox))
        follower = _KeyFollower(inbox, deliver, counters)
        self._followers.append(follower)
        self._out[agent_id] = t.publisher(self._keys.agent_share(agent_id))
        return follower

    def unfollow(self, following: Following) -> None:
        """The agent that follows is gone (killed): nothing more is delivered to it, its inbox takes nothing."""
        if following in self._followers:
            self._followers.remove(following)
            if following.inbox is not None:
                following.inbox.close()

    def poll(self) -> None:
        for f in self._followers:
            if f.inbox is None:
                continue
            for item in f.inbox.drain():
                share = self._decodes.decode_counted(item.payload, f.counters)
                if share is None:
                    continue
                src = f.sources.get(item.key)
                if src is None:
                    src = f.sources[item.key] = self._keys.index_in(item.key, "agent")
                if share.agent != src:
                    f.counters.rejected += 1  # as decode_counted counts a RejectedMessage
                    continue
                f.deliver(share)

    def publish(self, share: ShareMsg) -> None:
        self._out[share.agent].put(encode(share))

    def flush(self) -> None:
        """Nothing is queued: each share leaves when published."""


class _BatchFollower:
    __slots__ = ("deliver", "counters", "wakeup", "deliver_many", "taken")
    dropped_overflow = 0  # a batch inbox is the process's, not one agent's

    def __init__(self, deliver: Callable[[ShareMsg], None], counters: Counters,
                 wakeup: asyncio.Event | None = None,
                 deliver_many: Callable[[list[ShareMsg]], None] | None = None) -> None:
        self.deliver, self.counters, self.wakeup = deliver, counters, wakeup
        self.deliver_many = deliver_many
        self.taken: list[ShareMsg] = []  # the valid shares of the batch being taken in, for deliver_many


class BatchShares:
    """Shares in batches, when every process's agents publish together (`AgentConfig.batches`).

    The process subscribes once per batch that holds a followed neighbour; `poll()` reads each arriving
    ShareBatchMsg once (ShareBatchEnvelope: the shares of senders nobody here follows stay encoded) and hands every
    valid share to the agents that follow its sender (a bad share is counted in each follower's `rejected` or
    `decode_errors`, as if each had decoded it; a batch that does not decode, or a share whose sender cannot be
    read, in the first follower's counters). Published shares leave as one ShareBatchMsg per batch when the loop next runs its ready
    callbacks, after every agent woken in this loop iteration has acted.

    `local`: the agents of this process. Their shares reach the process's followers at the next `poll()` as
    published (our own code made and checked them: no encode, decode or check on the way), and a batch of local
    agents only is not subscribed to; a batch the process shares with others (hosts that split a span) is, its
    local senders skipped. In lockstep too (issue 35: decoding its own batch was a tenth of a lockstep process's
    time): what an agent takes from a share is released by sim time, not by when the share came, so a run is the
    same bit for bit whichever way a share arrived.
    """

    def __init__(self, transport: Transport, keys: Keys, batches: tuple[tuple[int, int], ...], *,
                 agent_count: int, lockstep: bool, local: frozenset[int] = frozenset()) -> None:
        self._transport, self._keys = transport, keys
        self._batches = tuple(batches)
        self._agent_count = agent_count
        self._lockstep = lockstep
        self._loop = asyncio.get_running_loop()
        self._inboxes: dict[tuple[int, int], object] = {}
        self._wakeups: list[asyncio.Event] = []
        self._followers: dict[int, list[_BatchFollower]] = {}
        self._first_counters: Counters | None = None
        self._out: dict[tuple[int, int], PerIteration[ShareMsg]] = {}
        self._local = frozenset(local)
        self._local_shares: list[ShareMsg] = []  # published here since the last poll, for local followers
        self._diverted: Callable[[list[ShareMsg]], None] | None = None  # divert(): one sink instead of followers

    def _span_of(self, agent: int) -> tuple[int, int]:
        for first, last in self._batches:
            if first <= agent <= last:
                return first, last
        raise ValueError(f"agent {agent} is in none of the batches {self._batches}")

    def set(self) -> None:
        """Wake every follower (an Inbox calls this when a batch arrives; lockstep agents wait on their event)."""
        for event in self._wakeups:
            event.set()

    def follow(self, agent_id: int, neighbours: Sequence[int], deliver: Callable[[ShareMsg], None],
               counters: Counters, wakeup: asyncio.Event | None,
               deliver_many: Callable[[list[ShareMsg]], None] | None = None) -> Following:
        """`deliver(share)` is called with each valid share of these neighbours (on the loop, inside `poll()`); with
        `deliver_many`, that is called instead once per arriving batch with the valid shares of it this follower
        follows, in batch order (measured, issue 35: one call per share and follower was a lockstep process's
        largest cost)."""
        if self._first_counters is None:
            self._first_counters = counters
        if wakeup is not None:
            self._wakeups.append(wakeup)
        follower = _BatchFollower(deliver, counters, wakeup, deliver_many)
        for j in neighbours:
            self._followers.setdefault(j, []).append(follower)
            span = self._span_of(j)
            if span not in self._inboxes and not self._all_local(span):
                key = self._keys.batch_share(*span)
                self._inboxes[span] = (self._transport.subscribe(key, maxlen=16, wakeup=self) if self._lockstep
                                       else self._transport.poll(key, maxlen=16))
        return follower

    def unfollow(self, following: Following) -> None:
        """The agent that follows is gone (killed): nothing more is delivered to it or wakes it. The batch
        subscriptions stay (the process's other agents, or the agent restarted, read them)."""
        for followers in self._followers.values():
            if following in followers:
                followers.remove(following)
        if following.wakeup in self._wakeups:
            self._wakeups.remove(following.wakeup)

    def _all_local(self, span: tuple[int, int]) -> bool:
        return all(a in self._local for a in range(span[0], span[1] + 1))

    def poll(self) -> None:
        """Take in the local shares published since the last poll and every batch that arrived (cheap when none did)."""
        if self._local_shares:
            shares, self._local_shares = self._local_shares, []
            self._hand_out(shares)
        for span, inbox in self._inboxes.items():
            for item in inbox.drain():
                self._take(span, item.payload)

    def _take(self, span: tuple[int, int], payload: bytes) -> None:
        def check(batch: ShareBatchEnvelope) -> None:
            if (batch.first, batch.last) != span:
                raise RejectedMessage(f"ShareBatchMsg.first/last: {batch.first}-{batch.last} on batch "
                                      f"{span[0]}-{span[1]}'s key")

        first_counters = self._first_counters or Counters()
        batch = decode_counted(payload, ShareBatchEnvelope, first_counters, agent_count=self._agent_count, check=check)
        if batch is None:
            return
        first, last = span
        local, followed = self._local, self._followers
        valid: list[ShareMsg] = []
        for raw in batch.shares:
            sender = share_sender(raw)
            if sender is None:  # nobody can tell whose it is: counted once, as a batch that does not decode
                first_counters.decode_errors += 1
                continue
            followers = followed.get(sender)
            if not followers or sender in local:
                continue  # a sender nobody here follows (left encoded), or ours: delivered at publish
            try:
                if not first <= sender <= last:
                    raise RejectedMessage(f"ShareBatchMsg.shares.agent: {sender} outside {first}-{last}")
                share = decode_nested(raw, ShareMsg)
                check_nested_share(share, self._agent_count)  # what decode() validates, and unit bearings
            except DecodeError:
                for f in followers:
                    f.counters.decode_errors += 1
                continue
            except RejectedMessage:
                for f in followers:
                    f.counters.rejected += 1
                continue
            valid.append(share)
        self._hand_out(valid)

    def _hand_out(self, shares: list[ShareMsg]) -> None:
        """Each valid share to the agents that follow its sender: `deliver(share)` for each, in order, or one
        `deliver_many` call per follower with its shares in that order (or all of them to the sink, when diverted)."""
        if self._diverted is not None:
            if shares:
                self._diverted(shares)
            return
        gathering: list[_BatchFollower] = []  # followers with deliver_many that these shares gave one
        for share in shares:
            for f in self._followers.get(share.agent, ()):
                if f.deliver_many is None:
                    f.deliver(share)
                else:
                    if not f.taken:
                        gathering.append(f)
                    f.taken.append(share)
        for f in gathering:
            taken, f.taken = f.taken, []
            f.deliver_many(taken)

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
        if share.agent in self._local and share.agent in self._followers:
            self._local_shares.append(share)

    def publish_all(self, shares: list[ShareMsg]) -> None:
        """`publish` of each, in order (a process's agents, of one batch, in one call)."""
        if not shares:
            return
        span = self._span_of(shares[0].agent)
        if not all(span[0] <= share.agent <= span[1] for share in shares):
            for share in shares:
                self.publish(share)
            return
        self.publish(shares[0])
        out, local, followed = self._out[span], self._local, self._followers
        for share in shares[1:]:
            out.add(share)
        self._local_shares.extend(s for s in shares[1:] if s.agent in local and s.agent in followed)

    def divert(self, sink: Callable[[list[ShareMsg]], None] | None) -> None:
        """Hand the valid shares that followers here follow to `sink(shares)`, in the order `_hand_out` would give
        them, instead of to each follower (agent.array_team holds one table for the process); None: to the followers
        again. Rejected shares are still counted in each follower's counters."""
        self._diverted = sink

    def flush(self) -> None:
        """Send what is queued now."""
        for out in self._out.values():
            out.flush()
