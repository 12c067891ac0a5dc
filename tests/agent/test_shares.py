"""Shares reach agents through one interface whether they travel per key or in batches; bad ones are counted by
every follower and dropped."""

import asyncio
import math


from agent.shares import BatchShares, KeyShares
from transport.bridge import Inbox, Received
from transport.decode_cache import SharedDecodes
from transport.keys import Keys
from transport.messages import Counters, ShareBatchMsg, SharedBearing, ShareMsg, encode
from transport.session import SessionConfig, Transport

from tests.agent.conftest import routed, until

KEYS = Keys("shares")


def share(agent: int, seq: int, bearing=(0.0, 1.0, 0.0)) -> ShareMsg:
    return ShareMsg(agent=agent, step=seq, seq=seq, time_s=0.05 * seq,
                    bearings=[SharedBearing(neighbour=(agent + 1) % 4, bearing_world=bearing)])


def test_shares_cross_between_processes_in_batches_and_bad_ones_are_counted_by_each_follower(loopback_router):
    endpoint = loopback_router

    async def body():
        spans = ((0, 1), (2, 3))
        sender_t = Transport(SessionConfig(connect=(endpoint,)))
        receiver_t = Transport(SessionConfig(connect=(endpoint,)))
        try:
            sender = BatchShares(sender_t, KEYS, spans, agent_count=4, lockstep=False)
            receiver = BatchShares(receiver_t, KEYS, spans, agent_count=4, lockstep=False)
            got = {2: [], 3: []}
            counters = {2: Counters(), 3: Counters()}
            receiver.follow(2, (0, 1), got[2].append, counters[2], None)
            receiver.follow(3, (1, 3), got[3].append, counters[3], None)
            assert await routed(sender_t, receiver_t)
            sender.publish(share(0, 1))
            sender.publish(share(1, 1, bearing=(0.0, 0.5, 0.0)))  # not a unit vector
            await asyncio.sleep(0)
            sender.publish(share(1, 2))  # a later loop iteration: a second batch
            # a peer that slips a share of agent 3 into batch 0-1, and one that sends a share where a batch goes
            sender_t.put(KEYS.batch_share(0, 1), encode(ShareBatchMsg(first=0, last=1, shares=[share(3, 1)])))
            sender_t.put(KEYS.batch_share(0, 1), encode(share(3, 1)))  # not a batch: a decode error

            def polled():
                receiver.poll()
                return len(got[3]) == 1 and counters[2].decode_errors == 1
            assert await until(polled)
            assert [(s.agent, s.seq) for s in got[2]] == [(0, 1), (1, 2)]
            assert [(s.agent, s.seq) for s in got[3]] == [(1, 2)]
            assert counters[2].rejected == 1  # the share that is not a unit vector
            assert counters[3].rejected == 2  # that one too (it follows 1), and agent 3's share in the wrong batch
            assert counters[3].decode_errors == 0  # a batch that does not decode is counted once per process
        finally:
            sender_t.close()
            receiver_t.close()
    asyncio.run(body())


def test_shared_decodes_decode_a_payload_once_but_count_bad_ones_for_every_reader():
    decodes = SharedDecodes(ShareMsg, agent_count=4, max_entries=2)
    good = encode(share(0, 1))
    a, b = Counters(), Counters()
    first, second = decodes.decode_counted(good, a), decodes.decode_counted(bytes(good), b)
    assert first is second and first.seq == 1 and decodes.decoded == 1
    for counters in (a, b):
        assert decodes.decode_counted(b"junk", counters) is None
    assert a.decode_errors == b.decode_errors == 1 and decodes.decoded == 2
    outside = encode(ShareMsg(agent=9, step=1, seq=1, time_s=0.0, bearings=[]))
    assert decodes.decode_counted(outside, a) is None and a.rejected == 1
    assert decodes.decoded == 3  # the memo held two payloads: it started afresh
    assert not math.isnan(decodes.decode_counted(good, a).time_s) and decodes.decoded == 4


def test_shares_per_key_reach_every_follower_once_decoded_and_a_forged_sender_is_rejected(loopback_router):
    """Per key (one agent to a process, or several in one): the same interface as batches."""
    async def body():
        sender_t = Transport(SessionConfig(connect=(loopback_router,)))
        receiver_t = Transport(SessionConfig(connect=(loopback_router,)))
        try:
            sender = KeyShares(sender_t, KEYS, agent_count=4, lockstep=False)
            receiver = KeyShares(receiver_t, KEYS, agent_count=4, lockstep=True)
            sender.follow(0, (), lambda s: None, Counters(), None)  # declares agent 0's publisher
            got = {1: [], 2: []}
            counters = {1: Counters(), 2: Counters()}
            wakeups = {1: asyncio.Event(), 2: asyncio.Event()}
            for i in (1, 2):
                receiver.follow(i, (0,), got[i].append, counters[i], wakeups[i])
            assert await routed(sender_t, receiver_t)
            sender.publish(share(0, 1))
            sender_t.put(KEYS.agent_share(0), encode(share(3, 1)))  # names agent 3 on agent 0's key
            sender_t.put(KEYS.agent_share(0), encode(share(0, 2, bearing=(0.0, 2.0, 0.0))))  # not a unit vector
            sender_t.put(KEYS.agent_share(0), b"junk")
            assert await until(lambda: wakeups[1].is_set() and wakeups[2].is_set())  # lockstep: woken on arrival

            def polled():
                receiver.poll()
                return all(c.decode_errors == 1 for c in counters.values())
            assert await until(polled)
            for i in (1, 2):
                assert [(s.agent, s.seq) for s in got[i]] == [(0, 1)]
                assert counters[i].rejected == 2
            assert got[1][0] is got[2][0]  # decoded once for the process
        finally:
            sender_t.close()
            receiver_t.close()
    asyncio.run(body())


def test_shares_between_agents_of_one_process_stay_in_it_and_others_still_cross(loopback_router):
    """Wall clock, batched: a share of a local agent reaches its local followers at the next poll without the wire
    (what arrives on an all-local batch's key is not even subscribed to); a remote batch still crosses."""
    async def body():
        spans = ((0, 1), (2, 3))
        local_t = Transport(SessionConfig(connect=(loopback_router,)))
        remote_t = Transport(SessionConfig(connect=(loopback_router,)))
        try:
            shares = BatchShares(local_t, KEYS, spans, agent_count=4, lockstep=False, local=frozenset({0, 1}))
            remote = BatchShares(remote_t, KEYS, spans, agent_count=4, lockstep=False, local=frozenset({2, 3}))
            got = {0: [], 1: []}
            counters = {0: Counters(), 1: Counters()}
            shares.follow(0, (1, 2), got[0].append, counters[0], None)
            shares.follow(1, (0,), got[1].append, counters[1], None)
            remote.follow(2, (0,), lambda s: None, Counters(), None)  # declares nothing it needs: batch 0-1 only
            assert await routed(local_t, remote_t)
            shares.publish(share(0, 1))
            shares.publish(share(1, 1))
            assert got == {0: [], 1: []}  # not before the next poll: as if it had crossed the wire
            # an outsider's batch on the local batch's key, naming a local agent: never taken
            remote_t.put(KEYS.batch_share(0, 1), encode(ShareBatchMsg(first=0, last=1, shares=[share(1, 9)])))
            remote.publish(share(2, 1))

            def polled():
                shares.poll()
                return len(got[0]) == 2
            assert await until(polled)
            shares.poll()  # the forged batch left the same session before share 2's: it has arrived if taken
            assert [(s.agent, s.seq) for s in got[0]] == [(1, 1), (2, 1)]
            assert [(s.agent, s.seq) for s in got[1]] == [(0, 1)]
            assert counters[0].decode_errors == counters[0].rejected == 0
        finally:
            local_t.close()
            remote_t.close()
    asyncio.run(body())


def test_the_one_pass_check_of_a_batched_share_refuses_what_validate_and_check_share_refuse():
    import math
    from agent.shares import check_nested_share, check_share
    from transport.messages import RejectedMessage, SharedBearing, ShareMsg, validate

    def share(agent=1, neighbour=2, bearing=(0.6, 0.8, 0.0), range_m=math.nan, v=1):
        return ShareMsg(v=v, agent=agent, step=3, seq=1, time_s=0.1, values={},
                        bearings=[SharedBearing(neighbour=0, bearing_world=(1.0, 0.0, 0.0), range_m=1.0),
                                  SharedBearing(neighbour=neighbour, bearing_world=bearing, range_m=range_m)])

    def both(s):
        verdicts = []
        for check in (lambda: check_nested_share(s, 5), lambda: (validate(s, agent_count=5), check_share(s))):
            try:
                check()
                verdicts.append("ok")
            except RejectedMessage as exc:
                verdicts.append(str(exc).split(":")[0])
        return verdicts

    cases = [share(), share(agent=5), share(neighbour=7), share(range_m=-1.0), share(range_m=2.0e6),
             share(bearing=(0.6, 0.8, 0.1)), share(bearing=(math.nan, 0.0, 1.0)), share(v=2)]
    verdicts = [both(s) for s in cases]
    assert [a for a, _ in verdicts] == [b for _, b in verdicts]
    assert [a for a, _ in verdicts] == ["ok", "ShareMsg.agent", "ShareMsg[1].neighbour", "ShareMsg[1].range_m",
                                        "ShareMsg[1].range_m", "ShareMsg.bearings.bearing_world",
                                        "ShareMsg.bearings.bearing_world", "ShareMsg.v"]


def test_lockstep_batches_hand_each_follower_its_shares_in_one_call_in_the_order_one_call_each_gives(loopback_router):
    """Lockstep, batched, a follower with deliver_many: one call per arriving batch (and one for the local shares)
    with the valid shares it follows, in the order `deliver` alone is called with them; local shares stay in the
    process in lockstep too. Control: the follower without deliver_many, on the same traffic."""
    async def body():
        spans = ((0, 1), (2, 3))
        local_t = Transport(SessionConfig(connect=(loopback_router,)))
        remote_t = Transport(SessionConfig(connect=(loopback_router,)))
        try:
            shares = BatchShares(local_t, KEYS, spans, agent_count=4, lockstep=True, local=frozenset({0, 1}))
            remote = BatchShares(remote_t, KEYS, spans, agent_count=4, lockstep=True, local=frozenset({2, 3}))
            calls: list[list[tuple[int, int]]] = []
            one_each: list[tuple[int, int]] = []
            counters = {0: Counters(), 1: Counters()}
            shares.follow(0, (1, 2, 3), lambda s: calls.append([("deliver", s.agent)]), counters[0], asyncio.Event(),
                          deliver_many=lambda many: calls.append([(s.agent, s.seq) for s in many]))
            shares.follow(1, (0, 2, 3), lambda s: one_each.append((s.agent, s.seq)), counters[1], asyncio.Event())
            remote.follow(2, (0,), lambda s: None, Counters(), asyncio.Event())
            assert await routed(local_t, remote_t)
            shares.publish(share(0, 1))
            shares.publish(share(1, 1))
            # an outsider's batch on the local batch's key: never taken (its own batch is not taken off the wire)
            remote_t.put(KEYS.batch_share(0, 1), encode(ShareBatchMsg(first=0, last=1, shares=[share(1, 9)])))
            remote.publish(share(2, 1))
            remote.publish(share(3, 1, bearing=(0.0, 0.5, 0.0)))  # not a unit vector: rejected by each follower
            remote.publish(share(3, 2))  # the same loop iteration: the same batch, after it

            def polled():
                shares.poll()
                return len(calls) == 2
            assert await until(polled)
            assert calls == [[(1, 1)], [(2, 1), (3, 2)]]  # the local shares, then the remote batch
            assert one_each == [(0, 1), (2, 1), (3, 2)]  # the control: what deliver alone is called with
            assert counters[0].rejected == counters[1].rejected == 1
            shares.poll()  # the outsider's batch left its session before the remote batch: it has arrived if taken
            assert len(calls) == 2 and len(one_each) == 3
        finally:
            local_t.close()
            remote_t.close()
    asyncio.run(body())


class OnePolledKey:
    """The part of Transport a wall-clock BatchShares reads through: poll(), here one Inbox per key the test fills."""

    def __init__(self) -> None:
        self.inboxes: dict[str, Inbox] = {}

    def poll(self, key_expr, *, maxlen):
        box = self.inboxes[key_expr] = Inbox(asyncio.get_running_loop(), maxlen, polled=True)
        return box


def test_a_batch_is_read_share_by_share_so_a_bad_share_costs_only_its_own_followers():
    """Only the followed senders' shares of a batch are decoded: a share nobody here follows may be anything, a bad
    followed one is counted by its followers (decode error or rejection), one whose sender cannot be read once.
    Control: decoded whole, as before, the same batch is one decode error and the good share is lost."""
    import msgspec
    import pytest

    from transport.messages import DecodeError, ShareBatchEnvelope, decode

    def bad(agent: int) -> msgspec.Raw:  # a share whose step is text: a schema error
        return msgspec.Raw(msgspec.msgpack.encode({"v": 1, "agent": agent, "step": "x", "seq": 1, "time_s": 0.0,
                                                   "bearings": []}))

    async def body():
        transport = OnePolledKey()
        shares = BatchShares(transport, KEYS, ((0, 2), (3, 4)), agent_count=5, lockstep=False, local=frozenset({3, 4}))
        got = {3: [], 4: []}
        counters = {3: Counters(), 4: Counters()}
        shares.follow(3, (0,), got[3].append, counters[3], None)
        shares.follow(4, (0, 1), got[4].append, counters[4], None)
        unit_off = share(0, 2, bearing=(0.0, 0.5, 0.0))
        payload = encode(ShareBatchEnvelope(first=0, last=2, shares=[
            msgspec.Raw(encode(share(0, 1))), bad(1), bad(2), msgspec.Raw(msgspec.msgpack.encode(7)),
            msgspec.Raw(encode(unit_off)), msgspec.Raw(encode(share(1, 3)))]))
        transport.inboxes[KEYS.batch_share(0, 2)].push(Received(KEYS.batch_share(0, 2), payload, 0.0))
        shares.poll()
        assert [(s.agent, s.seq) for s in got[3]] == [(0, 1)]
        assert [(s.agent, s.seq) for s in got[4]] == [(0, 1), (1, 3)]
        assert counters[4].decode_errors == 1 and counters[3].decode_errors == 1  # agent 1's bad share; the 7, once
        assert counters[3].rejected == counters[4].rejected == 1  # agent 0's bearing that is not a unit vector
        with pytest.raises(DecodeError):  # the control
            decode(payload, ShareBatchMsg, agent_count=5)
    asyncio.run(body())
