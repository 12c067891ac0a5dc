"""An agent process: one Zenoh session shared by one or more agents (asyncio tasks), clean shutdown on signals."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Sequence

from agent.agent import Agent, share_decoder
from agent.config import AgentConfig
from agent.share_batch import ShareHub
from agent.vehicle import Sensing, Vehicle
from transport.keys import Keys
from transport.messages import Counters
from transport.process_start import process_started
from transport.session import SessionConfig, Transport

# (transport, keys, agent id, counters, wakeup) -> (vehicle, sensing)
BackendFactory = Callable[[Transport, Keys, int, Counters, asyncio.Event | None], tuple[Vehicle, Sensing]]


def sim_backend(count: int, vision: AgentConfig | None = None,
                batches: dict[int, tuple[int, int]] | None = None, lockstep: bool = False) -> BackendFactory:
    """Vehicles served by the MuJoCo world process; sensing from the world's geometry, or from the camera frames
    it renders (`vision`: the config whose marker colours and radius perception uses). `batches` maps an agent
    to the vehicle batch (first, last) the world serves it through: one link per batch, shared by its agents."""
    from sim.sim_vehicle import GeometricSensing, SimVehicle
    links: dict = {}

    def make(transport: Transport, keys: Keys, i: int, counters: Counters, wakeup: asyncio.Event | None):
        batch = None
        span = (batches or {}).get(i)
        if span is not None:
            from sim.vehicle_batch import VehicleBatchLink
            batch = links.get(span)
            if batch is None:
                batch = links[span] = VehicleBatchLink(transport, keys, *span, agent_count=count, lockstep=lockstep)
        vehicle = SimVehicle(transport, keys, i, counters, wakeup, count, batch)
        if vision is not None:
            from agent.vision_sensing import VisionSensing
            colours = {j: tuple(c) for j, c in enumerate(vision.marker_colours)}
            return vehicle, VisionSensing(transport, keys, i, counters, colours, vision.marker_radius_m, wakeup, count)
        return vehicle, GeometricSensing(transport, keys, i, counters, wakeup, count, batch)

    return make


async def tick_together(agents: Sequence[Agent], shared: Sequence = ()) -> None:
    """Wall-clock agents of one process (one epoch, one rate) ticked in turn on one loop timer per tick,
    instead of a task, a future and a timer per agent. A stopped agent drops out at its next tick.

    `shared`: sources several agents poll (vehicle batches, the share hub), with `poll()` and `held`. Each is
    polled once per tick before the agents and held while they tick, so its inbox is drained once, not per agent.
    """
    active = list(agents)
    try:
        while active:
            delay_s = active[0].clock.delay_to_next_s()
            if delay_s > 0.0:
                await asyncio.sleep(delay_s)
            for source in shared:
                source.held = False
                source.poll()
                source.held = True
            active = [a for a in active if a.wall_tick()]
    finally:
        for source in shared:
            source.held = False
        for a in agents:
            a.finish()


async def run_agents(configs: Sequence[AgentConfig], session: SessionConfig,
                     backend: BackendFactory | None = None, stop: asyncio.Event | None = None) -> list[Agent]:
    """Run agents sharing one session until each stops (ops/stop, SIGTERM/SIGINT, or `stop`)."""
    if not configs:
        raise ValueError("run_agents needs at least one agent config")
    first = configs[0]
    batches = {c.agent_id: c.batch_of(c.agent_id) for c in configs if c.batches}
    backend = backend or sim_backend(first.count, first if first.sensing == "vision" else None, batches,
                                     first.lockstep)
    loop = asyncio.get_running_loop()
    transport = Transport(session, loop)
    agents: list[Agent] = []
    share_decodes = share_decoder(first.count)  # a share several of this process's agents follow: decoded once
    share_hub = (ShareHub(transport, Keys(first.swarm), first.batches, agent_count=first.count,
                          lockstep=first.lockstep) if first.batches else None)
    epoch_s = time.monotonic()  # wall-clock agents of one process tick together: one loop wake-up per tick
    try:
        for cfg in configs:
            counters, wakeup = Counters(), asyncio.Event()
            vehicle, sensing = backend(transport, Keys(cfg.swarm), cfg.agent_id, counters,
                                       wakeup if cfg.lockstep else None)
            agents.append(Agent(cfg, transport, vehicle, sensing, wakeup=wakeup, counters=counters,
                                epoch_monotonic_s=epoch_s, share_decodes=share_decodes, share_hub=share_hub))

        for a in agents:  # a real autopilot link must be up before the loop starts
            connect = getattr(a.vehicle, "connect", None)
            if connect is not None:
                await connect(30.0)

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
            links = [getattr(a.vehicle, "batch_link", None) for a in agents]
            shared = list({id(x): x for x in (share_hub, *links) if x is not None}.values())
            await tick_together(agents, shared)
        else:
            await asyncio.gather(*(a.run() for a in agents))
        if watcher is not None:
            watcher.cancel()
        await asyncio.sleep(0.05)  # let the final status messages leave
    finally:
        for a in agents:
            a.vehicle.close()
        transport.close()
    return agents
