"""The batched sim link of a process of many agents: world states in, setpoints out, one message per process and tick;
bad entries are counted against the agent they name and dropped, the rest still count."""

import asyncio

import pytest

from agent.links import SharedSources, open_sensing, open_vehicle
from tests.agent.conftest import link_context, routed, until
from transport.keys import Keys
from transport.messages import (CommandBatchMsg, Counters, RelativeMeasurement, SenseMsg, VehicleBatchMsg,
                                VehicleStateMsg, decode, encode)
from transport.session import SessionConfig, Transport, open_raw_session

KEYS = Keys("batches")
SPANS = ((0, 3),)


def batched_links(transport, counters, agents, count=4):
    """Each agent's BatchedSimVehicle and BatchedGeometricSensing through one process's VehicleBatch."""
    shared = SharedSources()
    vehicles, sensing = {}, {}
    for i in agents:
        ctx = link_context(transport, i, count, counters=counters[i], shared=shared, swarm=KEYS.swarm, batches=SPANS)
        vehicles[i], sensing[i] = open_vehicle("sim_batch", ctx), open_sensing("geometric_batch", ctx)
    return shared, vehicles, sensing


@pytest.fixture
def endpoint(loopback_router):
    return loopback_router


def state(i: int, step: int = 3, quaternion=(1.0, 0.0, 0.0, 0.0)) -> VehicleStateMsg:
    return VehicleStateMsg(agent=i, step=step, time_s=0.15, position_m=(float(i), 0.0, 0.0),
                           velocity_world_mps=(0.0, 0.0, 0.0), quaternion_wxyz=quaternion,
                           angular_velocity_body_rps=(0.0, 0.0, 0.0), specific_force_body_mps2=(0.0, 0.0, 9.8))


def sense(i: int, bearing=(1.0, 0.0, 0.0), step: int = 3) -> SenseMsg:
    return SenseMsg(agent=i, step=step, time_s=0.15,
                    measurements=[RelativeMeasurement(neighbour=(i + 1) % 4, bearing_body=bearing)])


def test_world_batch_reaches_each_agent_and_a_bad_entry_only_costs_its_agent(endpoint):
    async def body():
        agents = Transport(SessionConfig(connect=(endpoint,)))
        world = open_raw_session(SessionConfig(connect=(endpoint,)))
        try:
            counters = {i: Counters() for i in range(3)}  # agent 3's vehicle is in the batch, its agent elsewhere
            shared, vehicles, sensing = batched_links(agents, counters, range(3))
            assert await routed(world, agents)  # the world's session puts the probes
            batch = VehicleBatchMsg(first=0, last=3, step=3, time_s=0.15,
                                    states=[state(0), state(1, quaternion=(3.0, 0.0, 0.0, 0.0)), state(2), state(3)],
                                    senses=[sense(0), sense(1), sense(2, bearing=(0.1, 0.0, 0.0)), sense(3)])
            world.put(KEYS.batch_state(0, 3), encode(batch))
            world.put(KEYS.batch_state(0, 3), b"\x93not a batch")
            wrong_span = VehicleBatchMsg(first=0, last=9, step=4, time_s=0.2, states=[state(0, step=4)])
            world.put(KEYS.batch_state(0, 3), encode(wrong_span))

            def polled():
                shared.poll()  # the process polls the batch once for all its agents
                for i in range(3):
                    vehicles[i].poll()
                    sensing[i].poll()
                return vehicles[0].latest_state() is not None and counters[0].decode_errors == 1 \
                    and counters[0].rejected == 1
            assert await until(polled)
            assert vehicles[0].latest_state().step == 3  # the mislabelled batch's newer step was not taken
            assert vehicles[0].latest_state().position_m == (0.0, 0.0, 0.0)
            assert vehicles[2].latest_state().position_m == (2.0, 0.0, 0.0)
            assert vehicles[1].latest_state() is None and counters[1].rejected == 1  # its quaternion, only its
            assert sensing[1].latest().measurements[0].neighbour == 2
            assert sensing[2].latest() is None and counters[2].rejected == 1  # its bearing is not a unit vector
        finally:
            agents.close()
            world.close()
    asyncio.run(asyncio.wait_for(body(), 30))


def test_setpoints_of_one_loop_iteration_leave_as_one_batch(endpoint):
    async def body():
        agents = Transport(SessionConfig(connect=(endpoint,)))
        world = open_raw_session(SessionConfig(connect=(endpoint,)))
        got = []
        sub = world.declare_subscriber(KEYS.batch_cmd(0, 3), lambda s: got.append(s.payload.to_bytes()))
        try:
            counters = [Counters() for _ in range(4)]
            _, by_agent, _ = batched_links(agents, dict(enumerate(counters)), range(4))
            vehicles = [by_agent[i] for i in range(4)]
            probes = []  # the world's subscriber above, then this one: once agents' probes reach it, both are routed
            probe_sub = world.declare_subscriber("zf/probe/cmd", lambda s: probes.append(1))
            while not probes:  # bounded by the test's asyncio.wait_for
                agents.put("zf/probe/cmd", b"p")
                await asyncio.sleep(0.05)  # the probe's pace
            probe_sub.undeclare()
            for i, v in enumerate(vehicles):
                v.send_velocity((0.1 * i, 0.0, 0.0), 0.0, step=7, time_s=0.35)
            vehicles[3].hold(step=7, time_s=0.35)
            await asyncio.sleep(0)  # the loop runs the flush after this iteration's callbacks
            assert await until(lambda: len(got) >= 1)
            agents.put(KEYS.batch_cmd(0, 3), b"marker")  # after the flush, on the same link: a second batch is before it
            assert await until(lambda: got[-1] == b"marker")
            got.remove(b"marker")
            assert len(got) == 1
            batch = decode(got[0], CommandBatchMsg)
            assert [(c.agent, c.mode) for c in batch.commands] == [(0, "velocity"), (1, "velocity"),
                                                                   (2, "velocity"), (3, "velocity"), (3, "hold")]
            assert batch.commands[2].velocity_world_mps == pytest.approx((0.2, 0.0, 0.0))
            assert [c.sent for c in counters] == [1, 1, 1, 2]
            vehicles[0].land()
            vehicles[0].close()  # a land queued just before close still leaves
            assert await until(lambda: len(got) == 2)
            assert decode(got[1], CommandBatchMsg).commands[0].mode == "land"
        finally:
            sub.undeclare()
            agents.close()
            world.close()
    asyncio.run(asyncio.wait_for(body(), 30))


class _Inbox:
    """An inbox holding what a process behind its clock finds at one poll."""

    def __init__(self) -> None:
        self.items = []

    def drain(self):
        items, self.items = self.items, []
        return items


class _Transport:
    """Just what a VehicleBatch asks of a transport (a polled key in, a publisher out)."""

    def __init__(self) -> None:
        self.inbox = _Inbox()

    def poll(self, key, maxlen):
        return self.inbox

    def publisher(self, key):
        return None


def test_a_process_behind_its_clock_decodes_only_the_newest_batch_and_counts_the_rest():
    asyncio.run(_newest_batch_only())


async def _newest_batch_only():
    from agent.links.sim_batch import VehicleBatch
    from transport.bridge import Received
    transport = _Transport()
    batch = VehicleBatch(transport, KEYS, 0, 3, agent_count=4, lockstep=False)
    counters = Counters()
    batch.register(0, counters, None)
    older = VehicleBatchMsg(first=0, last=3, step=3, time_s=0.15, states=[state(0, step=3)], senses=[sense(0)])
    newer = VehicleBatchMsg(first=0, last=3, step=4, time_s=0.2, states=[state(0, step=4)],
                            senses=[sense(0, step=4)])
    transport.inbox.items = [Received("k", b"\x93not a batch", 1.0), Received("k", encode(older), 1.0),
                             Received("k", encode(newer), 1.1)]
    batch.poll()
    assert batch.states[0][1].step == 4 and batch.senses[0][1].step == 4
    assert counters.superseded == 2 and counters.decode_errors == 0  # the two behind it were not decoded
    # the newest does not decode: the one before it is taken, and the failure counted
    transport.inbox.items = [Received("k", encode(older), 2.0), Received("k", b"\x93not a batch", 2.1)]
    batch.poll()
    assert batch.states[0] == (2.0, older.states[0]) and counters.decode_errors == 1 and counters.superseded == 2
