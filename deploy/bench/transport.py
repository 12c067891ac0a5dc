"""`bench transport`: round-trip latency and one-way throughput of share-sized messages, zenflock path vs raw zenoh.

The parent: it spawns the router and two clients (deploy/bench/transport_children.py), schedules interleaved
blocks on both paths (deploy/bench/transport_paths.py; raw zenoh lives in transport/raw_baseline.py) and reports.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import time
from pathlib import Path

import numpy as np

from deploy.bench.transport_children import PONG_TIMEOUT_S, REPLY_MARGIN_S, child_main
from deploy.bench.dispatch import BenchOptions
from deploy.bench.transport_paths import raw_payload, share_message
from deploy.run.processes import free_tcp_port
from transport.messages import encode

__all__ = ["bench_transport", "raw_payload", "run", "share_message"]

PATHS = ("zenflock", "raw")
LATENCY_BLOCKS = 10         # per path, interleaved zenflock, raw, zenflock, raw, ...
THROUGHPUT_BLOCKS = 3       # per path, interleaved the same way
START_TIMEOUT_S = 20.0      # child processes up, sessions open, subscriptions routed
SETTLE_S = 0.3              # after a throughput burst, let queued messages reach the receiver


class _Child:
    def __init__(self, ctx, role: str, endpoint: str, token: str, size: int, keys_dir: str | None = None,
                 netns: str | None = None) -> None:
        self.role = role
        self.conn, child_conn = ctx.Pipe()
        self.process = ctx.Process(target=child_main, args=(role, child_conn, endpoint, token, size, keys_dir, netns),
                                   name=f"bench-transport-{role}", daemon=True)
        self.process.start()
        child_conn.close()

    def call(self, timeout_s: float, *command):
        if command:
            self.conn.send(command)
        if not self.conn.poll(timeout_s):
            raise RuntimeError(f"bench transport: {self.role} process gave no answer to {command[:1]} "
                               f"within {timeout_s:.0f} s (alive: {self.process.is_alive()})")
        try:
            answer = self.conn.recv()
        except EOFError:
            raise RuntimeError(f"bench transport: {self.role} process died "
                               f"(exit code {self.process.exitcode})") from None
        return answer[0] if len(answer) == 1 else answer

    def close(self) -> None:
        try:
            if self.process.is_alive():
                self.conn.send(("stop",))
        except OSError:
            pass
        self.process.join(3.0)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(3.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(3.0)
        self.conn.close()


def _split(total: int | float, parts: int) -> list:
    if isinstance(total, int):
        return [total // parts + (1 if k < total % parts else 0) for k in range(parts)]
    return [total / parts] * parts


def bench_transport(*, messages: int = 5000, warmup: int = 200, seconds_throughput: float = 3.0) -> dict:
    """Round-trip p50/p99 latency (µs) and one-way throughput (msgs/s) of share-sized messages, both paths.

    Topology: a router on 127.0.0.1 and two client processes of it (measurer, echo), spawned.
    zenflock path: Transport + Inbox + encode/decode(ShareMsg) + a clean FaultLayer on both sides;
    raw path: bare zenoh sessions with a minimal asyncio bridge and raw bytes of the same size.
    The paths run in interleaved blocks of one run, so load from elsewhere hits both alike.
    `messages` round trips per path (after `warmup` discarded ones); `seconds_throughput` of streaming per path.
    """
    if messages < 1 or warmup < 0 or seconds_throughput <= 0:
        raise ValueError(f"need messages >= 1, warmup >= 0, seconds_throughput > 0: "
                         f"got {messages}, {warmup}, {seconds_throughput}")
    size = len(encode(share_message(1)))
    if len(raw_payload(1, size)) != size:
        raise AssertionError("raw payload size differs from the share message's")
    ctx = mp.get_context("spawn")
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    token = f"{os.getpid()}-{time.monotonic_ns() % 1_000_000}"
    children: list[_Child] = []
    rtts = {p: [] for p in PATHS}
    rates = {p: [] for p in PATHS}
    try:
        for role in ("router", "echo", "measure"):
            children.append(_Child(ctx, role, endpoint, token, size))
            children[-1].call(START_TIMEOUT_S)  # "ready": the router first, so clients connect at once
        echo, measurer = children[1:]
        for path in PATHS:
            if not measurer.call(START_TIMEOUT_S + REPLY_MARGIN_S, "connect", path, START_TIMEOUT_S):
                raise RuntimeError(f"bench transport: no echo on the {path} path within {START_TIMEOUT_S:.0f} s")
            _ping(measurer, path, warmup)
        for block in _split(messages, LATENCY_BLOCKS):
            for path in PATHS:
                rtts[path] += _ping(measurer, path, block)
        for seconds in _split(float(seconds_throughput), THROUGHPUT_BLOCKS):
            for path in PATHS:
                echo.call(REPLY_MARGIN_S, "count", path)
                measurer.call(seconds + REPLY_MARGIN_S, "stream", path, seconds)
                time.sleep(SETTLE_S)
                rates[path].append(echo.call(3 * REPLY_MARGIN_S, "counted"))
    finally:
        for child in reversed(children):  # clients first, the router last
            child.close()
    return _figures(rtts, rates, size, messages)


def _ping(measurer: _Child, path: str, n: int) -> list[float]:
    if n == 0:
        return []
    answer = measurer.call(n * PONG_TIMEOUT_S + REPLY_MARGIN_S, "ping", path, n)
    if isinstance(answer, str):
        raise RuntimeError(f"bench transport, {path} path: {answer}")
    return answer


def _figures(rtts: dict, rates: dict, size: int, messages: int) -> dict:
    us = {p: np.asarray(rtts[p]) * 1e6 for p in PATHS}
    p50 = {p: float(np.percentile(us[p], 50)) for p in PATHS}
    p99 = {p: float(np.percentile(us[p], 99)) for p in PATHS}
    # messages received over the seconds spent receiving them, all blocks of a path together
    rate = {p: sum(c for c, _ in rates[p]) / max(1e-9, sum(s for _, s in rates[p])) for p in PATHS}
    return {
        "p50_latency_us": p50["zenflock"],
        "p99_latency_us": p99["zenflock"],
        "throughput_msgs_per_s": rate["zenflock"],
        "raw_p50_latency_us": p50["raw"],
        "raw_p99_latency_us": p99["raw"],
        "raw_throughput_msgs_per_s": rate["raw"],
        "p50_ratio": p50["zenflock"] / p50["raw"] if p50["raw"] > 0 else math.inf,
        "throughput_ratio": rate["zenflock"] / rate["raw"] if rate["raw"] > 0 else 0.0,
        "message_bytes": size,
        "messages": messages,
    }


def bench_transport_secure(*, messages: int = 3000, warmup: int = 200) -> dict:
    """`--secure`: round trips of the zenflock path through a plain router and through a secure one (mutual TLS,
    a 100-agent run's default-deny access control checked on every message), two topologies up at once and
    measured in interleaved blocks, so the p50 ratio secure / plain is of one run."""
    import tempfile
    from deploy.run.keys import write_keys
    size = len(encode(share_message(1)))
    ctx = mp.get_context("spawn")
    token = f"{os.getpid()}-{time.monotonic_ns() % 1_000_000}"
    rtts: dict[str, list[float]] = {"plain": [], "secure": []}
    children: list[_Child] = []
    with tempfile.TemporaryDirectory(prefix="zenflock-bench-keys-") as keys_dir:
        write_keys(Path(keys_dir), 1, ["main"])
        measurers = {}
        try:
            for kind in rtts:
                scheme = "tls" if kind == "secure" else "tcp"
                endpoint = f"{scheme}/127.0.0.1:{free_tcp_port()}"
                folder = keys_dir if kind == "secure" else None
                for role in ("router", "echo", "measure"):
                    children.append(_Child(ctx, role, endpoint, f"{token}-{kind}", size, folder))
                    children[-1].call(START_TIMEOUT_S)
                measurers[kind] = children[-1]
            rtts = interleaved_round_trips(measurers, messages, warmup)
        finally:
            for child in reversed(children):
                child.close()
    us = {k: np.asarray(v) * 1e6 for k, v in rtts.items()}
    p50 = {k: float(np.percentile(v, 50)) for k, v in us.items()}
    return {"plain_p50_latency_us": p50["plain"], "secure_p50_latency_us": p50["secure"],
            "plain_p99_latency_us": float(np.percentile(us["plain"], 99)),
            "secure_p99_latency_us": float(np.percentile(us["secure"], 99)),
            "secure_p50_ratio": p50["secure"] / p50["plain"] if p50["plain"] > 0 else math.inf,
            "message_bytes": size, "messages": messages}


def interleaved_round_trips(measurers: dict[str, _Child], messages: int, warmup: int) -> dict[str, list[float]]:
    """Round trips (s) of the zenflock path through each measurer's topology, `messages` each after `warmup`, in
    interleaved blocks (load from elsewhere hits all alike): a ratio of two of them is of one run."""
    for kind, measurer in measurers.items():
        if not measurer.call(START_TIMEOUT_S + REPLY_MARGIN_S, "connect", "zenflock", START_TIMEOUT_S):
            raise RuntimeError(f"bench: no echo on the {kind} path within {START_TIMEOUT_S:.0f} s")
        _ping(measurer, "zenflock", warmup)
    rtts: dict[str, list[float]] = {kind: [] for kind in measurers}
    for block in _split(messages, LATENCY_BLOCKS):
        for kind, measurer in measurers.items():
            rtts[kind] += _ping(measurer, "zenflock", block)
    return rtts


def run(options: BenchOptions) -> dict:
    """`zenflock bench transport`: 5000 round trips and 3 s of streaming per path; --secure: plain vs secure."""
    if options.secure:
        return bench_transport_secure()
    return bench_transport()
