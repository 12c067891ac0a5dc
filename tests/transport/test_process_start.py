"""A process's start: what start-up built is frozen, and a lockstep process collects its young objects rarely."""

import gc
import subprocess
import sys

import pytest

from transport.process_start import LOCKSTEP_YOUNG_THRESHOLD


@pytest.mark.processes
@pytest.mark.parametrize("lockstep", [True, False])
def test_a_lockstep_process_collects_young_objects_rarely_a_wall_clock_one_as_python_does(lockstep):
    """In a fresh interpreter (the collector's settings are the process's): the young threshold after start-up,
    against CPython's default (the control: a wall-clock process keeps it)."""
    code = ("import asyncio, gc; from transport.process_start import process_started\n"
            "default = gc.get_threshold()\n"
            "async def main():\n"
            f"    process_started(lambda: None, lockstep={lockstep})\n"
            "asyncio.run(main())\n"
            "print(default[0], *gc.get_threshold())")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    default, young, older, oldest = map(int, done.stdout.split())
    assert (older, oldest) == gc.get_threshold()[1:]
    assert young == (LOCKSTEP_YOUNG_THRESHOLD if lockstep else default)
    assert default < LOCKSTEP_YOUNG_THRESHOLD
