"""How a started run can fail: a process dying outside a scripted fault, the router lost, every agent dead, a stalled world."""

from __future__ import annotations

import signal
import time
from collections.abc import Callable

from pathlib import Path

from deploy.run.processes import Child, ProcessGroup
from deploy.run.summary import RunRecord
from deploy.user_errors import RunFailed, RunInterrupted

WORLD_STALL_LIMIT_S = 10.0   # no world step for this long (plus the lockstep deadline) of wall time: the world stalled
WORLD_FINAL_GRACE_S = 1.0    # a world that exited has this long for its final status to arrive
CHECK_EVERY_S = 0.1          # how often the children are polled (lockstep wakes the supervisor per sample)
# an agent process that died while others live fails the run if they are still alive this long after: processes
# killed together (a killall, the OOM killer, a lost host) end a few ms apart, and a check between two of them
# named the first one instead of "all agents" (seen once in a clean clone's suite)
AGENT_DEATH_GRACE_S = 0.5


class RuntimeFailure(Exception):
    """The runtime itself failed while the run went; what (a process, "router", "all agents", "world stalled") and how."""

    def __init__(self, what: str, reason: str, exit_code: int | None = None, signal_name: str | None = None) -> None:
        super().__init__(reason)
        self.what, self.reason, self.exit_code, self.signal_name = what, reason, exit_code, signal_name


def how_it_ended(child: Child) -> tuple[str, int | None, str | None]:
    """("killed by SIGKILL" | "exited with code 3", exit code, signal name) of a child that has exited."""
    code = child.popen.returncode
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"killed by {name}", None, name
    return f"exited with code {code}", code, None


def process_failure(what: str, child: Child, label: str) -> RuntimeFailure:
    text, code, sig = how_it_ended(child)
    return RuntimeFailure(what, f"{label} {text}", code, sig)


class RunWatch:
    """Checked on every pass of the supervisor's loop once the clock runs; raises RuntimeFailure when the run cannot go on.

    `scripted_dead` names the agent processes a [[faults]] kill ended (their end is part of the run)."""

    def __init__(self, procs: ProcessGroup, scripted_dead: Callable[[], set[str]], *, own_router: bool,
                 stall_limit_s: float) -> None:
        self.procs = procs
        self.scripted_dead = scripted_dead
        self.own_router = own_router
        self.stall_limit_s = stall_limit_s
        self._next_check = 0.0
        self._world_gone_at: float | None = None
        self._agent_died_at: float | None = None  # when a check first found an agent process dead, others alive
        self.router_seen_at = time.monotonic()  # the last check that found the router (or the world) alive
        self._last_progress = (None, time.monotonic())  # (world progress seen, when it was first seen)

    def check(self, *, world_progress: object, world_final: bool, agents_alive: int) -> None:
        """world_progress: anything that changes with each world step seen (step index, truth samples)."""
        now = time.monotonic()
        if world_progress != self._last_progress[0]:
            self._last_progress = (world_progress, now)
        if now < self._next_check:
            return
        self._next_check = now + CHECK_EVERY_S
        children = self.procs.children
        router = children.get("router")
        if router is not None and not router.alive:
            raise process_failure("router", router, "the router")
        # when the router was last known to work: now for one we started (a process we can poll), else the last
        # world step seen through it
        self.router_seen_at = now if router is not None else self._last_progress[1]
        agents = {name: c for name, c in children.items() if name.startswith("agents-")}
        scripted = self.scripted_dead()
        died = sorted(name for name, c in agents.items() if not c.alive and name not in scripted)
        if agents and all(not c.alive for c in agents.values()):
            first = children[died[0]] if died else None
            text, code, sig = how_it_ended(first) if first is not None else ("ended by the faults", None, None)
            raise RuntimeFailure("all agents", f"every agent process ended ({died[0] if died else 'all'} {text})",
                                 code, sig)
        if died:
            self._agent_died_at = self._agent_died_at or now
            if now - self._agent_died_at >= AGENT_DEATH_GRACE_S:
                raise process_failure(died[0], children[died[0]], f"agent process {died[0]}")
        for name, c in children.items():  # helpers (MAVProxy) are part of the runtime too
            if name not in agents and name not in ("world", "router") and not c.alive:
                raise process_failure(name, c, f"process {name}")
        world = children.get("world")
        if world is not None and not world.alive and not world_final:
            self._world_gone_at = self._world_gone_at or now
            if now - self._world_gone_at >= WORLD_FINAL_GRACE_S or world.popen.returncode != 0:
                text, code, sig = how_it_ended(world)
                raise RuntimeFailure("world", f"the world process {text} before the end of the run", code, sig)
        if not world_final and now - self._last_progress[1] > self.stall_limit_s:
            silent = now - self._last_progress[1]
            if not self.own_router and agents_alive == 0:
                raise RuntimeFailure("router", f"lost the router: no world step and no agent alive for {silent:.0f} s")
            raise RuntimeFailure("world stalled", f"the world made no step for {silent:.0f} s")


def raise_unless_completed(record: RunRecord, summary: dict, out_dir: Path) -> None:
    """RunFailed or RunInterrupted, one line saying what, when and where the summary is, unless the run completed."""
    failure = record.failure
    if record.status == "completed" or failure is None:
        return
    where = f"summary in {out_dir / 'summary.json'}" if record.summary_written else "no summary written"
    when = f"at sim {failure['at_sim_s']:.2f} s, wall {failure['at_wall_s']:.1f} s"
    if record.status == "interrupted":
        raise RunInterrupted(f"interrupted {when}; {where}", summary)
    also = f" (then: {'; '.join(failure['also'])})" if failure.get("also") else ""
    raise RunFailed(" ".join(f"run failed: {failure['reason']} {when}{also}; {where}".split()), summary)
