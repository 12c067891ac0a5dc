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


# lockstep: the young generation is collected after this many net new objects, not CPython's 700
LOCKSTEP_YOUNG_THRESHOLD = 50_000


def process_started(stop: Callable[[], None], loop: asyncio.AbstractEventLoop | None = None, *,
                    lockstep: bool = False) -> None:
    """Start-up is done: stop on SIGTERM/SIGINT, and freeze what start-up built (modules, scenario, sessions).

    Those objects live as long as the process, so the cyclic collector need not walk them again at each full
    collection; in a 500-agent process that walk cost more than the agents' loop itself.

    `lockstep` (a process that steps on the world's clock, with no wall deadline but the lockstep wait): collect
    the young generation rarely. Measured (issue 35, 100 agents in 2 processes, 20 s of sim, GC callbacks timed in
    thread CPU): the default threshold ran ~500-800 young collections per agent process, 0.41 s of CPU in all
    (about a tenth of the process's), the world's 1,000 collections 0.19 s; at 50,000: one of each, 15-18 ms, a
    pause a wall-clock process would feel as a late tick, which is why it is left at the default there.
    """
    on_stop_signals(stop, loop)
    gc.collect()
    gc.freeze()
    if lockstep:
        _, older, oldest = gc.get_threshold()
        gc.set_threshold(LOCKSTEP_YOUNG_THRESHOLD, older, oldest)
