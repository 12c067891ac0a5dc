"""The neighbour table: a share taken at once (`take`) leaves the table as `seen` then `update` would."""

from agent.neighbours import NeighbourTable
from transport.messages import ShareMsg


def share(agent: int, step: int, seq: int) -> ShareMsg:
    return ShareMsg(agent=agent, step=step, seq=seq, time_s=0.05 * step, bearings=[])


def test_take_is_seen_then_update_in_one_look_up():
    arrivals = [share(1, 3, 3), share(1, 2, 2), share(2, 5, 5), share(1, 3, 3), share(9, 1, 1), share(1, 4, 4)]
    taken, stepwise = NeighbourTable((1, 2)), NeighbourTable((1, 2))
    for k, s in enumerate(arrivals):
        stepwise.seen(s.agent, s.step)
        assert taken.take(s, float(k)) == stepwise.update(s, float(k))
    for j in (1, 2):
        a, b = taken.entries[j], stepwise.entries[j]
        assert (a.share, a.received_s, a.last_seq, a.seen_step, a.duplicates) == \
            (b.share, b.received_s, b.last_seq, b.seen_step, b.duplicates)
    assert taken.entries[1].last_seq == 4 and taken.entries[1].duplicates == 2  # the older and the repeated one


def test_seen_all_and_update_all_leave_the_table_as_seen_and_update_of_each():
    """The lockstep agent's one call per batch against one call per share; control: the table after the last share
    alone differs (the test sees the order and the duplicates)."""
    arrivals = [share(1, 3, 3), share(1, 2, 2), share(2, 5, 5), share(1, 3, 3), share(9, 1, 1), share(1, 4, 4)]
    at_once, stepwise, last_only = NeighbourTable((1, 2)), NeighbourTable((1, 2)), NeighbourTable((1, 2))
    at_once.seen_all(arrivals)
    assert at_once.update_all(arrivals, 2.0) == len(arrivals)  # each one counts as taken in, as update's callers count
    for s in arrivals:
        stepwise.seen(s.agent, s.step)
        stepwise.update(s, 2.0)
    last_only.seen_all(arrivals[-1:])
    last_only.update_all(arrivals[-1:], 2.0)

    def state(table):
        return [(e.share, e.received_s, e.last_seq, e.seen_step, e.duplicates) for e in table.entries.values()]
    assert state(at_once) == state(stepwise)
    assert state(last_only) != state(stepwise)
    assert at_once.entries[1].duplicates == 2 and at_once.entries[2].seen_step == 5
