"""A Zenoh router as a Python session in router mode (zenohd is not on PyPI)."""

from __future__ import annotations

import json
import signal
import threading

from transport.security import TlsIdentity
from transport.session import SessionConfig, open_raw_session


def router_config(listen: list[str], connect: list[str] | None = None, tls: TlsIdentity | None = None,
                  access_control: dict | None = None) -> SessionConfig:
    """Router listening on `listen`, linked to other hosts' routers on `connect`; with `tls`, TLS links only and
    mutual authentication, and `access_control` (transport.security) enforced on every message."""
    if not listen:
        raise ValueError("a router needs at least one --listen endpoint, e.g. tcp/127.0.0.1:7447")
    if tls is not None and any(not e.startswith("tls/") for e in (*listen, *(connect or ()))):
        raise ValueError("a secure router listens and connects on tls/ endpoints only, e.g. tls/127.0.0.1:7447")
    return SessionConfig(mode="router", listen=tuple(listen), connect=tuple(connect or ()), tls=tls,
                         access_control_json=json.dumps(access_control) if access_control else "")


def serve_router(listen: list[str], connect: list[str] | None = None, *, ready: threading.Event | None = None,
                 stop: threading.Event | None = None, tls: TlsIdentity | None = None,
                 access_control: dict | None = None) -> None:
    """Run a router until SIGINT/SIGTERM (or `stop` is set); closes the session on the way out."""
    session = open_raw_session(router_config(listen, connect, tls, access_control))
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    if ready is not None:
        ready.set()
    try:
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
