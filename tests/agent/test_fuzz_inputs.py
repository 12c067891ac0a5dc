"""100,000 hostile payloads per subscribed key type: nothing crashes, every one is counted, no NaN gets in."""

import asyncio
import math

import numpy as np
import pytest

from agent.agent import Agent
from agent.config import AgentConfig
from agent.links import LinkContext, SharedSources, open_sensing, open_vehicle
from agent.shares import KeyShares
from deploy.run.processes import free_tcp_port
from transport.bridge import Received
from transport.keys import Keys
from transport.messages import (SCHEMA_VERSION, ClockTick, CommandBatchMsg, CommandMsg, Counters, OpsMsg,
                                RelativeMeasurement, SensedRobot, SenseMsg, SharedBearing, ShareMsg, VehicleStateMsg,
                                encode)
from transport.router import router_config
from transport.session import SessionConfig, Transport, open_raw_session

N = 100_000
BAD_FLOATS = (math.nan, math.inf, -math.inf, 1e300, -1e12)


def hostile(rng: np.random.Generator, good, make_bad) -> tuple[list[bytes], int]:
    """N payloads: random bytes, well-formed-but-bad messages, and a few good ones; returns (payloads, bad)."""
    payloads, bad = [], 0
    for k in range(N):
        r = k % 10
        if r == 0:
            payloads.append(encode(good(k)))
            continue
        bad += 1
        if r < 6:
            payloads.append(rng.bytes(int(rng.integers(0, 300))))
        else:
            payloads.append(encode(make_bad(k, rng)))
    return payloads, bad


def wrong_version(msg):
    msg.v = SCHEMA_VERSION + 7
    return msg


@pytest.fixture(scope="module")
def agent_parts():
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_raw_session(router_config([endpoint]))
    loop = asyncio.new_event_loop()
    transport = Transport(SessionConfig(connect=(endpoint,)), loop)
    keys = Keys("fuzz")
    counters, wakeup = Counters(), asyncio.Event()
    desired = tuple((math.cos(a), math.sin(a), 0.0) for a in np.linspace(0, 2 * np.pi, 7, endpoint=False))
    config = AgentConfig(agent_id=1, swarm="fuzz", count=7, neighbours=(0, 2), desired_positions_m=desired)
    shared = SharedSources()
    ctx = LinkContext(transport, config, counters, wakeup, shared)
    vehicle, sensing = open_vehicle("sim", ctx), open_sensing("geometric", ctx)
    shares = shared.get("shares", lambda: KeyShares(transport, keys, agent_count=7, lockstep=True))
    agent = Agent(config, transport, vehicle, sensing, shares=shares, shared=shared, wakeup=wakeup,
                  counters=counters)
    yield agent, vehicle, sensing, counters, keys
    transport.close()
    loop.close()
    router.close()


def errors(counters):
    return counters.decode_errors + counters.rejected


@pytest.mark.slow
def test_shares(agent_parts):
    agent, _, _, counters, keys = agent_parts
    rng = np.random.default_rng(1)

    def good(k):
        return ShareMsg(agent=0, step=k, seq=k + 1, time_s=0.05 * k,
                        bearings=[SharedBearing(neighbour=1, bearing_world=(1.0, 0.0, 0.0))])

    def bad(k, rng):
        choice = k % 4
        if choice == 0:
            return ShareMsg(agent=0, step=k, seq=k, time_s=float(rng.choice(BAD_FLOATS)), bearings=[])
        if choice == 1:
            return ShareMsg(agent=0, step=k, seq=k, time_s=0.0,
                            bearings=[SharedBearing(neighbour=1, bearing_world=(math.nan, 0.0, 0.0))])
        if choice == 2:
            return ShareMsg(agent=5, step=k, seq=k, time_s=0.0, bearings=[])  # wrong sender for the key
        return wrong_version(good(k))

    payloads, n_bad = hostile(rng, good, bad)
    before = errors(counters)
    inbox = agent._following.inbox
    for start in range(0, N, 64):  # as they would arrive between two polls of the process's shares
        for p in payloads[start:start + 64]:
            inbox.push(Received(keys.agent_share(0), p, 0.0))
        agent.shares.poll()
    assert errors(counters) - before == n_bad
    for share in agent.faults.release(1e9):
        assert all(math.isfinite(c) for b in share.bearings for c in b.bearing_world)


@pytest.mark.slow
def test_vehicle_state_and_sense(agent_parts):
    _, vehicle, sensing, counters, keys = agent_parts
    rng = np.random.default_rng(2)

    def good_state(k):
        return VehicleStateMsg(agent=1, step=k, time_s=0.05 * k, position_m=(1.0, 2.0, 0.0),
                               velocity_world_mps=(0.0, 0.0, 0.0), quaternion_wxyz=(1.0, 0.0, 0.0, 0.0),
                               angular_velocity_body_rps=(0.0, 0.0, 0.0), specific_force_body_mps2=(0.0, 0.0, 9.8))

    def bad_state(k, rng):
        msg = good_state(k)
        choice = k % 4
        if choice == 0:
            msg.position_m = (float(rng.choice(BAD_FLOATS)), 0.0, 0.0)
        elif choice == 1:
            msg.quaternion_wxyz = (0.0, 0.0, 0.0, 0.0)
        elif choice == 2:
            msg.agent = 4  # not this vehicle
        else:
            msg = wrong_version(msg)
        return msg

    def good_sense(k):
        return SenseMsg(agent=1, step=k, time_s=0.05 * k,
                        measurements=[RelativeMeasurement(neighbour=0, bearing_body=(0.0, 1.0, 0.0))],
                        proximity=[SensedRobot(neighbour=0, bearing_body=(0.0, 1.0, 0.0), range_m=1.0)])

    def bad_sense(k, rng):
        choice = k % 4
        if choice == 3:  # one bad proximity entry: dropped and counted alone, the rest of the sense taken
            return SenseMsg(agent=1, step=k, time_s=0.0, measurements=[
                RelativeMeasurement(neighbour=0, bearing_body=(1.0, 0.0, 0.0))], proximity=[
                SensedRobot(neighbour=0, bearing_body=(1.0, 0.0, 0.0), range_m=float(rng.choice(BAD_FLOATS)))])
        if choice == 0:
            return SenseMsg(agent=1, step=k, time_s=0.0, measurements=[
                RelativeMeasurement(neighbour=0, bearing_body=(0.0, 0.0, 0.0))])
        if choice == 1:
            return SenseMsg(agent=1, step=k, time_s=0.0, measurements=[
                RelativeMeasurement(neighbour=9, bearing_body=(1.0, 0.0, 0.0))])
        return SenseMsg(agent=1, step=k, time_s=0.0, measurements=[
            RelativeMeasurement(neighbour=0, bearing_body=(1.0, 0.0, 0.0), range_m=math.inf)])

    for source, inbox_key, good, bad in ((vehicle, keys.vehicle_state(1), good_state, bad_state),
                                         (sensing, keys.vehicle_sense(1), good_sense, bad_sense)):
        payloads, n_bad = hostile(rng, good, bad)
        before = errors(counters)
        for start in range(0, N, 8):  # the inbox holds 8: poll as a tick would
            for p in payloads[start:start + 8]:
                source._inbox.push(Received(inbox_key, p, 0.0))
            source.poll()
        assert errors(counters) - before == n_bad
    state, sense = vehicle.latest_state(), sensing.latest()
    assert np.all(np.isfinite(state.position_m)) and np.all(np.isfinite(state.rotation_world_body))
    assert all(np.all(np.isfinite(m.bearing_body)) for m in sense.measurements)
    assert all(np.all(np.isfinite(m.bearing_body)) and math.isfinite(m.range_m) for m in sense.proximity)


@pytest.mark.slow
def test_clock_and_ops(agent_parts):
    agent, _, _, counters, keys = agent_parts
    rng = np.random.default_rng(3)
    for kind, good, bad in (
        ("clock", lambda k: ClockTick(step=k, time_s=0.05 * k, dt_s=0.05),
         lambda k, rng: ClockTick(step=k, time_s=float(rng.choice(BAD_FLOATS)), dt_s=0.05) if k % 2
         else ClockTick(step=k, time_s=0.0, dt_s=0.0)),
        ("ops", lambda k: OpsMsg(verb="noop"),
         lambda k, rng: OpsMsg(verb="leader", velocity_world_mps=(math.nan, 0.0, 0.0)) if k % 2
         else OpsMsg(verb="stop", agents=[-1])),
    ):
        payloads, n_bad = hostile(rng, good, bad)
        before = errors(counters)
        for start in range(0, N, 16):
            for p in payloads[start:start + 16]:
                if kind == "clock":
                    agent._clock_in._ticks._inbox.push(Received(keys.world_clock(), p, 0.0))  # the process's
                else:
                    agent._ops_in.push(Received(keys.ops("x"), p, 0.0))
            agent._pump()
        assert errors(counters) - before == n_bad
    assert not agent._stop.is_set()  # no hostile "stop" got through
    assert agent._leader_velocity is None


@pytest.mark.slow
def test_world_commands(loopback_router):
    from sim.world_config import WorldConfig
    from sim.world_process import World
    endpoint = loopback_router
    loop = asyncio.new_event_loop()
    transport = Transport(SessionConfig(connect=(endpoint,)), loop)
    config = WorldConfig(swarm="fuzz", vehicle="point", initial_positions_m=tuple((float(i), 0.0, 0.0) for i in range(3)),
                         neighbours=((1,), (0, 2), (1,)), lockstep=False, session=SessionConfig(connect=(endpoint,)))
    world = World(config, transport)
    try:
        rng = np.random.default_rng(4)

        def good(k):
            return CommandMsg(agent=1, step=k, time_s=0.0, velocity_world_mps=(0.1, 0.0, 0.0))

        def bad(k, rng):
            if k % 3 == 0:
                return CommandMsg(agent=1, step=k, time_s=0.0, velocity_world_mps=(float(rng.choice(BAD_FLOATS)), 0.0, 0.0))
            if k % 3 == 1:
                return CommandMsg(agent=2, step=k, time_s=0.0)  # on vehicle 1's key
            return CommandMsg(agent=1, step=k, time_s=0.0, mode="self-destruct")

        payloads, n_bad = hostile(rng, good, bad)
        for p in payloads:
            world._take_command("zf/fuzz/vehicle/1/cmd", p)
        assert world.status.decode_errors + world.status.rejected == n_bad
        world.physics.step(0.05)
        assert np.all(np.isfinite(world.physics.positions_m()))
    finally:
        world.close()
        transport.close()
        loop.close()


def test_world_command_batches(loopback_router):
    """A process of several agents sends its setpoints in one batch: a bad batch is counted once, a bad setpoint
    inside a good batch once, and the good setpoints still apply."""
    from sim.world_config import WorldConfig
    from sim.world_process import World
    endpoint = loopback_router
    loop = asyncio.new_event_loop()
    transport = Transport(SessionConfig(connect=(endpoint,)), loop)
    config = WorldConfig(swarm="fuzz", vehicle="point", initial_positions_m=tuple((float(i), 0.0, 0.0) for i in range(3)),
                         neighbours=((1,), (0, 2), (1,)), lockstep=False, session=SessionConfig(connect=(endpoint,)),
                         vehicle_batches=((0, 2),))
    world = World(config, transport)
    try:
        rng = np.random.default_rng(5)

        def cmd(i, vx=0.1):
            return CommandMsg(agent=i, step=1, time_s=0.0, velocity_world_mps=(vx, 0.0, 0.0))

        n_bad = 0
        for k in range(20_000):
            r = k % 5
            if r == 0:
                payload = encode(CommandBatchMsg(first=0, last=2, commands=[cmd(0), cmd(1), cmd(2)]))
            elif r == 1:
                payload, n_bad = rng.bytes(int(rng.integers(0, 300))), n_bad + 1
            elif r == 2:  # a batch that names another span than its key's
                payload, n_bad = encode(CommandBatchMsg(first=0, last=1, commands=[cmd(0)])), n_bad + 1
            elif r == 3:  # one setpoint for a vehicle outside the swarm: only it is dropped
                payload, n_bad = encode(CommandBatchMsg(first=0, last=2, commands=[cmd(2), cmd(7)])), n_bad + 1
            else:  # a non-finite setpoint fails the whole batch's schema
                payload = encode(CommandBatchMsg(first=0, last=2, commands=[cmd(1, float(rng.choice(BAD_FLOATS)))]))
                n_bad += 1
            world._take_command("zf/fuzz/batch/0-2/cmd", payload)
        assert world.status.decode_errors + world.status.rejected == n_bad
        world._apply_velocities()
        world.physics.step(1.0)
        positions = world.physics.positions_m()
        assert np.all(np.isfinite(positions))
        np.testing.assert_allclose(positions[:, 0] - np.arange(3), 0.1, atol=0.02)  # every vehicle took 0.1 m/s
    finally:
        world.close()
        transport.close()
        loop.close()
