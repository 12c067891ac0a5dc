"""One Zenoh session per process: configuration, publishers, subscribers into inboxes, liveliness."""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass, field

import zenoh

from transport.bridge import Inbox, Received

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass(frozen=True)
class SessionConfig:
    """How a process joins the swarm: `client` of one router (default), `router`, or `peer`.

    Multicast scouting is off: discovery goes through the configured endpoints only.
    `lease_ms` bounds how fast a frozen (SIGSTOP) process is declared dead.
    """

    mode: str = "client"
    connect: tuple[str, ...] = (DEFAULT_ROUTER_ENDPOINT,)
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    lease_ms: int = 2000

    def __post_init__(self) -> None:
        if self.mode not in ("client", "router", "peer"):
            raise ValueError(f"session mode must be client, router or peer: got {self.mode!r}")
        for endpoint in (*self.connect, *self.listen):
            if "/" not in endpoint:
                raise ValueError(f"endpoint must look like tcp/127.0.0.1:7447: got {endpoint!r}")
        if self.lease_ms < 100:
            raise ValueError(f"lease_ms must be >= 100: got {self.lease_ms}")

    def to_zenoh(self) -> zenoh.Config:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        conf.insert_json5("transport/link/tx/lease", json.dumps(self.lease_ms))
        if self.mode == "client":
            # keep retrying the router instead of failing when it is a little late to start
            conf.insert_json5("connect/timeout_ms", json.dumps(10_000))
        return conf


def open_raw_session(config: SessionConfig) -> zenoh.Session:
    """A bare zenoh session (for the router and the raw baseline of `bench transport`)."""
    return zenoh.open(config.to_zenoh())


@dataclass
class _Owned:
    handles: list = field(default_factory=list)


class Publisher:
    """A declared publisher on one key: `put(bytes)` never blocks (congestion control DROP)."""

    def __init__(self, handle: zenoh.Publisher, key: str) -> None:
        self._handle = handle
        self.key = key
        self.sent = 0

    def put(self, payload: bytes) -> None:
        self._handle.put(payload)
        self.sent += 1


class Transport:
    """The process's one Zenoh session; every declaration it makes is undeclared by `close()`.

    Create it inside the running event loop: subscribers deliver into `Inbox`es bound to that loop.
    """

    def __init__(self, config: SessionConfig, loop: asyncio.AbstractEventLoop | None = None) -> None:
        self.config = config
        self._loop = loop or asyncio.get_running_loop()
        self._session = zenoh.open(config.to_zenoh())
        self._owned = _Owned()
        self._closed = False

    def publisher(self, key: str, *, reliable_block: bool = False) -> Publisher:
        congestion = zenoh.CongestionControl.BLOCK if reliable_block else zenoh.CongestionControl.DROP
        handle = self._session.declare_publisher(key, congestion_control=congestion)
        self._owned.handles.append(handle)
        return Publisher(handle, key)

    def put(self, key: str, payload: bytes) -> None:
        self._session.put(key, payload)

    def inbox(self, maxlen: int = 256, wakeup: asyncio.Event | None = None, notify: bool = True) -> Inbox:
        """A new Inbox bound to this transport's loop (to pass to several `subscribe` calls)."""
        return Inbox(self._loop, maxlen, wakeup, notify)

    def subscribe(self, key_expr: str, *, maxlen: int = 256, inbox: Inbox | None = None) -> Inbox:
        """Samples on `key_expr` go into an Inbox (a new one, or `inbox` to share one across keys)."""
        box = inbox if inbox is not None else Inbox(self._loop, maxlen)
        push, monotonic = box.push, time.monotonic

        if "*" in key_expr:
            def on_sample(sample: zenoh.Sample) -> None:
                push(Received(str(sample.key_expr), sample.payload.to_bytes(), monotonic()))
        else:  # an exact key: every sample carries it, no need to format it per sample
            def on_sample(sample: zenoh.Sample) -> None:
                push(Received(key_expr, sample.payload.to_bytes(), monotonic()))

        self._owned.handles.append(self._session.declare_subscriber(key_expr, on_sample))
        return box

    def liveliness_token(self, key: str) -> None:
        """Hold a liveliness token on `key` until close() (or the process dies)."""
        self._owned.handles.append(self._session.liveliness().declare_token(key))

    def watch_liveliness(self, key_expr: str, *, maxlen: int = 1024, inbox: Inbox | None = None) -> Inbox:
        """Token appearances (kind 'put') and disappearances ('delete') on `key_expr`, current ones included."""
        box = inbox if inbox is not None else Inbox(self._loop, maxlen)

        def on_sample(sample: zenoh.Sample) -> None:
            kind = "delete" if sample.kind == zenoh.SampleKind.DELETE else "put"
            box.push(Received(str(sample.key_expr), b"", time.monotonic(), kind))

        self._owned.handles.append(
            self._session.liveliness().declare_subscriber(key_expr, on_sample, history=True)
        )
        return box

    def close(self) -> None:
        """Undeclare everything and close the session; safe to call twice, never raises."""
        if self._closed:
            return
        self._closed = True
        for handle in reversed(self._owned.handles):
            try:
                handle.undeclare()
            except Exception:  # noqa: BLE001 - a dead router must not stop shutdown
                pass
        self._owned.handles.clear()
        try:
            self._session.close()
        except Exception:  # noqa: BLE001
            pass

    def __enter__(self) -> "Transport":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
