"""One Zenoh session per process: configuration, publishers, subscribers into inboxes, liveliness."""

from __future__ import annotations

import asyncio
import json
import os
import threading
import time
from dataclasses import dataclass, field

import zenoh

from transport.bridge import Inbox, Received
from transport.polled import RING_CAPACITY, PolledSubscription
from transport.security import TlsIdentity

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"


CONNECT_RETRY_INIT_MS = 250
CONNECT_RETRY_MAX_MS = 1000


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
    tls: TlsIdentity | None = None  # a secure swarm: TLS links only, mutual authentication with this certificate
    access_control_json: str = ""   # a secure swarm's router: its `access_control` block (transport.security)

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
        # a lost link is retried every CONNECT_RETRY_MAX_MS at most (Zenoh's default backs off to 4 s: a host whose
        # link came back after a 4 s cut rejoined 3.0 s after the restore, measured in tests/deploy/hosts/test_netns_hosts.py)
        conf.insert_json5("connect/retry", json.dumps({"period_init_ms": CONNECT_RETRY_INIT_MS,
                                                       "period_max_ms": CONNECT_RETRY_MAX_MS,
                                                       "period_increase_factor": 2}))
        if self.mode == "client":
            # keep retrying the router instead of failing when it is a little late to start
            conf.insert_json5("connect/timeout_ms", json.dumps(10_000))
        if self.tls is not None:
            for path, value in self.tls.zenoh_settings(listening=bool(self.listen)).items():
                conf.insert_json5(path, json.dumps(value))
        if self.access_control_json:
            conf.insert_json5("access_control", self.access_control_json)
        return conf


def router_answers(endpoint: str, timeout_s: float = 3.0, tls: TlsIdentity | None = None) -> bool:
    """Whether a Zenoh router at `endpoint` takes a client session within timeout_s (one is opened and closed)."""
    conf = SessionConfig(connect=(endpoint,), tls=tls).to_zenoh()
    conf.insert_json5("connect/timeout_ms", json.dumps(int(timeout_s * 1000)))
    try:
        session = zenoh.open(conf)
    except zenoh.ZError:
        return False
    session.close()
    return True


# Zenoh's runtimes (rx, tx, net, accept) handed over to one application thread: a 20 Hz client has too
# little traffic to keep six threads busy, and every hand-off between them is a wake-up and a context switch
COMPACT_RUNTIME = ("(app: (worker_threads: 1), net: (handover: app), rx: (handover: app), "
                   "tx: (handover: app), acc: (handover: app))")


def use_compact_runtime() -> None:
    """Run this process's Zenoh on one thread, unless ZENOH_RUNTIME says otherwise.

    For a light client (an agent process). Call before the process opens its first session: Zenoh reads
    the setting once, when its runtime starts.
    """
    os.environ.setdefault("ZENOH_RUNTIME", COMPACT_RUNTIME)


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

    def __init__(self, config: SessionConfig, loop: asyncio.AbstractEventLoop | None = None, *,
                 separate_liveliness: bool = False) -> None:
        """`separate_liveliness`: watch liveliness through a second session of the same config. For a process that
        takes in many samples while it watches many tokens (the supervisor: 500 robots' statuses, 1,000 a second):
        with a liveliness subscriber on the session that receives them, Zenoh 1.10 matches every arriving sample
        against the token resources too, and receiving cost 0.08 of a core instead of 0.01 (measured: 500 tokens,
        1,000 samples/s of 450 B, one polled subscriber)."""
        self.config = config
        self._loop = loop or asyncio.get_running_loop()
        self._session = zenoh.open(config.to_zenoh())
        self._separate_liveliness = separate_liveliness
        self._liveliness_session: zenoh.Session | None = None
        self._owned = _Owned()
        self._closed = False
        self._fanouts: dict[str, list[Inbox]] = {}
        self._polled: dict[str, PolledSubscription] = {}
        self._liveliness: dict[str, tuple[list[Inbox], set[str]]] = {}
        self._liveliness_lock = threading.Lock()
        self._tokens: dict[str, object] = {}  # liveliness key -> its token, for drop_liveliness_token

    def publisher(self, key: str, *, reliable_block: bool = False) -> Publisher:
        congestion = zenoh.CongestionControl.BLOCK if reliable_block else zenoh.CongestionControl.DROP
        handle = self._session.declare_publisher(key, congestion_control=congestion)
        self._owned.handles.append(handle)
        return Publisher(handle, key)

    def put(self, key: str, payload: bytes) -> None:
        self._session.put(key, payload)

    def _inbox(self, maxlen: int, wakeup: asyncio.Event | None, polled: bool, given: Inbox | None,
               key_expr: str) -> Inbox:
        if given is None:
            return Inbox(self._loop, maxlen, wakeup, polled=polled)
        if given.polled != polled:
            wanted, got = ("poll", "woken") if polled else ("subscribe", "polled")
            raise ValueError(f"{wanted}({key_expr!r}): the inbox given is {got}; "
                             f"an inbox takes samples in one mode only")
        return given

    def subscribe(self, key_expr: str, *, maxlen: int = 256, wakeup: asyncio.Event | None = None,
                  inbox: Inbox | None = None) -> Inbox:
        """Samples on `key_expr` go into a woken Inbox: each arrival wakes the loop (and sets `wakeup`).

        Pass the `inbox` an earlier call returned to gather several keys in one. Inboxes of one process that
        subscribe the same key expression share one Zenoh subscriber (each one with a Python callback costs a thread).
        """
        box = self._inbox(maxlen, wakeup, False, inbox, key_expr)
        fan = self._fanouts.get(key_expr)
        if fan is None:
            fan = self._fanouts[key_expr] = []
            self._declare(key_expr, lambda key, payload, t: [b.push(Received(key, payload, t)) for b in fan],
                          exact=key_expr)
        fan.append(box)
        return box

    def poll(self, key_expr: str, *, maxlen: int = 256, inbox: Inbox | None = None) -> Inbox:
        """Samples on `key_expr` wait in a Zenoh ring until the returned polled Inbox is drained: no callback
        thread, no wake-up; for a reader on its own clock. Inboxes of one process polling one key share its ring.
        (Many agents of one process share batch keys instead of subscribing per neighbour: agent/shares.py.)
        """
        box = self._inbox(maxlen, None, True, inbox, key_expr)
        source = self._polled.get(key_expr)
        if source is None:
            # a small inbox (camera frames: 2) gets a small ring, so a stalled reader holds little in Zenoh;
            # a large one (the world's commands from every vehicle) a ring as large as itself
            capacity = min(max(RING_CAPACITY, box.maxlen), max(2 * box.maxlen, 4))
            handle = self._session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(capacity))
            self._owned.handles.append(handle)
            source = self._polled[key_expr] = PolledSubscription(handle, key_expr, capacity)
        if box not in source.inboxes:
            source.inboxes.append(box)
        box.add_source(source)
        return box

    def _declare(self, key_expr: str, deliver, exact: str | None) -> None:
        monotonic = time.monotonic
        if exact is not None and "*" not in exact:  # every sample carries this key: no need to format it
            def on_sample(sample: zenoh.Sample) -> None:
                deliver(exact, sample.payload.to_bytes(), monotonic())
        else:
            def on_sample(sample: zenoh.Sample) -> None:
                deliver(str(sample.key_expr), sample.payload.to_bytes(), monotonic())
        self._owned.handles.append(self._session.declare_subscriber(key_expr, on_sample))

    def liveliness_token(self, key: str) -> None:
        """Hold a liveliness token on `key` until close(), drop_liveliness_token(key) or the process dies."""
        handle = self._session.liveliness().declare_token(key)
        self._owned.handles.append(handle)
        self._tokens[key] = handle

    def drop_liveliness_token(self, key: str) -> None:
        """Undeclare the token on `key` (one agent of a process killed: watchers see it go); no-op without one."""
        handle = self._tokens.pop(key, None)
        if handle is None:
            return
        self._owned.handles.remove(handle)
        handle.undeclare()

    def watch_liveliness(self, key_expr: str, *, maxlen: int = 1024, wakeup: asyncio.Event | None = None,
                         inbox: Inbox | None = None) -> Inbox:
        """Token appearances (kind 'put') and disappearances ('delete') on `key_expr`, current ones included, into a
        woken Inbox. Watchers of the same key expression share one subscriber; a late watcher is told the tokens
        alive now, as Zenoh's history would."""
        return self._liveliness_into(key_expr, self._inbox(maxlen, wakeup, False, inbox, key_expr))

    def poll_liveliness(self, key_expr: str, *, maxlen: int = 1024, inbox: Inbox | None = None) -> Inbox:
        """`watch_liveliness` into a polled Inbox: changes wait there, waking nobody, until drained."""
        return self._liveliness_into(key_expr, self._inbox(maxlen, None, True, inbox, key_expr))

    def _liveliness_into(self, key_expr: str, box: Inbox) -> Inbox:
        watch = self._liveliness.get(key_expr)
        if watch is None:
            watch = self._liveliness[key_expr] = ([], set())
            boxes, alive = watch

            def on_sample(sample: zenoh.Sample) -> None:
                key = str(sample.key_expr)
                kind = "delete" if sample.kind == zenoh.SampleKind.DELETE else "put"
                with self._liveliness_lock:
                    (alive.discard if kind == "delete" else alive.add)(key)
                    for b in boxes:
                        b.push(Received(key, b"", time.monotonic(), kind))

            self._owned.handles.append(
                self._watching_session().liveliness().declare_subscriber(key_expr, on_sample, history=True))
        boxes, alive = watch
        with self._liveliness_lock:
            for key in sorted(alive):
                box.push(Received(key, b"", time.monotonic(), "put"))
            boxes.append(box)
        return box

    def _watching_session(self) -> zenoh.Session:
        """The session liveliness subscribers are declared on (see `separate_liveliness`)."""
        if not self._separate_liveliness:
            return self._session
        if self._liveliness_session is None:
            self._liveliness_session = zenoh.open(self.config.to_zenoh())
        return self._liveliness_session

    def close(self) -> None:
        """Undeclare everything and close the session(s); safe to call twice, never raises."""
        if self._closed:
            return
        self._closed = True
        for handle in reversed(self._owned.handles):
            try:
                handle.undeclare()
            except Exception:  # noqa: BLE001 - a dead router must not stop shutdown
                pass
        self._owned.handles.clear()
        for session in (self._session, self._liveliness_session):
            try:
                if session is not None:
                    session.close()
            except Exception:  # noqa: BLE001
                pass

    def __enter__(self) -> "Transport":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
