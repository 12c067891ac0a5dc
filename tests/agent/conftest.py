"""Helpers for tests that open an agent's links and share traffic by hand."""

import asyncio
import math

from agent.config import AgentConfig
from agent.links import LinkContext, SharedSources
from transport.messages import Counters
from transport.session import Transport


def agent_config(agent: int, count: int, *, swarm: str = "links", **fields) -> AgentConfig:
    """A minimal AgentConfig for agent `agent` of `count` on a circle (every other agent a neighbour)."""
    desired = tuple((math.cos(2 * math.pi * k / count), math.sin(2 * math.pi * k / count), 0.0) for k in range(count))
    fields.setdefault("neighbours", tuple(j for j in range(count) if j != agent))
    fields.setdefault("lockstep", False)
    return AgentConfig(agent_id=agent, swarm=swarm, count=count, desired_positions_m=desired, **fields)


async def until(predicate, timeout_s: float = 5.0) -> bool:
    """Poll `predicate` every 20 ms on the running loop until it holds (True) or `timeout_s` passes (False)."""
    deadline = asyncio.get_running_loop().time() + timeout_s
    while not predicate():
        if asyncio.get_running_loop().time() > deadline:
            return False
        await asyncio.sleep(0.02)
    return True


def link_context(transport: Transport, agent: int, count: int, *, counters: Counters | None = None,
                 wakeup: asyncio.Event | None = None, shared: SharedSources | None = None, **fields) -> LinkContext:
    """The LinkContext agent.process would give agent `agent` (counters fresh unless given)."""
    return LinkContext(transport, agent_config(agent, count, **fields), counters or Counters(), wakeup,
                       shared or SharedSources())


async def routed(sender: Transport, receiver: Transport, timeout_s: float = 5.0) -> bool:
    """True once a subscription `receiver` declares now receives `sender`'s probe puts (one every 50 ms): the
    subscriptions `receiver` declared before it have reached the router and `sender` too (one link, in order)."""
    probe_key = f"zf/probe/{id(receiver)}"
    probe = receiver.subscribe(probe_key)
    deadline = asyncio.get_running_loop().time() + timeout_s
    while not len(probe):
        if asyncio.get_running_loop().time() > deadline:
            return False
        sender.put(probe_key, b"probe")
        await asyncio.sleep(0.05)  # the probe's pace
    return True
