"""A process's start: SIGTERM and SIGINT ask its loop to stop, and what start-up built is kept out of the collector."""

from __future__ import annotations

import asyncio
import gc
import signal
from collections.abc import Callable

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


def on_stop_signals(stop: Callable[[], None], loop: asyncio.AbstractEventLoop | None = None) -> None:
    """SIGTERM and SIGINT call `stop()` on the loop (not in a signal frame). Off the main thread, where asyncio
    cannot install handlers, this does nothing: the owner stops the process some other way."""
    loop = loop or asyncio.get_running_loop()
    for sig in STOP_SIGNALS:
        try:
            loop.add_signal_handler(sig, stop)
        except (NotImplementedError, RuntimeError, ValueError):  # not the main thread
            pass


def process_started(stop: Callable[[], None], loop: asyncio.AbstractEventLoop | None = None) -> None:
    """Start-up is done: stop on SIGTERM/SIGINT, and freeze what start-up built (modules, scenario, sessions).

    Those objects live as long as the process, so the cyclic collector need not walk them again at each full
    collection; in a 500-agent process that walk cost more than the agents' loop itself.
    """
    on_stop_signals(stop, loop)
    gc.collect()
    gc.freeze()
