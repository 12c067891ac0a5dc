"""One world/clock subscription for a process's lockstep agents: each reads every tick once, as its own would."""

import asyncio

from agent.clock_ticks import CLOCK_TICKS_KEPT, ClockTicks
from transport.bridge import Inbox, Received
from transport.keys import Keys
from transport.messages import ClockTick, Counters, encode

KEYS = Keys("clock")


class OneSubscription:
    """The part of Transport that ClockTicks uses: subscribe(), here one Inbox the test pushes into."""

    def __init__(self) -> None:
        self.inboxes: list[Inbox] = []

    def subscribe(self, key_expr, *, maxlen, wakeup=None, inbox=None):
        assert key_expr == KEYS.world_clock()
        box = Inbox(asyncio.get_running_loop(), maxlen, wakeup)
        self.inboxes.append(box)
        return box


def tick(step: int) -> Received:
    return Received(KEYS.world_clock(), encode(ClockTick(step=step, time_s=0.05 * step, dt_s=0.05, lockstep=True)),
                    0.0)


def test_each_reader_takes_every_tick_once_decoded_once_and_a_bad_one_counted_by_each():
    async def body():
        transport = OneSubscription()
        ticks = ClockTicks(transport, KEYS)
        wakeups = [asyncio.Event(), asyncio.Event()]
        readers = [ticks.reader(w) for w in wakeups]
        counters = [Counters(), Counters()]
        (inbox,) = transport.inboxes  # one subscription for every reader
        for k in (1, 2):
            inbox.push(tick(k))
        inbox.push(Received(KEYS.world_clock(), b"\x01not a tick", 0.0))
        await asyncio.sleep(0)
        assert all(w.is_set() for w in wakeups)  # each reader's agent is woken by the arrival
        assert [t.step for t in readers[0].take(counters[0])] == [1, 2]
        inbox.push(tick(3))
        await asyncio.sleep(0)
        assert [t.step for t in readers[0].take(counters[0])] == [3]
        assert [t.step for t in readers[1].take(counters[1])] == [1, 2, 3]  # later, all the same ticks
        assert readers[0].take(counters[0]) == [] and readers[1].take(counters[1]) == []
        assert [c.decode_errors for c in counters] == [1, 1]
        assert ticks.decodes.decoded == 4  # three ticks and the bad payload, each decoded once for both
        late = ticks.reader(None)  # a restarted agent: the ticks from its start on
        inbox.push(tick(4))
        assert [t.step for t in late.take(Counters())] == [4]
        readers[1].close()  # a killed agent reads and is woken no more
        wakeups[1].clear()
        inbox.push(tick(5))
        await asyncio.sleep(0)
        assert readers[1].take(counters[1]) == [] and not wakeups[1].is_set()
        assert [t.step for t in readers[0].take(counters[0])] == [4, 5]
    asyncio.run(body())


def test_a_reader_that_falls_behind_keeps_the_newest_ticks_and_counts_the_rest():
    """As its own subscription of CLOCK_TICKS_KEPT would; control: a reader that kept up lost nothing."""
    async def body():
        transport = OneSubscription()
        ticks = ClockTicks(transport, KEYS)
        behind, current = ticks.reader(None), ticks.reader(None)
        (inbox,) = transport.inboxes
        extra = 5
        for k in range(CLOCK_TICKS_KEPT + extra):
            inbox.push(tick(k))
            if k % 4 == 0:
                current.take(Counters())
        current.take(Counters())
        got = [t.step for t in behind.take(Counters())]
        assert got == list(range(extra, CLOCK_TICKS_KEPT + extra))
        assert behind.dropped_overflow == extra and current.dropped_overflow == 0
    asyncio.run(body())
