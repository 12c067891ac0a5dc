"""deploy/bench/liveliness.py on a tiny run: both receivers see every token and the samples, and report their CPU."""

import math

import pytest

from deploy.bench.liveliness import measure


@pytest.mark.processes
@pytest.mark.parametrize("separate", [False, True])
def test_a_small_run_sees_every_token_and_the_samples(separate):
    figures = measure(separate, tokens=40, window_s=1.0)
    assert figures["tokens_seen"] == 40
    assert figures["received_per_s"] > 100  # 1,000 a second are sent
    assert math.isfinite(figures["cpu_cores"]) and figures["cpu_cores"] > 0
