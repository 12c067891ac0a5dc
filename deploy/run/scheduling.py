"""The simulated hardware's CPU class. In a realtime run the world's loop (physics, sensors) enters the realtime
scheduling class when the OS allows it: a robot's drivers do not wait while its software catches up, and on a
machine the agents oversubscribe a normal-class world falls behind wall time however little CPU it needs (it waits
in the run queue behind a hundred agents its own publish woke). Only the world's main thread, the one that steps
and publishes: its Zenoh threads and the router stay in the normal class (a router whose threads were all SCHED_RR
took 0.32 of a core instead of 0.14 at 100 agents, waking for each message instead of batching). Agents stay in
the normal class: their lateness is what a run measures (loop_deadline_miss_ratio)."""

from __future__ import annotations

import os

# SCHED_RR priority of the world's loop: the lowest band of the realtime class (1..99), above every normal process
# and below the kernel's own realtime threads
HARDWARE_PRIORITY = 10


def enter_realtime_class(pid: int, priority: int = HARDWARE_PRIORITY) -> str:
    """Thread `pid` (a process's main thread) into SCHED_RR at `priority`; its class afterwards, in words, with why
    when the OS refused (no root, no CAP_SYS_NICE, RLIMIT_RTPRIO 0)."""
    try:
        os.sched_setscheduler(pid, os.SCHED_RR, os.sched_param(priority))
    except OSError as exc:
        return f"{scheduling_of(pid)} (SCHED_RR {priority} refused: {exc.strerror or exc})"
    return scheduling_of(pid)


def scheduling_of(pid: int) -> str:
    """A thread's scheduling class in words: "SCHED_RR 10", "normal", or why it is not known."""
    try:
        policy = os.sched_getscheduler(pid)
        if policy in (os.SCHED_RR, os.SCHED_FIFO):
            name = "SCHED_RR" if policy == os.SCHED_RR else "SCHED_FIFO"
            return f"{name} {os.sched_getparam(pid).sched_priority}"
    except OSError as exc:
        return f"unknown ({exc.strerror or exc})"
    return "normal"
