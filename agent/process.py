"""An agent process: one Zenoh session shared by one or more agents (asyncio tasks), clean shutdown on signals."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence

from agent.agent import Agent
from agent.config import AgentConfig
from agent.links import LinkContext, SharedSources, open_sensing, open_vehicle
from agent.shares import BatchShares, KeyShares, Shares
from transport.keys import Keys
from transport.messages import Counters
from transport.process_start import process_started
from transport.session import SessionConfig, Transport

CONNECT_TIMEOUT_S = 30.0  # a simulated vehicle link must be up this soon after the process starts
# an autopilot (a real one, or a SITL on the ground): ArduCopter SITL takes ~45 s at speedup 1 to an estimate it arms
# on; a run's supervisor bounds the wait for its simulated endpoints with its own, shorter, readiness timeout
EXTERNAL_CONNECT_TIMEOUT_S = 150.0


def process_shares(transport: Transport, configs: Sequence[AgentConfig]) -> Shares:
    """The share traffic of a process running the agents of `configs`: in batches when the run batches (shares
    between the process's own agents stay in the process), per key otherwise."""
    config = configs[0]
    keys = Keys(config.swarm)
    if config.batches:
        return BatchShares(transport, keys, config.batches, agent_count=config.count, lockstep=config.lockstep,
                           local=frozenset(c.agent_id for c in configs))
    return KeyShares(transport, keys, agent_count=config.count, lockstep=config.lockstep)


async def tick_together(agents: Sequence[Agent], shared: SharedSources) -> None:
    """Wall-clock agents of one process (one epoch, one rate) ticked in turn on one loop timer per tick,
    instead of a task, a future and a timer per agent. A stopped agent drops out at its next tick.

    The sources they share (vehicle batches, the share traffic) are polled once per tick, before the agents.
    """
    active = list(agents)
    try:
        while active:
            delay_s = active[0].clock.delay_to_next_s()
            if delay_s > 0.0:
                await asyncio.sleep(delay_s)
            shared.poll()
            active = [a for a in active if a.wall_tick()]
    finally:
        for a in agents:
            a.finish()


async def run_agents(configs: Sequence[AgentConfig], session: SessionConfig,
                     stop: asyncio.Event | None = None) -> list[Agent]:
    """Run agents sharing one session until each stops (ops/stop, SIGTERM/SIGINT, or `stop`); each agent's links
    are the ones its config names (AgentConfig.vehicle_link, sensing_link)."""
    if not configs:
        raise ValueError("run_agents needs at least one agent config")
    loop = asyncio.get_running_loop()
    transport = Transport(session, loop)
    agents: list[Agent] = []
    shared = SharedSources()
    shares = shared.get("shares", lambda: process_shares(transport, configs))
    epoch_s = time.monotonic()  # wall-clock agents of one process tick together: one loop wake-up per tick
    try:
        for cfg in configs:
            counters, wakeup = Counters(), asyncio.Event()
            ctx = LinkContext(transport, cfg, counters, wakeup if cfg.lockstep else None, shared)
            vehicle = ctx.vehicle = open_vehicle(cfg.vehicle_link, ctx)
            sensing = open_sensing(cfg.sensing_link, ctx)
            agents.append(Agent(cfg, transport, vehicle, sensing, shares=shares, shared=shared, wakeup=wakeup,
                                counters=counters, epoch_monotonic_s=epoch_s))

        for a in agents:  # a real autopilot link must be up before the loop starts
            if a.config.vehicle_link in ("mavlink", "ros"):  # reports what it waits for while it connects
                await a.connect_vehicle(EXTERNAL_CONNECT_TIMEOUT_S)
            else:  # a simulated vehicle is there at once
                await a.vehicle.connect(CONNECT_TIMEOUT_S)

        def stop_all(*_: object) -> None:
            for a in agents:
                a.stop()

        watcher = None
        if stop is not None:
            async def watch() -> None:
                await stop.wait()
                stop_all()
            watcher = asyncio.create_task(watch())
        process_started(stop_all, loop)
        if len(agents) > 1 and all(not a.config.lockstep for a in agents) and \
                len({a.config.rate_hz for a in agents}) == 1:
            await tick_together(agents, shared)
        else:
            await asyncio.gather(*(a.run() for a in agents))
        if watcher is not None:
            watcher.cancel()
        for a in agents:  # external vehicles land after the run; their final status follows
            if a.config.takeoff_altitude_m > 0.0:
                await a.land_vehicle()
        await asyncio.sleep(0.05)  # let the final status messages leave
    finally:
        for a in agents:
            a.vehicle.close()
            a.sensing.close()
        shares.flush()
        transport.close()
    return agents
