"""The world's loop enters the realtime class where the OS allows it, and says so when it does not."""

import subprocess
import sys

import pytest

from deploy.run.scheduling import enter_realtime_class, scheduling_of

pytestmark = pytest.mark.processes


def test_a_thread_enters_the_realtime_class_or_says_why_not():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        assert scheduling_of(child.pid) == "normal"
        got = enter_realtime_class(child.pid, 7)
        if got == "SCHED_RR 7":  # root with CAP_SYS_NICE (this machine): the class it now has
            assert scheduling_of(child.pid) == "SCHED_RR 7"
        else:  # a container without CAP_SYS_NICE, or no root: the class it kept and why
            assert got.startswith("normal (SCHED_RR 7 refused: ") and scheduling_of(child.pid) == "normal"
    finally:
        child.kill()
        child.wait(timeout=10)
    assert scheduling_of(child.pid).startswith("unknown (")  # gone: said, not raised
