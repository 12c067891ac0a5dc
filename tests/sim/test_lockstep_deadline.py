"""The lockstep world's deadline: it waits for every live agent's command of a step, and counts each one it stepped
without (commands_missed), so a run can say it was not reproducible."""

import asyncio

import numpy as np

from sim.world_config import WorldConfig
from sim.world_process import World
from transport.messages import CommandMsg, encode
from transport.session import SessionConfig, Transport

DEADLINE_S = 0.1
STEPS = 3  # 0.15 s of sim at 20 Hz


def _run_world(endpoint: str, command_agent_1: bool) -> World:
    """A lockstep world of two vehicles, both agents live; agent 0 never commands, agent 1 commands every step (or
    not): the world's status after STEPS steps."""
    loop = asyncio.new_event_loop()
    transport = Transport(SessionConfig(connect=(endpoint,)), loop)
    config = WorldConfig(swarm="deadline", vehicle="point", initial_positions_m=((0.0, 0.0, 1.0), (1.0, 0.0, 1.0)),
                         neighbours=((1,), (0,)), duration_s=0.05 * STEPS, lockstep=True,
                         lockstep_deadline_s=DEADLINE_S, session=SessionConfig(connect=(endpoint,)))
    world = World(config, transport)
    world._started, world.alive = True, {0, 1}  # what ops/start and the agents' liveliness tokens would say
    if command_agent_1:  # agent 1's commands for every step are in before the world waits for them
        world._commanded_step[1] = STEPS
    try:
        status = loop.run_until_complete(asyncio.wait_for(world.run(), 30))
    finally:
        world.close()
        transport.close()
        loop.close()
    return status


def test_each_live_agents_command_the_deadline_passed_without_is_counted(loopback_router):
    both = _run_world(loopback_router, command_agent_1=False)
    assert both.step == STEPS and both.commands_missed == 2 * STEPS  # two live agents, no command, every step
    one = _run_world(loopback_router, command_agent_1=True)
    assert one.commands_missed == STEPS  # only agent 0's are missing
    assert np.isfinite(one.time_s) and one.late_commands == 0


def test_a_command_in_time_is_not_missed_and_one_after_its_step_is_late(loopback_router):
    """The control: a world whose agents commanded in time counts nothing; a command for a past step is late."""
    loop = asyncio.new_event_loop()
    transport = Transport(SessionConfig(connect=(loopback_router,)), loop)
    config = WorldConfig(swarm="deadline2", vehicle="point", initial_positions_m=((0.0, 0.0, 1.0),),
                         neighbours=((),), duration_s=0.05 * STEPS, lockstep=True, lockstep_deadline_s=DEADLINE_S,
                         session=SessionConfig(connect=(loopback_router,)))
    world = World(config, transport)
    world._started, world.alive = True, {0}
    world._commanded_step[0] = STEPS  # agent 0 has commanded every step already
    try:
        status = loop.run_until_complete(asyncio.wait_for(world.run(), 30))
        assert status.step == STEPS and status.commands_missed == 0
        world._take_command("zf/deadline2/vehicle/0/cmd", encode(CommandMsg(agent=0, step=0, time_s=0.0)))
        assert world.status.late_commands == 1
    finally:
        world.close()
        transport.close()
        loop.close()
