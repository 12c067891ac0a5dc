"""Receive-side impairments: loss rates, Gilbert-Elliott bursts, latency order, duplication, partitions, seeding."""

import numpy as np
import pytest

from transport.faults import FaultLayer, Impairment


def deliver(layer, n, src=1, dt=0.05):
    got = []
    for k in range(n):
        layer.offer(src, k, k * dt)
        got += layer.release(k * dt)
    got += layer.release(1e9)
    return got


def test_clean_link_delivers_everything_in_order():
    assert deliver(FaultLayer(0), 500) == list(range(500))


def test_bernoulli_loss_rate_matches_and_is_counted():
    layer = FaultLayer(0, Impairment(loss=0.3), seed=4)
    got = deliver(layer, 20_000)
    assert abs(1 - len(got) / 20_000 - 0.3) < 0.015
    assert layer.counters.dropped_injected == 20_000 - len(got)


def test_gilbert_elliott_mean_loss_and_burst_length():
    layer = FaultLayer(0, Impairment(burst_loss=0.5, burst_length=8.0), seed=2)
    got = set(deliver(layer, 40_000))
    lost = np.array([k not in got for k in range(40_000)])
    assert abs(lost.mean() - 0.5) < 0.05
    starts = np.flatnonzero(np.diff(lost.astype(int)) == 1)
    assert 6.0 < lost.sum() / max(len(starts), 1) < 10.0  # mean burst length


def test_latency_delays_and_keeps_order_without_reorder():
    layer = FaultLayer(0, Impairment(latency_s=0.1, jitter_s=0.03), seed=1)
    for k in range(10):
        layer.offer(1, k, k * 0.01)
    assert layer.release(0.05) == []
    got = layer.release(1.0)
    assert got == list(range(10))


def test_duplication_delivers_second_copies():
    layer = FaultLayer(0, Impairment(duplicate=0.5), seed=3)
    got = deliver(layer, 2000)
    assert abs((len(got) - 2000) / 2000 - 0.5) < 0.05


def test_partition_blocks_a_source_until_lifted():
    layer = FaultLayer(0)
    layer.set_blocked({1})
    layer.offer(1, "a", 0.0)
    layer.offer(2, "b", 0.0)
    layer.set_blocked(set())
    layer.offer(1, "c", 0.0)
    assert layer.release(0.0) == ["b", "c"]
    assert layer.counters.partitioned == 1


def test_same_seed_same_drops_per_link_and_links_independent():
    a = FaultLayer(0, Impairment(loss=0.5), seed=9)
    b = FaultLayer(0, Impairment(loss=0.5), seed=9)
    assert deliver(a, 300, src=1) == deliver(b, 300, src=1)
    c = FaultLayer(0, Impairment(loss=0.5), seed=9)
    assert deliver(c, 300, src=2) != deliver(FaultLayer(0, Impairment(loss=0.5), seed=9), 300, src=1)


def test_per_link_override_applies_only_to_that_link():
    layer = FaultLayer(0, Impairment(), {(1, 0): Impairment(loss=1.0)})
    layer.offer(1, "x", 0.0)
    layer.offer(2, "y", 0.0)
    assert layer.release(0.0) == ["y"]


@pytest.mark.parametrize("kw", [dict(loss=1.5), dict(burst_loss=1.0), dict(burst_length=0.5), dict(latency_s=-1)])
def test_bad_impairments_raise(kw):
    with pytest.raises(ValueError):
        Impairment(**kw)


def test_a_clean_link_still_delivers_at_the_offered_time():
    """Lockstep offers a share for the next step: it must not come out earlier on a clean link."""
    layer = FaultLayer(0)
    layer.offer(1, "next-step", 0.10)
    assert layer.release(0.05) == []
    assert layer.release(0.10) == ["next-step"]


def test_a_receiver_with_no_impaired_link_takes_messages_at_once_except_from_a_partitioned_source():
    layer = FaultLayer(dst=1, per_link={(0, 2): Impairment(loss=0.5)})  # a link into another receiver
    assert layer.transparent and layer.passes(0) and layer.counters.offered == 1
    layer.set_blocked({0})
    assert not layer.passes(0) and layer.passes(2)  # offer() then counts the blocked one
    for impaired in (FaultLayer(dst=1, per_link={(0, 1): Impairment(latency_s=0.1)}),
                     FaultLayer(dst=1, default=Impairment(loss=0.1))):
        assert not impaired.transparent and not impaired.passes(0) and impaired.counters.offered == 0


def test_lockstep_latency_counts_from_the_send_and_a_latency_under_a_step_delays_nothing():
    """A share of step k (sent at t_k) is used at step k + 1 at the earliest; its latency runs from t_k, so 20 ms
    (under one 50 ms step) still makes step k + 1 and 120 ms makes step k + 3 (t_k + 150 ms), as on the wall clock."""
    dt = 0.05
    for latency_s, due_step in ((0.0, 1), (0.02, 1), (0.05, 1), (0.12, 3)):
        layer = FaultLayer(0, Impairment(latency_s=latency_s))
        layer.offer(1, "share of step 0", 0.0, earliest_s=dt)
        steps = [k for k in range(6) if layer.release(k * dt)]
        assert steps == [due_step], latency_s
    # the model it replaces, latency added after the step boundary, loses the step a 20 ms share was meant for
    old = FaultLayer(0, Impairment(latency_s=0.02))
    old.offer(1, "share of step 0", 0.0 + dt)
    assert [k for k in range(6) if old.release(k * dt)] == [2]


def test_offer_all_queues_and_counts_as_one_offer_each():
    """A lockstep agent offers a batch's shares in one call: the same release order and times, counters and draws as
    offer() of each, over clean, impaired (loss, latency, duplication) and partitioned links."""
    impaired = {(2, 0): Impairment(loss=0.3, latency_s=0.07, duplicate=0.2)}

    one_each, at_once = FaultLayer(0, per_link=impaired, seed=3), FaultLayer(0, per_link=impaired, seed=3)
    released_each, released_at_once = [], []
    for k in range(200):
        now_s = 0.05 * k
        if k in (50, 150):  # source 3 partitioned off for steps 50-149, after its link was in use
            for layer in (one_each, at_once):
                layer.set_blocked({3} if k == 50 else set())
        offers = [(src, (src, k), now_s, now_s + 0.05) for src in (1, 2, 3, 1)]
        for src, item, t, earliest in offers:
            one_each.offer(src, item, t, earliest)
        at_once.offer_all(offers)
        released_each += one_each.release(now_s)
        released_at_once += at_once.release(now_s)
    assert released_at_once == released_each
    assert at_once.counters == one_each.counters
    assert one_each.counters.partitioned == 100 and one_each.counters.dropped_injected > 0
    assert any(src == 2 for src, _ in released_each) and one_each.counters.duplicated > 0
    assert not any(src == 3 and 50 <= k < 150 for src, k in released_at_once)  # partitioned on the inline path too
