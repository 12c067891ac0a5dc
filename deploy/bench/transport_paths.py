"""The two measured paths of `bench transport` (zenflock's transport/ vs raw zenoh) and their share-sized payloads."""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass

from transport.bridge import Inbox
from transport.faults import FaultLayer, Impairment
from transport.keys import Keys
from transport.messages import DecodeError, RejectedMessage, SharedBearing, ShareMsg, decode, encode
from transport.raw_baseline import RawPath
from transport.security import OPERATOR_CN, TlsIdentity
from transport.session import SessionConfig, Transport

MEASURER_ID, ECHO_ID = 0, 1  # agent ids of the two clients (the fault layers' src/dst)


def share_message(seq: int = 0) -> ShareMsg:
    """A share-sized message: a ShareMsg with 4 SharedBearing entries."""
    bearings = [SharedBearing(neighbour=j, bearing_world=(0.6, -0.48, 0.64), range_m=3.25 + j)
                for j in range(1, 5)]
    return ShareMsg(agent=MEASURER_ID, step=seq, seq=seq, time_s=0.01 * seq, bearings=bearings,
                    velocity_world_mps=(0.12, -0.05, 0.0))


@dataclass(frozen=True)
class BenchKeys:
    """Ping, pong and one-way stream keys of one path (a swarm name of its own, so paths never cross)."""

    ping: str
    pong: str
    stream: str

    @classmethod
    def of(cls, token: str, path: str) -> "BenchKeys":
        keys, stream = Keys(f"bench-{token}-{path}"), Keys(f"bench-{token}-{path}-stream")
        return cls(keys.agent_share(MEASURER_ID), keys.agent_share(ECHO_ID), stream.agent_share(MEASURER_ID))


class ZenflockPath:
    """transport/ as an agent uses it: Transport + Inbox, msgpack codec with validation, a clean FaultLayer."""

    def __init__(self, transport: Transport, keys: BenchKeys, me: int, peer: int) -> None:
        self.faults = FaultLayer(dst=me, default=Impairment())
        self.peer = peer
        self.pub_ping = transport.publisher(keys.ping) if me == MEASURER_ID else None
        self.pub_pong = transport.publisher(keys.pong) if me == ECHO_ID else None
        self.pub_stream = transport.publisher(keys.stream) if me == MEASURER_ID else None
        self.inbox = transport.subscribe(keys.pong if me == MEASURER_ID else keys.ping)
        self.stream_inbox: Inbox | None = transport.subscribe(keys.stream) if me == ECHO_ID else None

    def _receive(self, items: list) -> list[ShareMsg]:
        now = time.monotonic()
        for item in items:
            try:
                self.faults.offer(self.peer, decode(item.payload, ShareMsg), now)
            except (DecodeError, RejectedMessage):
                continue
        return self.faults.release(now)

    async def receive(self, timeout_s: float) -> list[ShareMsg]:
        return self._receive(await self.inbox.wait(timeout_s))

    async def receive_stream(self, timeout_s: float) -> int:
        return len(self._receive(await self.stream_inbox.wait(timeout_s)))

    async def ping(self, seq: int, message: ShareMsg, timeout_s: float) -> bool:
        """Publish `message` (whose seq is `seq`) and wait for its echo; False on timeout."""
        self.pub_ping.put(encode(message))
        deadline = time.monotonic() + timeout_s
        while True:
            for reply in await self.receive(max(0.0, deadline - time.monotonic())):
                if reply.seq == seq:
                    return True
            if time.monotonic() >= deadline:
                return False

    async def echo_forever(self) -> None:
        while True:
            for message in await self.receive(1.0):
                self.pub_pong.put(encode(message))

    def send_stream(self, seq: int, message: ShareMsg) -> None:
        self.pub_stream.put(encode(message))


def raw_payload(seq: int, size: int) -> bytes:
    """`size` raw bytes whose first 8 carry `seq` (to match a pong to its ping)."""
    return seq.to_bytes(8, "little") + bytes(size - 8)


async def open_paths(endpoint: str, token: str, me: int, keys_dir: str | None = None):
    """This client's Transport and both paths, keyed by name; close them with close_paths. With `keys_dir` (a
    `zenflock keys` folder), a secure client: TLS with the operator's certificate."""
    loop = asyncio.get_running_loop()
    tls = TlsIdentity.in_folder(keys_dir, OPERATOR_CN) if keys_dir else None
    config = SessionConfig(connect=(endpoint,), tls=tls)
    transport = Transport(config, loop)
    zf = ZenflockPath(transport, BenchKeys.of(token, "zenflock"), me, ECHO_ID if me == MEASURER_ID else MEASURER_ID)
    raw = RawPath(config, BenchKeys.of(token, "raw"), measurer=me == MEASURER_ID, loop=loop)
    return transport, {"zenflock": zf, "raw": raw}


def close_paths(transport: Transport, paths: dict) -> None:
    paths["raw"].close()
    transport.close()
