"""The agents of one process, and the faults the operator injects on one of them (`ops/fault`): kill, freeze, thaw,
restart, each as a process of its own would suffer it (SIGKILL, SIGSTOP, SIGCONT, a new process)."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Sequence

from agent.agent import Agent
from agent.config import AgentConfig
from transport.bridge import wait_event
from transport.keys import Keys
from transport.messages import Counters, OpsMsg, decode_counted
from transport.session import Transport

log = logging.getLogger(__name__)

FAULT_VERBS = ("kill", "freeze", "thaw", "restart")  # OpsMsg.verb on ops/fault, for OpsMsg.agents


class ProcessAgents:
    """The process's agents by id, each running or killed, and what the operator does to one of them.

    ops/fault (only the operator may publish ops/*: transport.security) with verb kill | freeze | thaw | restart and
    the agents it names, when they run here: kill -> Agent.kill() (no commands, shares, statuses, liveliness; the
    process and its other agents go on); freeze / thaw -> Agent.freeze() / thaw(); restart -> a fresh agent of the
    same config (new state, links and subscriptions, a new liveliness token) in place of a killed one (a live one is
    killed first, as the supervisor kills a process before it spawns it again), its loop started with `start`.
    ops/stop ends the process's wait for a restart (`stopping`). `make(config)` builds an agent with its links;
    `connect(agent)` waits for its vehicle.
    """

    def __init__(self, agents: Sequence[Agent], transport: Transport, make: Callable[[AgentConfig], Agent],
                 connect: Callable[[Agent], object]) -> None:
        self.agents: dict[int, Agent] = {a.config.agent_id: a for a in agents}
        self._make, self._connect = make, connect
        keys = Keys(agents[0].config.swarm)
        self._inbox = transport.subscribe(keys.ops("fault"), maxlen=64)
        self._inbox = transport.subscribe(keys.ops("stop"), maxlen=8, inbox=self._inbox)
        self._counters = Counters()  # ops that do not decode: the process's, not one agent's
        self.stopping = False
        self.changed = asyncio.Event()  # an agent restarted, or ops/stop: a process waiting for either looks again
        self.start: Callable[[Agent], None] = lambda agent: None
        self._restarting: set[asyncio.Task] = set()

    def running(self) -> list[Agent]:
        """The agents not killed, in id order."""
        return [a for _, a in sorted(self.agents.items()) if not a.killed]

    def waiting_for_restart(self) -> bool:
        """Some agent is killed and the run goes on: the process must stay for its restart."""
        return not self.stopping and any(a.killed for a in self.agents.values())

    async def listen(self) -> None:
        """Take in ops/fault and ops/stop until cancelled."""
        while True:
            for item in await self._inbox.wait():
                ops = decode_counted(item.payload, OpsMsg, self._counters)
                if ops is not None:
                    self.take(ops)

    def take(self, ops: OpsMsg) -> None:
        if ops.verb == "stop":
            self.stopping = True
            for agent in self.agents.values():
                agent.stop()  # a frozen one too: it cannot take ops/stop itself
            self.changed.set()
            return
        if ops.verb not in FAULT_VERBS:
            return
        for i in ops.agents:
            agent = self.agents.get(i)
            if agent is None:
                continue  # an agent of another process
            self.changed.set()  # news for a process stepping its agents together (agent.array_team hands over)
            if ops.verb == "kill" and not agent.killed:
                agent.kill()
                self.changed.set()
            elif ops.verb == "freeze" and not agent.killed:
                agent.freeze()
            elif ops.verb == "thaw":
                agent.thaw()
            elif ops.verb == "restart":
                task = asyncio.ensure_future(self._restart(i))
                self._restarting.add(task)
                task.add_done_callback(self._restarting.discard)

    async def _restart(self, i: int) -> None:
        old = self.agents[i]
        if not old.killed:
            old.kill()
        try:
            fresh = self._make(old.config)
            await self._connect(fresh)
        except Exception as exc:  # noqa: BLE001 - the other agents go on; the supervisor sees no liveliness
            log.error("agent %d: restart failed: %s", i, exc)
            return
        if self.stopping:
            fresh.kill()
            return
        self.agents[i] = fresh
        self.start(fresh)
        self.changed.set()

    async def run_each(self) -> None:
        """Each agent's own loop as a task (lockstep, or rates that differ), a restarted agent's joining; returns when
        every loop has ended and no killed agent waits for its restart."""
        tasks: dict[Agent, asyncio.Task] = {}

        def start(agent: Agent) -> None:
            tasks[agent] = asyncio.ensure_future(agent.run())

        self.start = start
        for agent in self.running():
            start(agent)
        while True:
            pending = [t for t in tasks.values() if not t.done()]
            if not pending and not self.waiting_for_restart():
                break
            self.changed.clear()
            changed = asyncio.ensure_future(self.changed.wait())
            await asyncio.wait([*pending, changed], return_when=asyncio.FIRST_COMPLETED)
            changed.cancel()
        for task in tasks.values():
            task.result()  # an agent loop that raised fails the process, as a gather would

    async def tick_together(self, shared) -> None:
        """Wall-clock agents of one process (one epoch, one rate) ticked in turn on one loop timer per tick,
        instead of a task, a future and a timer per agent; a stopped agent drops out at its next tick, a restarted
        one joins at the next. The sources they share (vehicle batches, the share traffic) are polled once per
        tick, before the agents."""
        stopped: set[int] = set()
        period_s = next(iter(self.agents.values())).clock.period_s
        try:
            while True:
                active = [a for a in self.running() if id(a) not in stopped]
                if not active:
                    if not self.waiting_for_restart():
                        break
                    self.changed.clear()
                    await wait_event(self.changed, period_s)
                    continue
                delay_s = max(a.clock.delay_to_next_s() for a in active)  # a restarted clock is due at once
                if delay_s > 0.0:
                    await asyncio.sleep(delay_s)
                shared.poll()
                for a in active:
                    if not a.killed and not a.wall_tick():
                        stopped.add(id(a))
        finally:
            for a in self.agents.values():
                a.finish()
