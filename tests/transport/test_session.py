"""Sessions through a real router on loopback: pub/sub into inboxes, drop-oldest overflow, liveliness, clean close."""

import asyncio
import time

import pytest

from deploy.run.processes import free_tcp_port
from transport.bridge import Inbox, Received
from transport.session import SessionConfig, Transport, open_raw_session
from transport.router import router_config


@pytest.fixture
def router(loopback_router):
    return loopback_router


async def wait_for(predicate, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        await asyncio.sleep(0.01)
    return True


async def routed(send, inbox, timeout_s=5.0) -> bool:
    """Call `send()` (a probe put) every 50 ms until `inbox` holds a sample, then empty it: the subscription has
    reached the router and the publisher's side (instead of sleeping and hoping it has)."""
    deadline = time.monotonic() + timeout_s
    while not len(inbox):
        if time.monotonic() > deadline:
            return False
        send()
        await asyncio.sleep(0.05)  # the probe's pace, not a wait for something
    inbox.drain()
    return True


def test_inbox_drops_oldest_and_counts():
    async def main():
        box = Inbox(asyncio.get_running_loop(), maxlen=3)
        for k in range(5):
            box.push(Received("k", bytes([k]), 0.0))
        items = await box.wait(1.0)
        return [i.payload[0] for i in items], box.dropped_overflow
    assert asyncio.run(main()) == ([2, 3, 4], 2)


def test_inbox_wait_times_out_empty():
    async def main():
        box = Inbox(asyncio.get_running_loop())
        t0 = time.monotonic()
        items = await box.wait(0.05)
        return items, time.monotonic() - t0
    items, waited = asyncio.run(asyncio.wait_for(main(), 20))  # a wait that never times out fails here
    assert items == [] and waited >= 0.04  # it waited (no upper bound: wall time is the bench's business)


@pytest.mark.parametrize("separate_liveliness", [False, True])
def test_publish_subscribe_and_liveliness_through_router(router, separate_liveliness):
    """The same with liveliness watched through a second session of the watcher (the supervisor's and world's)."""
    async def main():
        cfg = SessionConfig(connect=(router,))
        a, b = Transport(cfg), Transport(cfg, separate_liveliness=separate_liveliness)
        try:
            inbox = b.subscribe("zf/t/**")
            alive = b.watch_liveliness("zf/t/agent/*")
            a.liveliness_token("zf/t/agent/4")
            assert await wait_for(lambda: len(alive) > 0)
            assert [x.kind for x in alive.drain()] == ["put"]
            pub = a.publisher("zf/t/agent/4/share")
            assert await routed(lambda: pub.put(b"probe"), inbox)
            for k in range(50):
                pub.put(bytes([k]))
            got = []
            deadline = time.monotonic() + 5
            while len(got) < 50 and time.monotonic() < deadline:
                got += await inbox.wait(0.5)
            assert [g.payload[0] for g in got] == list(range(50))
            a.close()  # undeclares the token: b hears it leave
            assert await wait_for(lambda: len(alive) > 0)
            assert [x.kind for x in alive.drain()] == ["delete"]
        finally:
            a.close()
            b.close()
    asyncio.run(asyncio.wait_for(main(), 20))


def test_one_token_of_a_session_dropped_and_one_inbox_closed_leave_the_others_alone(router):
    """One agent of a process killed: its liveliness token goes (a watcher hears the delete) while the process's
    other token stays; its inbox takes nothing more while another inbox of the same key still does."""
    async def main():
        cfg = SessionConfig(connect=(router,))
        a, b = Transport(cfg), Transport(cfg)
        try:
            alive = b.watch_liveliness("zf/t/agent/*")
            a.liveliness_token("zf/t/agent/1")
            a.liveliness_token("zf/t/agent/2")
            assert await wait_for(lambda: len(alive) >= 2)
            alive.drain()
            a.drop_liveliness_token("zf/t/agent/1")
            a.drop_liveliness_token("zf/t/agent/9")  # none: nothing happens
            assert await wait_for(lambda: len(alive) > 0)
            await asyncio.sleep(0.2)  # a wrong second delete would come now
            assert [(x.key, x.kind) for x in alive.drain()] == [("zf/t/agent/1", "delete")]
            dead, other = b.subscribe("zf/t/x"), b.subscribe("zf/t/x")
            dead.close()
            pub = a.publisher("zf/t/x")
            assert await routed(lambda: pub.put(b"probe"), other)
            assert len(dead) == 0 and dead.pushed == 0
        finally:
            a.close()
            b.close()
    asyncio.run(asyncio.wait_for(main(), 20))


def test_a_full_inbox_never_blocks_the_publisher_own_key(router):
    """Publishing on a key we subscribe to, with a stalled loop, must neither block nor grow memory."""
    async def main():
        t = Transport(SessionConfig(connect=(router,)))
        try:
            inbox = t.subscribe("zf/t/self", maxlen=10)
            pub = t.publisher("zf/t/self")
            for _ in range(5000):  # the loop does not run during this: a blocking put would hang the test here
                pub.put(b"x" * 100)
            assert await wait_for(lambda: inbox.dropped_overflow > 0)
            items = inbox.drain()
            return len(items), inbox.dropped_overflow
        finally:
            t.close()
    kept, dropped = asyncio.run(asyncio.wait_for(main(), 20))  # 20 s bound: never blocked, never hung
    assert kept <= 10 and dropped > 0


def test_close_does_not_hang_when_the_router_died_first():
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    r = open_raw_session(router_config([endpoint]))

    async def main():
        t = Transport(SessionConfig(connect=(endpoint,)))
        t.subscribe("zf/x/**")
        t.liveliness_token("zf/x/agent/0")
        assert await wait_for(lambda: list(t._session.info.routers_zid()))
        r.close()
        assert await wait_for(lambda: not list(t._session.info.routers_zid()))  # the session saw the router go
        t.close()
        t.close()  # twice is fine
    asyncio.run(asyncio.wait_for(main(), 20))  # a close that hangs fails here


def test_bad_session_config_is_a_clear_error():
    with pytest.raises(ValueError, match="mode"):
        SessionConfig(mode="mesh")
    with pytest.raises(ValueError, match="endpoint"):
        SessionConfig(connect=("127.0.0.1:7447",))


def test_shared_subscriptions_deliver_to_every_inbox(router):
    """Several readers in one process: one Zenoh subscriber per key expression, fanned out to each inbox."""
    async def main():
        cfg = SessionConfig(connect=(router,))
        pub_side, sub_side = Transport(cfg), Transport(cfg)
        try:
            a = sub_side.subscribe("zf/t/clock")
            b = sub_side.subscribe("zf/t/clock")          # same key: shares the subscriber
            r1 = sub_side.subscribe("zf/t/agent/1/share")
            r2 = sub_side.subscribe("zf/t/agent/2/share")
            assert len(sub_side._owned.handles) == 3  # one per distinct key expression
            probe = sub_side.subscribe("zf/t/probe")  # declared last: when it is routed, so are the others
            assert await routed(lambda: pub_side.put("zf/t/probe", b"p"), probe)
            pub_side.put("zf/t/clock", b"c")
            pub_side.put("zf/t/agent/1/share", b"one")
            pub_side.put("zf/t/agent/2/share", b"two")
            pub_side.put("zf/t/agent/3/share", b"nobody")
            pub_side.put("zf/t/probe", b"after")  # sent last: once it is in, agent/3's would be too
            assert await wait_for(lambda: len(a) and len(b) and len(r1) and len(r2) and len(probe))
            return ([x.payload for x in a.drain()], [x.payload for x in b.drain()],
                    [x.payload for x in r1.drain()], [x.payload for x in r2.drain()])
        finally:
            pub_side.close()
            sub_side.close()
    assert asyncio.run(asyncio.wait_for(main(), 20)) == ([b"c"], [b"c"], [b"one"], [b"two"])


def test_a_late_liveliness_watcher_is_told_who_is_alive(router):
    async def main():
        cfg = SessionConfig(connect=(router,))
        holder, watcher = Transport(cfg), Transport(cfg)
        try:
            holder.liveliness_token("zf/t/agent/7")
            first = watcher.watch_liveliness("zf/t/agent/*")
            assert await wait_for(lambda: len(first) > 0)
            late = watcher.watch_liveliness("zf/t/agent/*")  # shares the subscriber, replays the alive set
            return [(x.key, x.kind) for x in late.drain()]
        finally:
            holder.close()
            watcher.close()
    assert asyncio.run(asyncio.wait_for(main(), 20)) == [("zf/t/agent/7", "put")]


def test_a_polled_inbox_takes_samples_at_drain_and_counts_a_full_ring(router):
    """poll(): no callback thread; samples wait in Zenoh's ring until drain(), shared by inboxes of one key."""
    from transport.polled import RING_CAPACITY

    async def main():
        cfg = SessionConfig(connect=(router,))
        a, b = Transport(cfg), Transport(cfg)
        try:
            one = b.poll("zf/t/agent/1/share", maxlen=8)
            two = b.poll("zf/t/agent/1/share", maxlen=8)
            b.poll("zf/t/agent/2/share", inbox=two)
            assert one.polled and two.polled
            with pytest.raises(ValueError, match="polled"):
                b.subscribe("zf/t/agent/3/share", inbox=one)  # a polled inbox never turns into a woken one
            pub1, pub2 = a.publisher("zf/t/agent/1/share"), a.publisher("zf/t/agent/2/share")
            probe = b.subscribe("zf/t/probe")  # a woken subscription declared after the polled ones

            async def arrived() -> bool:  # a marker put after the samples: in order, so they are in the ring too
                a.put("zf/t/probe", b"marker")
                return await wait_for(lambda: len(probe)) and bool(probe.drain())

            assert await routed(lambda: a.put("zf/t/probe", b"p"), probe)
            pub1.put(b"\x01")
            pub2.put(b"\x02")
            assert await arrived()
            assert len(one) == 0  # nothing moves before a drain
            got_one = [(i.key, i.payload) for i in one.drain()]
            got_two = sorted((i.key, i.payload) for i in two.drain())
            for k in range(RING_CAPACITY + 50):  # the ring overflows between two drains
                pub1.put(bytes([k % 256]))
            assert await arrived()
            kept = one.drain()
            return got_one, got_two, len(kept), one.dropped_overflow
        finally:
            a.close()
            b.close()
    got_one, got_two, kept, dropped = asyncio.run(asyncio.wait_for(main(), 20))
    assert got_one == [("zf/t/agent/1/share", b"\x01")]
    assert got_two == [("zf/t/agent/1/share", b"\x01"), ("zf/t/agent/2/share", b"\x02")]
    assert kept == 8 and dropped >= 1
