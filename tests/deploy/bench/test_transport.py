"""deploy/bench/transport.py on a tiny run: both paths measured through a real router, every figure present and sane."""

import math
import multiprocessing

import pytest

from deploy.bench.transport import bench_transport, raw_payload, share_message
from transport.messages import encode

KEYS = ("p50_latency_us", "p99_latency_us", "throughput_msgs_per_s", "raw_p50_latency_us", "raw_p99_latency_us",
        "raw_throughput_msgs_per_s", "p50_ratio", "throughput_ratio", "message_bytes", "messages")


def test_raw_payload_has_the_share_size():
    size = len(encode(share_message(7)))
    assert len(raw_payload(7, size)) == size
    assert raw_payload(7, size)[:8] != raw_payload(8, size)[:8]


@pytest.mark.processes
def test_small_run_reports_every_figure_and_cleans_up():
    figures = bench_transport(messages=200, warmup=20, seconds_throughput=0.6)
    assert set(KEYS) <= set(figures)
    assert figures["messages"] == 200
    assert figures["message_bytes"] == len(encode(share_message(1)))
    for key in KEYS:
        value = figures[key]
        assert isinstance(value, (int, float)) and math.isfinite(value) and value > 0, (key, value)
    for prefix in ("", "raw_"):
        p50, p99 = figures[prefix + "p50_latency_us"], figures[prefix + "p99_latency_us"]
        assert p50 <= p99  # finite and positive above; their size is the bench's printout, not a test's bound
    assert math.isclose(figures["p50_ratio"], figures["p50_latency_us"] / figures["raw_p50_latency_us"])
    assert math.isclose(figures["throughput_ratio"],
                        figures["throughput_msgs_per_s"] / figures["raw_throughput_msgs_per_s"])
    assert multiprocessing.active_children() == []
