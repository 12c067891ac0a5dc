"""`bench transport`: round-trip latency and one-way throughput of share-sized messages, zenflock path vs raw zenoh."""

from __future__ import annotations

import asyncio
import math
import multiprocessing as mp
import os
import time
from dataclasses import dataclass

import numpy as np

from deploy.processes import free_tcp_port
from transport.bridge import Inbox
from transport.faults import FaultLayer, Impairment
from transport.keys import Keys
from transport.messages import DecodeError, RejectedMessage, SharedBearing, ShareMsg, decode, encode
from transport.router import router_config
from transport.session import SessionConfig, Transport, open_raw_session

PATHS = ("zenflock", "raw")
LATENCY_BLOCKS = 10         # per path, interleaved zenflock, raw, zenflock, raw, ...
THROUGHPUT_BLOCKS = 3       # per path, interleaved the same way
PONG_TIMEOUT_S = 2.0        # one round trip longer than this is an error, not a sample
START_TIMEOUT_S = 20.0      # child processes up, sessions open, subscriptions routed
REPLY_MARGIN_S = 10.0       # beyond the expected duration of a command
SETTLE_S = 0.3              # after a throughput burst, let queued messages reach the receiver
QUIET_S = 0.1               # ... and then until none has arrived for this long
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


# ---------------------------------------------------------------- the two bridges, one per path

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


class RawPath:
    """The baseline: a bare zenoh session, callback -> loop.call_soon_threadsafe -> bounded asyncio.Queue, raw bytes.

    Publishers use zenoh's default congestion control, which is DROP (as Transport's publishers).
    """

    def __init__(self, session, keys: BenchKeys, me: int, loop: asyncio.AbstractEventLoop, maxlen: int = 256) -> None:
        self._handles = []
        self.dropped = 0
        self.queue: asyncio.Queue[bytes] = asyncio.Queue(maxlen)
        self.stream_queue: asyncio.Queue[bytes] = asyncio.Queue(maxlen)

        def bridge(queue: asyncio.Queue):
            def put(payload: bytes) -> None:
                try:
                    queue.put_nowait(payload)
                except asyncio.QueueFull:
                    self.dropped += 1

            def on_sample(sample) -> None:  # a zenoh thread
                loop.call_soon_threadsafe(put, sample.payload.to_bytes())
            return on_sample

        def publisher(key: str):
            handle = session.declare_publisher(key)
            self._handles.append(handle)
            return handle

        self.pub_ping = publisher(keys.ping) if me == MEASURER_ID else None
        self.pub_pong = publisher(keys.pong) if me == ECHO_ID else None
        self.pub_stream = publisher(keys.stream) if me == MEASURER_ID else None
        self._handles.append(session.declare_subscriber(keys.pong if me == MEASURER_ID else keys.ping,
                                                        bridge(self.queue)))
        if me == ECHO_ID:
            self._handles.append(session.declare_subscriber(keys.stream, bridge(self.stream_queue)))

    @staticmethod
    async def _get(queue: asyncio.Queue, timeout_s: float) -> bytes | None:
        try:
            return queue.get_nowait()
        except asyncio.QueueEmpty:
            pass
        try:
            return await asyncio.wait_for(queue.get(), timeout_s)
        except TimeoutError:
            return None

    async def ping(self, seq: int, payload: bytes, timeout_s: float) -> bool:
        self.pub_ping.put(payload)
        deadline = time.monotonic() + timeout_s
        while True:
            reply = await self._get(self.queue, max(0.0, deadline - time.monotonic()))
            if reply is not None and reply[:8] == payload[:8]:
                return True
            if time.monotonic() >= deadline:
                return False

    async def echo_forever(self) -> None:
        while True:
            payload = await self._get(self.queue, 1.0)
            if payload is not None:
                self.pub_pong.put(payload)

    async def receive_stream(self, timeout_s: float) -> int:
        return 0 if await self._get(self.stream_queue, timeout_s) is None else 1

    def send_stream(self, seq: int, payload: bytes) -> None:
        self.pub_stream.put(payload)

    def close(self) -> None:
        for handle in reversed(self._handles):
            try:
                handle.undeclare()
            except Exception:  # noqa: BLE001 - shutdown goes on
                pass


def raw_payload(seq: int, size: int) -> bytes:
    """`size` raw bytes whose first 8 carry `seq` (to match a pong to its ping)."""
    return seq.to_bytes(8, "little") + bytes(size - 8)


# ---------------------------------------------------------------- child processes

class _Commands:
    """Commands from the parent over a Pipe, read on the loop (add_reader: no thread, no unbounded block)."""

    def __init__(self, conn, loop: asyncio.AbstractEventLoop) -> None:
        self._conn = conn
        self._queue: asyncio.Queue = asyncio.Queue()
        loop.add_reader(conn.fileno(), self._readable)
        self._loop = loop

    def _readable(self) -> None:
        try:
            self._queue.put_nowait(self._conn.recv())
        except (EOFError, OSError):  # the parent is gone
            self._loop.remove_reader(self._conn.fileno())
            self._queue.put_nowait(("stop",))

    async def next(self) -> tuple:
        return await self._queue.get()

    def reply(self, *value) -> None:
        self._conn.send(value)


async def _open_paths(endpoint: str, token: str, me: int):
    loop = asyncio.get_running_loop()
    config = SessionConfig(connect=(endpoint,))
    transport = Transport(config, loop)
    raw_session = open_raw_session(config)
    zf = ZenflockPath(transport, BenchKeys.of(token, "zenflock"), me, ECHO_ID if me == MEASURER_ID else MEASURER_ID)
    raw = RawPath(raw_session, BenchKeys.of(token, "raw"), me, loop)
    return transport, raw_session, {"zenflock": zf, "raw": raw}


def _close_paths(transport: Transport, raw_session, paths: dict) -> None:
    paths["raw"].close()
    try:
        raw_session.close()
    except Exception:  # noqa: BLE001
        pass
    transport.close()


async def _echo(conn, endpoint: str, token: str) -> None:
    """Echo pings back on both paths; count one-way stream messages on request."""
    loop = asyncio.get_running_loop()
    commands = _Commands(conn, loop)
    transport, raw_session, paths = await _open_paths(endpoint, token, ECHO_ID)
    tasks = [asyncio.create_task(p.echo_forever()) for p in paths.values()]
    counter: asyncio.Task | None = None
    count = StreamCount()
    try:
        commands.reply("ready")
        while True:
            command = await commands.next()
            if command[0] == "stop":
                break
            if command[0] == "count":      # start counting the stream of a path
                count = StreamCount()
                counter = asyncio.create_task(count.run(paths[command[1]]))
                commands.reply("counting")
            elif command[0] == "counted":  # stop counting: (messages after the first batch, seconds)
                await count.quiet(QUIET_S, REPLY_MARGIN_S / 2)  # the next block starts on an idle receiver
                counter.cancel()
                try:
                    await counter
                except asyncio.CancelledError:
                    pass
                commands.reply(count.messages, count.seconds)
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        _close_paths(transport, raw_session, paths)


class StreamCount:
    """Messages delivered through a path's stream, counted from the first delivery to the last.

    The first batch starts the clock and is not counted, so messages / seconds is a rate.
    """

    def __init__(self) -> None:
        self.messages = 0
        self.seconds = 0.0
        self._first_s: float | None = None
        self._last_s = time.perf_counter()

    async def quiet(self, quiet_s: float, timeout_s: float) -> None:
        """Return once nothing has been delivered for `quiet_s` (or after `timeout_s`)."""
        deadline = time.perf_counter() + timeout_s
        while time.perf_counter() - self._last_s < quiet_s and time.perf_counter() < deadline:
            await asyncio.sleep(quiet_s / 2)

    async def run(self, path) -> None:
        while True:
            got = await path.receive_stream(1.0)
            if not got:
                continue
            now = self._last_s = time.perf_counter()
            if self._first_s is None:
                self._first_s = now
            else:
                self.messages += got
                self.seconds = now - self._first_s


async def _measure(conn, endpoint: str, token: str, size: int) -> None:
    """Ping-pong and stream on request: ('ping', path, n) -> RTTs in s; ('stream', path, s) -> messages sent."""
    commands = _Commands(conn, asyncio.get_running_loop())
    transport, raw_session, paths = await _open_paths(endpoint, token, MEASURER_ID)
    try:
        commands.reply("ready")
        while True:
            command = await commands.next()
            if command[0] == "stop":
                break
            kind, name, amount = command
            path = paths[name]
            make = share_message if name == "zenflock" else (lambda seq: raw_payload(seq, size))
            if kind == "connect":   # until the echo answers: subscriptions are routed both ways
                commands.reply(await _connect(path, make, amount))
            elif kind == "ping":
                commands.reply(await _ping_block(path, make, amount))
            elif kind == "stream":
                commands.reply(_stream_block(path, make, amount))
    finally:
        _close_paths(transport, raw_session, paths)


_seq = 0


def _next_seq() -> int:
    global _seq
    _seq += 1
    return _seq


async def _connect(path, make, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        seq = _next_seq()
        if await path.ping(seq, make(seq), 0.1):
            return True
    return False


async def _ping_block(path, make, n: int) -> list[float] | str:
    rtts = []
    for _ in range(n):
        seq = _next_seq()
        message = make(seq)
        start = time.perf_counter()
        if not await path.ping(seq, message, PONG_TIMEOUT_S):
            return f"no pong for ping {seq} within {PONG_TIMEOUT_S} s"
        rtts.append(time.perf_counter() - start)
    return rtts


def _stream_block(path, make, seconds: float) -> int:
    """Publish as fast as possible for `seconds` (publishers drop under congestion rather than block)."""
    message = make(0)
    sent = 0
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        for _ in range(64):
            path.send_stream(sent, message)
            sent += 1
    return sent


def _serve_router(conn, endpoint: str) -> None:
    """The router until told to stop or the parent is gone (its end of the pipe closes): no orphan router."""
    session = open_raw_session(router_config([endpoint]))
    try:
        conn.send(("ready",))
        while True:
            try:
                if conn.poll(0.5) and conn.recv()[0] == "stop":
                    break
            except (EOFError, OSError):
                break
    finally:
        session.close()


def _child_main(role: str, conn, endpoint: str, token: str, size: int) -> None:
    """Entry point of a spawned process (sessions are opened here, never in the parent)."""
    if role == "router":
        _serve_router(conn, endpoint)
    elif role == "echo":
        asyncio.run(_echo(conn, endpoint, token))
    else:
        asyncio.run(_measure(conn, endpoint, token, size))


# ---------------------------------------------------------------- the parent: router, children, schedule

class _Child:
    def __init__(self, ctx, role: str, endpoint: str, token: str, size: int) -> None:
        self.role = role
        self.conn, child_conn = ctx.Pipe()
        self.process = ctx.Process(target=_child_main, args=(role, child_conn, endpoint, token, size),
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
            raise RuntimeError(f"bench transport: {self.role} process died (exit code {self.process.exitcode})") from None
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
