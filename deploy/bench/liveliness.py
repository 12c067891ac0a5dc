"""`zenflock bench liveliness`: what watching many liveliness tokens costs a process that also takes in many samples.

The supervisor of a 500-robot run watches 500 tokens (`agent/*`) and takes in 1,000 statuses a second. With the
liveliness subscriber on the session that receives the statuses, Zenoh matches every arriving sample against the token
resources too; on a second session (transport.session.Transport(separate_liveliness=True)) it does not. This bench
measures the receiving process's CPU both ways, interleaved, through the runtime's own Transport: a holder process
declares the tokens and publishes status-sized samples at a fixed rate through a router; a receiver process polls them
as the supervisor does (every 50 ms) and reports its CPU (all threads) over the sending window.
"""

from __future__ import annotations

import asyncio
import multiprocessing as mp
import time

from deploy.bench.dispatch import BenchOptions
from deploy.run.processes import free_tcp_port

TOKENS = 500
RATE_HZ = 1000.0  # samples per second, spread over the tokens' status keys
PAYLOAD_BYTES = 450  # a StatusMsg's size
WINDOW_S = 8.0  # the receiver's measured window, after SETTLE_S
SETTLE_S = 2.0
REPEATS = 2  # of each variant, interleaved


def _holder(endpoint: str, tokens: int, seconds: float, ready) -> None:
    from transport.session import SessionConfig, Transport

    async def main() -> None:
        transport = Transport(SessionConfig(connect=(endpoint,)))
        try:
            publishers = []
            for i in range(tokens):
                transport.liveliness_token(f"zf/bench/agent/{i}")
                publishers.append(transport.publisher(f"zf/bench/agent/{i}/status"))
            ready.set()
            payload = bytes(PAYLOAD_BYTES)
            start = time.monotonic()
            k = 0
            while time.monotonic() - start < seconds:
                publishers[k % tokens].put(payload)
                k += 1
                if k % 50 == 0:  # 50 samples, then sleep to the rate
                    await asyncio.sleep(max(0.0, start + k / RATE_HZ - time.monotonic()))
        finally:
            transport.close()
    asyncio.run(main())


def _receiver(endpoint: str, tokens_wanted: int, separate: bool, window_s: float, result) -> None:
    from transport.session import SessionConfig, Transport

    async def main() -> None:
        transport = Transport(SessionConfig(connect=(endpoint,)), separate_liveliness=separate)
        try:
            alive = transport.poll_liveliness("zf/bench/agent/*", maxlen=10_000)
            statuses = transport.poll("zf/bench/agent/*/status", maxlen=100_000)
            tokens, received = set(), 0
            deadline = time.monotonic() + SETTLE_S
            while time.monotonic() < deadline or len(tokens) < tokens_wanted:
                tokens.update(item.key for item in alive.drain() if item.kind == "put")
                statuses.drain()
                await asyncio.sleep(0.05)
                if time.monotonic() > deadline + 20.0:
                    break  # the holder never came: reported below
            cpu0, wall0 = time.process_time(), time.monotonic()
            while time.monotonic() - wall0 < window_s:
                received += len(statuses.drain())
                alive.drain()
                await asyncio.sleep(0.05)
            result.put({"tokens_seen": len(tokens), "received_per_s": received / window_s,
                        "cpu_cores": (time.process_time() - cpu0) / (time.monotonic() - wall0)})
        finally:
            transport.close()
    asyncio.run(main())


def measure(separate: bool, tokens: int = TOKENS, window_s: float = WINDOW_S) -> dict:
    """One receiver's CPU (cores, all threads) over `window_s` while `tokens` tokens live and samples arrive."""
    from transport.router import router_config
    from transport.session import open_raw_session
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_raw_session(router_config([endpoint]))
    ctx = mp.get_context("spawn")
    result, ready = ctx.Queue(), ctx.Event()
    receiver = ctx.Process(target=_receiver, args=(endpoint, tokens, separate, window_s, result), daemon=True)
    receiver.start()
    holder = ctx.Process(target=_holder, args=(endpoint, tokens, SETTLE_S + window_s + 20.0, ready), daemon=True)
    holder.start()
    try:
        return result.get(timeout=SETTLE_S + window_s + 60.0)
    finally:
        for p in (holder, receiver):
            p.terminate()
            p.join(5.0)
        router.close()


def run(options: BenchOptions) -> dict:
    """Receiver CPU with the liveliness subscriber on the receiving session and on its own, interleaved."""
    figures: dict = {"tokens": TOKENS, "samples_per_s": RATE_HZ, "payload_bytes": PAYLOAD_BYTES}
    runs: dict[str, list[dict]] = {"same_session": [], "separate_session": []}
    for _ in range(REPEATS):
        runs["same_session"].append(measure(False))
        runs["separate_session"].append(measure(True))
    for name, results in runs.items():
        figures[f"{name}_cpu_cores"] = round(min(r["cpu_cores"] for r in results), 4)
        figures[f"{name}_received_per_s"] = round(min(r["received_per_s"] for r in results), 1)
        figures[f"{name}_tokens_seen"] = min(r["tokens_seen"] for r in results)
    figures["cpu_ratio_same_to_separate"] = round(figures["same_session_cpu_cores"] /
                                                  max(figures["separate_session_cpu_cores"], 1e-9), 2)
    return figures
