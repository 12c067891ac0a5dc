"""The agent's failsafe states, driven through its control and actuate stages with a stand-in vehicle."""

import asyncio
import math

import numpy as np

from agent.agent import Agent, Mode
from agent.clock import Tick
from agent.config import AgentConfig
from agent.links import SharedSources
from agent.links.readings import NO_SENSING_STATS, Measurement, SenseReading, VehicleReading
from agent.shares import KeyShares
from transport.keys import Keys
from deploy.run.processes import free_tcp_port
from transport.messages import Counters
from transport.router import router_config
from transport.session import SessionConfig, Transport, open_raw_session


class FakeVehicle:
    status_reason = ""

    def __init__(self):
        self.link = True
        self.calls = []
        self.state = VehicleReading(0, 0.0, np.zeros(3), np.zeros(3), np.eye(3), True, False, False)

    async def connect(self, timeout_s): ...
    def poll(self): ...
    def latest_state(self): return self.state
    def attitude_at(self, vehicle_time_s): return None
    def link_ok(self, now): return self.link
    def send_velocity(self, v, yaw_rate, *, step, time_s): self.calls.append(("velocity", tuple(v)))
    def hold(self, *, step, time_s): self.calls.append(("hold",))
    def arm(self): ...
    def takeoff(self, altitude_m): ...
    def land(self): self.calls.append(("land",))
    def close(self): ...


class FakeSensing:
    def __init__(self):
        self.reading = None
        self.status_reason = ""

    def poll(self): ...
    def latest(self): return self.reading
    def stats(self): return NO_SENSING_STATS
    def close(self): ...


def make_agent(land_after_s=0.05):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_raw_session(router_config([endpoint]))
    loop = asyncio.new_event_loop()
    transport = Transport(SessionConfig(connect=(endpoint,)), loop)
    desired = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    cfg = AgentConfig(agent_id=0, swarm="fs", count=3, neighbours=(1, 2), desired_positions_m=desired,
                      lockstep=True, land_after_link_loss_s=land_after_s)
    vehicle, sensing = FakeVehicle(), FakeSensing()
    shares = KeyShares(transport, Keys(cfg.swarm), agent_count=cfg.count, lockstep=cfg.lockstep)
    agent = Agent(cfg, transport, vehicle, sensing, shares=shares, shared=SharedSources(), wakeup=asyncio.Event(),
                  counters=Counters())

    def close():
        transport.close()
        loop.close()
        router.close()
    agent.loop = loop
    return agent, vehicle, sensing, close


def step(agent, k, t):
    agent._step(Tick(k, t))


def test_runs_holds_on_stale_neighbours_and_lands_after_lost_link():
    agent, vehicle, sensing, close = make_agent()
    try:
        sensing.reading = SenseReading(0, 0.0, (Measurement(1, np.array([0.0, 1.0, 0.0]), math.nan),
                                                Measurement(2, np.array([1.0, 0.0, 0.0]), math.nan)))
        step(agent, 0, 0.0)
        assert agent.mode is Mode.RUNNING and vehicle.calls[-1][0] == "velocity"
        sensing.reading = SenseReading(1, 2.0, sensing.reading.measurements)
        step(agent, 1, 2.0)  # fresh measurements, but no share from the neighbours for 2 s > staleness 1 s
        assert agent.mode is Mode.HOLDING and "stale" in agent.hold_reason and vehicle.calls[-1] == ("hold",)
        vehicle.link = False
        step(agent, 2, 2.05)
        assert agent.mode is Mode.HOLDING and agent.hold_reason == "vehicle link lost"
        import time
        time.sleep(0.1)
        step(agent, 3, 2.10)
        assert agent.mode is Mode.LANDING and vehicle.calls[-1] == ("land",)
        vehicle.link = True
        step(agent, 4, 2.15)  # landing is terminal: nothing overrides it
        assert agent.mode is Mode.LANDING and vehicle.calls[-1] == ("land",)
    finally:
        close()


def test_a_sensing_link_that_says_why_it_has_nothing_holds_with_its_reason_and_resumes():
    """A camera link's "camera stalled": the hold names it (not "no fresh measurements"), and running resumes when
    the link is fine again; the hold is a span in the status."""
    agent, vehicle, sensing, close = make_agent()
    try:
        sensing.reading = SenseReading(0, 0.0, (Measurement(1, np.array([0.0, 1.0, 0.0]), math.nan),
                                                Measurement(2, np.array([1.0, 0.0, 0.0]), math.nan)))
        step(agent, 0, 0.0)
        assert agent.mode is Mode.RUNNING
        sensing.status_reason = "camera stalled"
        step(agent, 1, 0.05)
        assert agent.mode is Mode.HOLDING and agent.hold_reason == "camera stalled"
        assert vehicle.calls[-1] == ("hold",)
        sensing.status_reason = ""
        sensing.reading = SenseReading(2, 0.1, sensing.reading.measurements)
        step(agent, 2, 0.1)
        assert agent.mode is Mode.RUNNING and vehicle.calls[-1][0] == "velocity"
        assert [h.reason for h in agent._holds_for_status(0.1)] == ["camera stalled"]
    finally:
        close()


def test_no_measurements_hold():
    agent, vehicle, sensing, close = make_agent()
    try:
        step(agent, 0, 0.0)
        assert agent.mode is Mode.HOLDING and agent.hold_reason == "no fresh measurements"
    finally:
        close()


def test_while_connecting_the_status_reason_says_what_the_vehicle_waits_for():
    agent, vehicle, sensing, close = make_agent()
    published: list[tuple[str, str]] = []
    agent._publish_status = lambda tick, final=False: published.append((agent.mode.value, agent.hold_reason))
    period_s = 1.0 / agent.config.status_hz

    async def connect(timeout_s):  # an autopilot still without its position estimate for 2.5 status periods
        vehicle.status_reason = "waiting for a position estimate (EKF flags 0x0001, need 0x10)"
        await asyncio.sleep(2.5 * period_s)
        vehicle.status_reason = ""

    vehicle.connect = connect
    try:
        agent.loop.run_until_complete(agent.connect_vehicle(10.0))
    finally:
        close()
    assert len(published) >= 2 and all(r.startswith("waiting for a position estimate") for _, r in published)
    assert agent.hold_reason == ""
