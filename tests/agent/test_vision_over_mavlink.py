"""Vision over MAVLink on sim time, in one process and deterministic (the suite's load-free twin of `zenflock run
scenarios/vision7.toml --set agents.link="mavlink" --set agents.vehicle="quadrotor"`): the world renders each
simulated quadrotor's camera and stamps the frame on its autopilot's clock; each robot flies its autopilot over
MAVLink (pymavlink, UDP loopback), reads its frames through perception, rotates the bearings with the attitude its
autopilot reported for the exposure's instant (StateSensePairing, Vehicle.attitude_at) and closes the bearing
formation on them."""

from __future__ import annotations

import os
import socket
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from agent.control_stage import ControlStage
from agent.links import open_sensing
from agent.links.mavlink import MavlinkVehicle
from agent.neighbours import NeighbourTable
from agent.state_pairing import StateSensePairing
from control.formation_metrics import bearing_errors_deg
from deploy.run.plan import make_plan
from deploy.scenario import load_scenario
from sim.world_process import World
from transport.messages import Counters
from transport.session import SessionConfig

from tests.agent.conftest import link_context
from tests.agent.links.test_vision_stamps import _Item, _Transport as _AgentTransport
from tests.sim.test_world_stamps import _Transport as _WorldTransport

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
STEPS_PER_TICK = 1


def _free_udp_base(count: int) -> int:
    """A base port whose next `count` UDP ports are free now."""
    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base + count >= 65000:
            continue
        try:
            socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
            for k, sock in enumerate(socks):
                sock.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for sock in socks:
                sock.close()
    raise RuntimeError("no free UDP port range")


class _Robot:
    """One agent's stages, stepped by the test: its autopilot link, vision link, pairing and control stage."""

    def __init__(self, config, world: World) -> None:
        self.config = config
        clock = world._autopilots_now_s  # the agent's clock is the world's: the run is on sim time
        self.vehicle = MavlinkVehicle(config.mavlink_url, config.autopilot, Counters(), clock=clock,
                                      agent_id=config.agent_id)
        self.transport = _AgentTransport()
        ctx = link_context(self.transport, config.agent_id, config.count, swarm=config.swarm, sensing="vision",
                           marker_colours=config.marker_colours, marker_radius_m=config.marker_radius_m)
        ctx.vehicle = self.vehicle
        self.sensing = open_sensing("vision", ctx)
        self.pairing = StateSensePairing(self.vehicle.attitude_at)
        self.stage = ControlStage(config)
        self.table = NeighbourTable(tuple(sorted(config.neighbours)))
        self.paired_against_newest_deg: list[float] = []

    def feed(self, payloads: list[bytes]) -> None:
        inbox = self.transport.inboxes[f"zf/{self.config.swarm}/vehicle/{self.config.agent_id}/camera"]
        inbox.items.extend(_Item("camera", p) for p in payloads)

    def tick(self, time_s: float) -> None:
        self.vehicle.poll()
        self.sensing.poll()
        state, sense = self.vehicle.latest_state(), self.sensing.latest()
        if state is None or sense is None:
            return
        paired, sense = self.pairing.pair(state, sense)
        if sense.vehicle_time_s >= 0:
            between = paired.rotation_world_body.T @ state.rotation_world_body
            self.paired_against_newest_deg.append(float(np.degrees(np.arccos(np.clip((np.trace(between) - 1) / 2,
                                                                                      -1, 1)))))
        world = self.stage.bearings_world(paired, sense)
        obs, failure = self.stage.observe(time_s, paired, sense, world, self.table)
        command = self.stage.command(obs, self.table.live())
        if command.hold or failure:
            self.vehicle.send_velocity(np.zeros(3), command.yaw_rate_rps, step=0, time_s=time_s)
        else:
            self.vehicle.send_velocity(command.velocity_world_mps, command.yaw_rate_rps, step=0, time_s=time_s)


def test_vision_over_mavlink_closes_the_bearing_formation_on_sim_time():
    count = 4
    base = _free_udp_base(count)
    edges = [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3], [0, 3]]
    scenario = load_scenario(ROOT / "scenarios/vision7.toml", {
        "agents.count": count, "agents.link": "mavlink", "agents.vehicle": "quadrotor", "graph.edges": edges,
        "agents.mavlink_port_base": base, "formation.scale_m": 1.6, "seed": 2, "agents.initial_spread_m": 0.5})
    plan = make_plan(scenario, SessionConfig())
    transport = _WorldTransport()
    world = World(plan.world, transport)
    robots = [_Robot(config, world) for config in plan.agents]
    camera_keys = [f"zf/{plan.swarm}/vehicle/{i}/camera" for i in range(count)]
    try:
        world._started = True
        dt = plan.world.control_period_s
        errors = []
        for _ in range(int(round(20.0 / dt))):
            world._step_physics(dt)
            world.step_index += 1
            world._publish()
            for robot, key in zip(robots, camera_keys):
                robot.feed(transport.sent.pop(key, []))
                robot.tick(world.physics.time_s)
            errors.append(float(bearing_errors_deg(world.physics.positions_m(), plan.desired_m,
                                                   [tuple(e) for e in plan.edges]).max()))
        frames = sum(robot.sensing.frames for robot in robots)
        stamped = [d for robot in robots for d in robot.paired_against_newest_deg]
        print(f"final max bearing error {errors[-1]:.2f} deg; frames {frames}; paired vs newest attitude "
              f"p50 {np.median(stamped):.2f} max {max(stamped):.2f} deg")
        assert frames >= count * 0.8 * 20.0 * scenario.sensing.camera_hz
        assert len(stamped) > 0.9 * len(errors) * count  # the ticks ran on frames stamped on the autopilots' clocks
        assert max(errors[-int(round(2.0 / dt)):]) < 1.0  # converged, and held for the last 2 s
        assert errors[0] > 3.0  # it started out of formation
    finally:
        for robot in robots:
            robot.vehicle.close()
        world.close()
