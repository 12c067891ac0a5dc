"""The child processes of `bench transport`: router, echo and measurer, each driven by commands over a Pipe."""

from __future__ import annotations

import asyncio
import time

from deploy.bench.transport_paths import ECHO_ID, MEASURER_ID, close_paths, open_paths, raw_payload, share_message
from transport.router import router_config
from transport.session import SessionConfig, open_raw_session

PONG_TIMEOUT_S = 2.0        # one round trip longer than this is an error, not a sample
REPLY_MARGIN_S = 10.0       # beyond the expected duration of a command
QUIET_S = 0.1               # after a throughput burst, until no message has arrived for this long


class CommandPipe:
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


async def _echo(conn, endpoint: str, token: str, keys_dir: str | None = None) -> None:
    """Echo pings back on both paths; count one-way stream messages on request."""
    loop = asyncio.get_running_loop()
    commands = CommandPipe(conn, loop)
    transport, paths = await open_paths(endpoint, token, ECHO_ID, keys_dir)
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
        close_paths(transport, paths)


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


async def _measure(conn, endpoint: str, token: str, size: int, keys_dir: str | None = None) -> None:
    """Ping-pong and stream on request: ('ping', path, n) -> RTTs in s; ('stream', path, s) -> messages sent."""
    commands = CommandPipe(conn, asyncio.get_running_loop())
    transport, paths = await open_paths(endpoint, token, MEASURER_ID, keys_dir)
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
        close_paths(transport, paths)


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


def bench_access_control(agents: int = 100) -> dict:
    """A secure router's access control as a 100-agent run has it (transport.security), plus the bench's own keys
    for the operator certificate both clients hold: every message is checked against a run-sized rule set."""
    from transport.keys import Keys
    from transport.security import access_control
    acl = access_control(Keys("bench-acl"), [(i, i) for i in range(agents)])
    acl["rules"].append({"id": "bench", "permission": "allow", "flows": ["ingress", "egress"],
                         "messages": ["put", "declare_subscriber"], "key_exprs": ["zf/**"]})
    next(p for p in acl["policies"] if p["subjects"] == ["operator"])["rules"].append("bench")
    return acl


def _serve_router(conn, endpoint: str, keys_dir: str | None = None) -> None:
    """The router until told to stop or the parent is gone (its end of the pipe closes): no orphan router."""
    if keys_dir:
        from transport.security import TlsIdentity, router_cn
        config = router_config([endpoint], tls=TlsIdentity.in_folder(keys_dir, router_cn("main")),
                               access_control=bench_access_control())
    else:
        config = router_config([endpoint])
    session = open_raw_session(config)
    try:
        conn.send(("ready",))
        _wait_for_stop(conn)
    finally:
        session.close()


def _wait_for_stop(conn) -> None:
    """Until the parent says stop, or is gone (its end of the pipe closes): no orphan child."""
    while True:
        try:
            if conn.poll(0.5) and conn.recv()[0] == "stop":
                return
        except (EOFError, OSError):
            return


def enter_network_namespace(name: str) -> None:
    """Move this (still single-threaded) process into the named network namespace (`ip netns`), as
    `ip netns exec` does: setns(2) on /run/netns/<name>."""
    import ctypes
    import os
    clone_newnet = 0x40000000
    fd = os.open(f"/run/netns/{name}", os.O_RDONLY)
    try:
        if ctypes.CDLL(None, use_errno=True).setns(fd, clone_newnet) != 0:
            raise OSError(ctypes.get_errno(), f"setns into network namespace {name}")
    finally:
        os.close(fd)


def _stay_alive(conn, endpoint: str, token: str) -> None:
    """A liveliness token (what an agent declares) until told to stop: `bench hosts` times its rejoin."""
    session = open_raw_session(SessionConfig(connect=(endpoint,)))
    try:
        token_handle = session.liveliness().declare_token(f"zf/bench-{token}/agent/0")
        conn.send(("ready",))
        _wait_for_stop(conn)
        token_handle.undeclare()
    finally:
        session.close()


def child_main(role: str, conn, endpoint: str, token: str, size: int, keys_dir: str | None = None,
               netns: str | None = None) -> None:
    """Entry point of a spawned process (sessions are opened here, never in the parent); `keys_dir`: secure;
    `netns`: the process moves into that network namespace first (`bench hosts`)."""
    if netns:
        enter_network_namespace(netns)
    if role == "alive":
        _stay_alive(conn, endpoint, token)
    elif role == "router":
        _serve_router(conn, endpoint, keys_dir)
    elif role == "echo":
        asyncio.run(_echo(conn, endpoint, token, keys_dir))
    else:
        asyncio.run(_measure(conn, endpoint, token, size, keys_dir))
