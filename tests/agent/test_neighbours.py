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
