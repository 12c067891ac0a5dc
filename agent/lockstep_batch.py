"""A lockstep process of many agents: one wait per step for the whole batch's inputs, then every agent's tick."""

from __future__ import annotations

import asyncio
import logging
import time

from agent.agent import Agent
from agent.agent_faults import ProcessAgents
from agent.array_team import array_team_eligible
from agent.array_team_lockstep import LockstepArrayTeam
from agent.clock import SimClock
from agent.laws_batch import batch_commands
from transport.bridge import pump_until, wait_event

log = logging.getLogger(__name__)

IDLE_WAIT_S = 0.05  # every agent frozen (or killed, awaiting its restart): look again this often, or when woken


async def tick_lockstep_together(group: ProcessAgents, shared, wakeup: asyncio.Event) -> None:
    """Lockstep agents of one process, stepped together: per world step, one wait (on `wakeup`, which every inbox of
    every agent of the process sets) until each agent's clock has a new tick and each agent's inputs for it are in
    (`Agent.inputs_ready`: its state and measurements of the step, its live neighbours' previous shares), bounded by
    lockstep_wait_s; then each agent steps, in id order, the built-in bearing law evaluated for all of them in one call
    (agent.laws_batch) between the two halves of their ticks.

    Measured (issue 35): 50 agents of a process each waiting on its own polled every inbox 3 times per agent tick;
    one wait per step polls them a few times per step, and a round after the first takes in only the inputs of the
    agents still waiting. What an agent does with its inputs does not depend on when they
    came (shares are released by sim time), so the run is the same bit for bit as one agent per process.
    A frozen agent sits out until thawed, a killed one until restarted; the loop ends when every agent has stopped and
    none waits for its restart.
    """
    agents = group.running()
    if agents and not group.changed.is_set() and array_team_eligible(agents, agents[0].shares, lockstep=True):
        team = LockstepArrayTeam(group, shared, wakeup, agents[0].shares)
        span = f"{agents[0].config.agent_id}-{agents[-1].config.agent_id}"
        log.info("agents %s step as arrays (agent.array_team)", span)
        try:
            await team.run()  # until something sets one agent apart, or the run stops
        finally:
            team.hand_over()
            log.info("agents %s: each agent's own path from step %d on: %s", span, team.steps, team.why)
    try:
        while True:
            group.changed.clear()
            for a in group.running():
                if a.stopping:
                    a.finish()  # its final status now, as its own loop would end
            active = [a for a in group.running() if not a.stopping and not a.frozen]
            if not active:
                if not any(not a.stopping for a in group.running()) and not group.waiting_for_restart():
                    break
                wakeup.clear()
                await wait_event(wakeup, IDLE_WAIT_S)
                continue
            await _step_together(group, shared, wakeup, active)
    finally:
        for a in group.agents.values():
            a.finish()


async def _step_together(group: ProcessAgents, shared, wakeup: asyncio.Event, active: list[Agent]) -> None:
    """One world step for the `active` agents: wait for their clocks, then for their inputs, then tick each."""
    pumped = list(active)  # whose own inputs each round takes in: the agents still waiting (all, at first)

    def pump() -> None:
        shared.poll()
        for a in pumped:
            a.pump_own()

    def pump_clocks() -> None:  # until the step's tick: the shares arriving meanwhile, and the clocks
        shared.poll()
        if pumped:
            pumped[0].pump_clock()  # every agent's clock takes the same ticks: look at the others once one has it
            if pumped[0].clock.ready():
                for a in pumped[1:]:
                    a.pump_clock()

    def clocks_ready() -> bool:
        pumped[:] = [a for a in pumped if not a.clock.ready()]
        return not pumped

    def interrupted() -> bool:  # an agent stopped, was frozen or killed, or one restarted: take the roll again
        return group.changed.is_set() or any(a.stopping or a.frozen or a.killed for a in active)

    status_s = 1.0 / active[0].config.status_hz
    # before the first tick every input is taken in: an agent reports ready once it has its vehicle's state
    running = all(a.clock.started for a in active)
    if not await pump_until(pump_clocks if running else pump, clocks_ready, status_s, wakeup=wakeup,
                            stopped=interrupted):
        if interrupted():
            return
        for a in active:  # before the clock starts, keep reporting readiness
            if not a.clock.ready():
                a.report_waiting()
        active = [a for a in active if a.clock.ready()]
        if not active:
            return
    ticks = {a: _take(a.clock) for a in active}
    waiting = list(active)
    pumped[:] = active  # the first round takes in every agent's inputs of the step; later ones the late agents'

    def all_in() -> bool:
        waiting[:] = [a for a in waiting if not a.inputs_ready(ticks[a].step)]
        pumped[:] = waiting
        return not waiting

    def gone() -> bool:
        return any(a.stopping or a.killed for a in waiting)

    deadline_s = time.monotonic() + active[0].config.lockstep_wait_s
    while not await pump_until(pump, all_in, deadline_s - time.monotonic(), wakeup=wakeup, stopped=gone):
        if not gone():
            break  # lockstep_wait_s passed: who is still waiting misses this step's deadline
        waiting[:] = pumped[:] = [a for a in waiting if not (a.stopping or a.killed)]  # the others wait on
    late = set(map(id, waiting))
    stepping = [a for a in active if not (a.stopping or a.frozen or a.killed)]
    begun = [a.begin_lockstep_tick(ticks[a], id(a) not in late) for a in stepping]
    batch_s, commands = _batch_law(stepping, begun)
    for a, (observed, command) in zip(stepping, begun):
        a.end_lockstep_tick(ticks[a], observed, command if command is not None else commands.pop(), batch_s)


def _batch_law(stepping: list[Agent], begun: list) -> tuple[float, list]:
    """The commands the batch law gives the agents that left theirs to it (in reverse order, for pop()), and each
    one's share of the time it took."""
    waiting = [(a.stage, observed.obs) for a, (observed, command) in zip(stepping, begun) if command is None]
    if not waiting:
        return 0.0, []
    started = time.perf_counter()
    commands = batch_commands([stage for stage, _ in waiting], [obs for _, obs in waiting])
    return (time.perf_counter() - started) / len(waiting), commands[::-1]


def _take(clock) -> object:
    if not isinstance(clock, SimClock):
        raise TypeError("tick_lockstep_together steps lockstep agents only")
    return clock.take()
