"""An agent process: one Zenoh session shared by one or more agents (asyncio tasks), clean shutdown on signals."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence

from agent.agent import Agent
from agent.agent_faults import ProcessAgents
from agent.array_team_wall import tick_wall_team
from agent.config import AgentConfig
from agent.lockstep_batch import tick_lockstep_together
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


def _agent_maker(transport: Transport, shared: SharedSources, shares: Shares, epoch_s: float,
                 process_wakeup: asyncio.Event | None = None):
    """config -> an Agent with its own counters, wake-up event and the links its config names (a restarted agent
    gets a fresh one of each); with `process_wakeup` (lockstep agents stepped together) every agent's inboxes set
    that one event, on which the process waits for all of them."""
    def make(cfg: AgentConfig) -> Agent:
        counters, wakeup = Counters(), process_wakeup or asyncio.Event()
        ctx = LinkContext(transport, cfg, counters, wakeup if cfg.lockstep else None, shared)
        vehicle = ctx.vehicle = open_vehicle(cfg.vehicle_link, ctx)
        sensing = open_sensing(cfg.sensing_link, ctx)
        return Agent(cfg, transport, vehicle, sensing, shares=shares, shared=shared, wakeup=wakeup,
                     counters=counters, epoch_monotonic_s=epoch_s)
    return make


async def _connect(agent: Agent) -> None:
    """A real autopilot link must be up before the loop starts; it reports what it waits for while it connects
    (and takes off); so does a ROS base, until its first odometry. A simulated vehicle is there at once."""
    if agent.config.vehicle_link in ("mavlink", "ros"):
        await agent.connect_vehicle(EXTERNAL_CONNECT_TIMEOUT_S)
    else:
        await agent.vehicle.connect(CONNECT_TIMEOUT_S)


async def run_agents(configs: Sequence[AgentConfig], session: SessionConfig,
                     stop: asyncio.Event | None = None) -> list[Agent]:
    """Run agents sharing one session until each stops (ops/stop, SIGTERM/SIGINT, or `stop`); each agent's links
    are the ones its config names (AgentConfig.vehicle_link, sensing_link). One agent of several may be killed,
    frozen and restarted by ops/fault (agent.agent_faults); the process waits for a killed one's restart until
    ops/stop. Returns the agents as they ended (a restarted one in place of the one killed)."""
    if not configs:
        raise ValueError("run_agents needs at least one agent config")
    loop = asyncio.get_running_loop()
    transport = Transport(session, loop)
    shared = SharedSources()
    shares = shared.get("shares", lambda: process_shares(transport, configs))
    epoch_s = time.monotonic()  # wall-clock agents of one process tick together: one loop wake-up per tick
    lockstep_together = len(configs) > 1 and all(c.lockstep for c in configs)
    process_wakeup = asyncio.Event() if lockstep_together else None
    make = _agent_maker(transport, shared, shares, epoch_s, process_wakeup)
    made: list[Agent] = []
    group: ProcessAgents | None = None
    try:
        for cfg in configs:
            made.append(make(cfg))
        for a in made:
            await _connect(a)
        group = ProcessAgents(made, transport, make, _connect)

        def stop_all(*_: object) -> None:
            group.stopping = True
            group.changed.set()
            for a in group.agents.values():
                a.stop()

        watcher = None
        if stop is not None:
            async def watch() -> None:
                await stop.wait()
                stop_all()
            watcher = asyncio.create_task(watch())
        listener = asyncio.create_task(group.listen())
        process_started(stop_all, loop, lockstep=all(c.lockstep for c in configs))
        if len(made) > 1 and all(not a.config.lockstep for a in made) and len({a.config.rate_hz for a in made}) == 1:
            await tick_wall_team(group, shared)
        elif process_wakeup is not None:
            await tick_lockstep_together(group, shared, process_wakeup)
        else:
            await group.run_each()
        listener.cancel()
        if watcher is not None:
            watcher.cancel()
        for a in group.running():  # external vehicles land after the run; their final status follows
            if a.config.takeoff_altitude_m > 0.0:
                await a.land_vehicle()
        await asyncio.sleep(0.05)  # let the final status messages leave
    finally:
        for a in (list(group.agents.values()) if group is not None else made):
            a.vehicle.close()
            a.sensing.close()
        shares.flush()
        transport.close()
    return list(group.agents.values()) if group is not None else made
