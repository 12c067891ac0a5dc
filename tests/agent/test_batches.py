"""Batches of a process of many agents: world states in, setpoints and shares out, one message per process and tick;
bad entries are counted against the agent they name and dropped, the rest still count."""

import asyncio
import math

import pytest

from agent.share_batch import ShareHub
from sim.sim_vehicle import GeometricSensing, SimVehicle
from sim.vehicle_batch import VehicleBatchLink
from transport.decode_cache import SharedDecodes
from transport.keys import Keys
from transport.messages import (CommandBatchMsg, Counters, RelativeMeasurement, SenseMsg, ShareBatchMsg,
                                SharedBearing, ShareMsg, VehicleBatchMsg, VehicleStateMsg, decode, encode)
from transport.session import SessionConfig, Transport, open_raw_session

KEYS = Keys("batches")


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


async def until(predicate, timeout_s: float = 5.0) -> bool:
    deadline = asyncio.get_running_loop().time() + timeout_s
    while not predicate():
        if asyncio.get_running_loop().time() > deadline:
            return False
        await asyncio.sleep(0.02)
    return True


def test_world_batch_reaches_each_agent_and_a_bad_entry_only_costs_its_agent(endpoint):
    async def body():
        agents = Transport(SessionConfig(connect=(endpoint,)))
        world = open_raw_session(SessionConfig(connect=(endpoint,)))
        try:
            link = VehicleBatchLink(agents, KEYS, 0, 3, agent_count=4, lockstep=False)
            counters = {i: Counters() for i in range(3)}  # agent 3's vehicle is in the batch, its agent elsewhere
            vehicles = {i: SimVehicle(agents, KEYS, i, counters[i], batch=link) for i in range(3)}
            sensing = {i: GeometricSensing(agents, KEYS, i, counters[i], batch=link) for i in range(3)}
            await asyncio.sleep(0.3)
            batch = VehicleBatchMsg(first=0, last=3, step=3, time_s=0.15,
                                    states=[state(0), state(1, quaternion=(3.0, 0.0, 0.0, 0.0)), state(2), state(3)],
                                    senses=[sense(0), sense(1), sense(2, bearing=(0.1, 0.0, 0.0)), sense(3)])
            world.put(KEYS.batch_state(0, 3), encode(batch))
            world.put(KEYS.batch_state(0, 3), b"\x93not a batch")
            wrong_span = VehicleBatchMsg(first=0, last=9, step=4, time_s=0.2, states=[state(0, step=4)])
            world.put(KEYS.batch_state(0, 3), encode(wrong_span))

            def polled():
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
    asyncio.run(body())


def test_setpoints_of_one_loop_iteration_leave_as_one_batch(endpoint):
    async def body():
        agents = Transport(SessionConfig(connect=(endpoint,)))
        world = open_raw_session(SessionConfig(connect=(endpoint,)))
        got = []
        sub = world.declare_subscriber(KEYS.batch_cmd(0, 3), lambda s: got.append(s.payload.to_bytes()))
        try:
            link = VehicleBatchLink(agents, KEYS, 0, 3, agent_count=4, lockstep=False)
            counters = [Counters() for _ in range(4)]
            vehicles = [SimVehicle(agents, KEYS, i, counters[i], batch=link) for i in range(4)]
            await asyncio.sleep(0.3)
            for i, v in enumerate(vehicles):
                v.send_velocity((0.1 * i, 0.0, 0.0), 0.0, step=7, time_s=0.35)
            vehicles[3].hold(step=7, time_s=0.35)
            await asyncio.sleep(0)  # the loop runs the flush after this iteration's callbacks
            assert await until(lambda: len(got) >= 1)
            await asyncio.sleep(0.2)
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
    asyncio.run(body())


def share(agent: int, seq: int, bearing=(0.0, 1.0, 0.0)) -> ShareMsg:
    return ShareMsg(agent=agent, step=seq, seq=seq, time_s=0.05 * seq,
                    bearings=[SharedBearing(neighbour=(agent + 1) % 4, bearing_world=bearing)])


def test_shares_cross_between_processes_in_batches_and_bad_ones_are_counted_by_each_follower(endpoint):
    async def body():
        spans = ((0, 1), (2, 3))
        sender_t = Transport(SessionConfig(connect=(endpoint,)))
        receiver_t = Transport(SessionConfig(connect=(endpoint,)))
        try:
            sender = ShareHub(sender_t, KEYS, spans, agent_count=4, lockstep=False)
            receiver = ShareHub(receiver_t, KEYS, spans, agent_count=4, lockstep=False)
            got = {2: [], 3: []}
            counters = {2: Counters(), 3: Counters()}
            receiver.follow((0, 1), got[2].append, counters[2])
            receiver.follow((1, 3), got[3].append, counters[3])
            await asyncio.sleep(0.3)
            sender.publish(share(0, 1))
            sender.publish(share(1, 1, bearing=(0.0, 0.5, 0.0)))  # not a unit vector
            await asyncio.sleep(0)
            sender.publish(share(1, 2))  # a later loop iteration: a second batch
            # a peer that slips a share of agent 3 into batch 0-1, and one that sends a share where a batch goes
            sender_t.put(KEYS.batch_share(0, 1), encode(ShareBatchMsg(first=0, last=1, shares=[share(3, 1)])))
            sender_t.put(KEYS.batch_share(0, 1), encode(share(3, 1)))  # not a batch: a decode error

            def polled():
                receiver.poll()
                return len(got[3]) == 1 and counters[2].decode_errors == 1
            assert await until(polled)
            assert [(s.agent, s.seq) for s in got[2]] == [(0, 1), (1, 2)]
            assert [(s.agent, s.seq) for s in got[3]] == [(1, 2)]
            assert counters[2].rejected == 1  # the share that is not a unit vector
            assert counters[3].rejected == 2  # that one too (it follows 1), and agent 3's share in the wrong batch
            assert counters[3].decode_errors == 0  # a batch that does not decode is counted once per process
        finally:
            sender_t.close()
            receiver_t.close()
    asyncio.run(body())


def test_shared_decodes_decode_a_payload_once_but_count_bad_ones_for_every_reader():
    decodes = SharedDecodes(ShareMsg, agent_count=4, max_entries=2)
    good = encode(share(0, 1))
    a, b = Counters(), Counters()
    first, second = decodes.decode_counted(good, a), decodes.decode_counted(bytes(good), b)
    assert first is second and first.seq == 1 and decodes.decoded == 1
    for counters in (a, b):
        assert decodes.decode_counted(b"junk", counters) is None
    assert a.decode_errors == b.decode_errors == 1 and decodes.decoded == 2
    outside = encode(ShareMsg(agent=9, step=1, seq=1, time_s=0.0, bearings=[]))
    assert decodes.decode_counted(outside, a) is None and a.rejected == 1
    assert decodes.decoded == 3  # the memo held two payloads: it started afresh
    assert not math.isnan(decodes.decode_counted(good, a).time_s) and decodes.decoded == 4
