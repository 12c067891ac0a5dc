"""A Zenoh router as a Python session in router mode (zenohd is not on PyPI)."""

from __future__ import annotations

import signal
import threading

from transport.session import SessionConfig, open_raw_session


def router_config(listen: list[str], connect: list[str] | None = None) -> SessionConfig:
    """Router listening on `listen`, linked to other hosts' routers on `connect`."""
    if not listen:
        raise ValueError("a router needs at least one --listen endpoint, e.g. tcp/127.0.0.1:7447")
    return SessionConfig(mode="router", listen=tuple(listen), connect=tuple(connect or ()))


def serve_router(listen: list[str], connect: list[str] | None = None, *, ready: threading.Event | None = None,
                 stop: threading.Event | None = None) -> None:
    """Run a router until SIGINT/SIGTERM (or `stop` is set); closes the session on the way out."""
    session = open_raw_session(router_config(listen, connect))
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
