"""`zenflock bench hosts` (root): two network-namespace hosts (deploy/hosts/netns.py), a router on each, linked:
round trips of a share within host a vs from host b to host a through both routers, measured in interleaved blocks
of one run; and how long after host b's link comes back the others see its liveliness token again."""

from __future__ import annotations

import multiprocessing as mp
import os
import secrets
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deploy.bench.dispatch import BenchOptions
from deploy.bench.transport import START_TIMEOUT_S, _Child, interleaved_round_trips
from deploy.bench.transport_paths import share_message
from deploy.hosts.layout import Host
from deploy.hosts.netns import NamespaceNetwork
from deploy.run.processes import ProcessGroup, free_tcp_port
from transport.messages import encode
from transport.session import SessionConfig, open_raw_session

CUTS = 3          # link-down / link-up cycles timed
CUT_S = 3.0       # how long each cut lasts (longer than the 2 s lease: the token is gone by then)
WAIT_S = 15.0     # bound on seeing a token go or come back


@dataclass
class _Token:
    """What a liveliness watcher in the operator's namespace saw last, and when."""

    alive: bool = False
    changed_s: float = 0.0

    def on_sample(self, sample) -> None:
        self.alive, self.changed_s = str(sample.kind).endswith("PUT"), time.monotonic()


def _wait_for(token: _Token, alive: bool, timeout_s: float) -> float | None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if token.alive is alive:
            return token.changed_s
        time.sleep(0.01)
    return None


def bench_hosts(messages: int = 2000, warmup: int = 100, cuts: int = CUTS) -> dict:
    """Round-trip p50/p99 within a host and across two hosts' routers; restore-to-rejoin times over CUTS cuts."""
    size = len(encode(share_message(1)))
    ctx = mp.get_context("spawn")
    token = f"{os.getpid()}-{secrets.token_hex(2)}"
    network = NamespaceNetwork(secrets.token_hex(3), [Host("a", True, ()), Host("b", False, ())])
    logs = tempfile.mkdtemp(prefix="zenflock-bench-hosts-")
    routers = ProcessGroup(Path(logs))  # the routers' output in logs/router-<host>.log
    children: list[_Child] = []
    rejoin_s, gone_s = [], []
    with network as (host_a, host_b):
        port = free_tcp_port()
        public_a = f"tcp/{host_a.address}:{port}"
        local = f"tcp/127.0.0.1:{port}"
        try:
            for host, connect in ((host_a, None), (host_b, public_a)):
                args = ["router", "--listen", f"tcp/{host.address}:{port}", "--listen", local]
                routers.spawn(f"router-{host.name}", args + (["--connect", connect] if connect else []),
                              prefix=("ip", "netns", "exec", host.netns))
            measurers = {}
            for kind, measure_ns in (("within", host_a.netns), ("across", host_b.netns)):
                for role, ns in (("echo", host_a.netns), ("measure", measure_ns)):
                    children.append(_Child(ctx, role, local, f"{token}-{kind}", size, netns=ns))
                    children[-1].call(START_TIMEOUT_S + 10)
                measurers[kind] = children[-1]
            rtts = interleaved_round_trips(measurers, messages, warmup)
            # rejoin: a token declared on host b, watched from the operator's namespace through host a's router
            children.append(_Child(ctx, "alive", local, f"{token}-alive", size, netns=host_b.netns))
            children[-1].call(START_TIMEOUT_S + 10)
            watcher = open_raw_session(SessionConfig(connect=(public_a,)))
            try:
                seen = _Token()
                subscriber = watcher.liveliness().declare_subscriber(f"zf/bench-{token}-alive/agent/*", seen.on_sample,
                                                                     history=True)
                if _wait_for(seen, True, WAIT_S) is None:
                    raise RuntimeError("bench hosts: host b's liveliness token never reached host a")
                for _ in range(cuts):
                    down = time.monotonic()
                    network.set_link(1, up=False)
                    gone = _wait_for(seen, False, WAIT_S)
                    time.sleep(max(0.0, down + CUT_S - time.monotonic()))
                    up = time.monotonic()
                    network.set_link(1, up=True)
                    back = _wait_for(seen, True, WAIT_S)
                    if gone is not None:
                        gone_s.append(gone - down)
                    if back is not None:
                        rejoin_s.append(back - up)
                subscriber.undeclare()
            finally:
                watcher.close()
        finally:
            for child in reversed(children):
                child.close()
            routers.close()  # SIGTERM, SIGKILL after the grace period
    us = {k: np.asarray(v) * 1e6 for k, v in rtts.items()}
    p50 = {k: float(np.percentile(v, 50)) for k, v in us.items()}
    return {
        "within_host_p50_latency_us": p50["within"], "within_host_p99_latency_us": float(np.percentile(us["within"], 99)),
        "across_hosts_p50_latency_us": p50["across"],
        "across_hosts_p99_latency_us": float(np.percentile(us["across"], 99)),
        "across_over_within_p50": p50["across"] / p50["within"] if p50["within"] > 0 else float("inf"),
        "cuts": cuts, "cut_s": CUT_S,
        "seen_gone_after_cut_s_median": float(np.median(gone_s)) if gone_s else None,
        "rejoin_after_restore_s_median": float(np.median(rejoin_s)) if rejoin_s else None,
        "rejoin_after_restore_s_max": float(np.max(rejoin_s)) if rejoin_s else None,
        "rejoins_seen": len(rejoin_s), "messages": messages,
    }


def run(options: BenchOptions) -> dict:
    """`zenflock bench hosts` (root): 2000 round trips per path, 3 link cuts of 3 s (--quick: 500, 1 cut)."""
    from deploy.hosts.netns import netns_available
    from deploy.user_errors import UsageError
    why = netns_available()
    if why:
        raise UsageError(f"bench hosts: {why}")
    return bench_hosts(messages=500, cuts=1) if options.quick else bench_hosts()
