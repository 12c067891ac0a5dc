"""A sense's proximity list on the agent's side (agent.links.sim.sense_reading): checked entry by entry, a malformed
entry dropped alone and counted, the graph measurements and the good entries kept; over the wire and through the
batched link too."""

import asyncio
import math

import pytest

from agent.links.sim import sense_reading
from tests.agent.conftest import routed, until
from tests.agent.links.test_sim_batch import KEYS, batched_links, state
from transport.messages import (Counters, RelativeMeasurement, SensedRobot, SenseMsg, VehicleBatchMsg, decode,
                                encode)
from transport.session import SessionConfig, Transport, open_raw_session

GOOD = [SensedRobot(neighbour=2, bearing_body=(0.0, 1.0, 0.0), range_m=1.5),
        SensedRobot(neighbour=3, bearing_body=(0.0, 0.0, 2.0 ** 0.5 / 1.4), range_m=0.7)]  # normalised on arrival
BAD = [SensedRobot(neighbour=9, bearing_body=(1.0, 0.0, 0.0), range_m=1.0),       # no such robot
       SensedRobot(neighbour=1, bearing_body=(1.0, 0.0, 0.0), range_m=1.0),       # the observer itself
       SensedRobot(neighbour=-1, bearing_body=(1.0, 0.0, 0.0), range_m=1.0),      # a negative id
       SensedRobot(neighbour=0, bearing_body=(math.nan, 0.0, 1.0), range_m=1.0),  # NaN in the bearing
       SensedRobot(neighbour=0, bearing_body=(0.1, 0.0, 0.0), range_m=1.0),       # not a unit bearing
       SensedRobot(neighbour=0, bearing_body=(1.0, 0.0, 0.0), range_m=math.inf),  # an infinite range
       SensedRobot(neighbour=0, bearing_body=(1.0, 0.0, 0.0), range_m=-0.5),      # a negative range
       SensedRobot(neighbour=0, bearing_body=(1.0, 0.0, 0.0), range_m=math.nan)]  # no range: proximity always has one


def _sense(proximity, agent: int = 1) -> SenseMsg:
    return SenseMsg(agent=agent, step=3, time_s=0.15, proximity=proximity,
                    measurements=[RelativeMeasurement(neighbour=0, bearing_body=(1.0, 0.0, 0.0), range_m=2.0)])


def test_each_malformed_entry_is_dropped_alone_and_counted():
    msg = decode(encode(_sense([GOOD[0], *BAD, GOOD[1]])), SenseMsg, agent_count=4)  # unbounded on the wire
    reading = sense_reading(0.0, msg, agent_count=4)
    assert reading.rejected_entries == len(BAD)
    assert [m.neighbour for m in reading.proximity] == [2, 3]
    assert reading.proximity[0].bearing_body == (0.0, 1.0, 0.0) and reading.proximity[0].range_m == 1.5
    assert math.hypot(*reading.proximity[1].bearing_body) == pytest.approx(1.0)
    assert [m.neighbour for m in reading.measurements] == [0]  # the graph's measurement stands
    clean = sense_reading(0.0, _sense(GOOD), agent_count=4)
    assert clean.rejected_entries == 0 and len(clean.proximity) == 2


def test_the_batched_link_counts_a_bad_proximity_entry_in_its_agents_rejected(loopback_router):
    async def body():
        agents = Transport(SessionConfig(connect=(loopback_router,)))
        world = open_raw_session(SessionConfig(connect=(loopback_router,)))
        try:
            counters = {i: Counters() for i in range(4)}
            shared, _, sensing = batched_links(agents, counters, range(4))
            assert await routed(world, agents)
            senses = [_sense([], agent=0), _sense([GOOD[0], BAD[0], BAD[4]]), _sense([BAD[1], GOOD[1]], agent=2),
                      _sense([], agent=3)]
            world.put(KEYS.batch_state(0, 3), encode(VehicleBatchMsg(first=0, last=3, step=3, time_s=0.15,
                                                                     states=[state(i) for i in range(4)],
                                                                     senses=senses)))

            def polled():
                shared.poll()
                for link in sensing.values():
                    link.poll()
                return all(link.latest() is not None for link in sensing.values())
            assert await until(polled)
            assert counters[1].rejected == 2 and [m.neighbour for m in sensing[1].latest().proximity] == [2]
            assert counters[2].rejected == 0 and [m.neighbour for m in sensing[2].latest().proximity] == [1, 3]
            sensing[1].poll()  # read once: the same entry is not counted again
            assert counters[1].rejected == 2
        finally:
            agents.close()
            world.close()
    asyncio.run(asyncio.wait_for(body(), 30))
