"""`bench vehicle`'s drivers: a setpoint program flown through the links an agent uses, the state recorded as it came back.

Three vehicles, vehicle a stepping along world axis a (x, y, z) at once. `drive_world` starts a router and the world
process and plays the agents itself, on their own vehicle links: over Zenoh in lockstep (deterministic), or over
MAVLink in realtime (autopilots keep wall time). `drive_mavlink_lockstep` runs the world's physics and MAVLink
endpoints in this process on sim time, the same endpoint and link code over loopback UDP, step by step.
"""

from __future__ import annotations

import asyncio
import math
import socket
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

AXES = "xyz"
BENCH_ALTITUDE_M = 3.0
BENCH_POSITIONS_M = ((0.0, 0.0, 0.0), (5.0, 0.0, 0.0), (0.0, 5.0, 0.0))  # above altitude_m, far enough apart
START_TIMEOUT_S = 90.0      # processes up and the vehicles reporting (a loaded machine imports MuJoCo slowly)
STEP_TIMEOUT_S = 10.0       # lockstep: one step's state back
MAVLINK_SLICE_S = 0.025     # the world serves its MAVLink endpoints every 25 ms of sim time (20 Hz steps in 2)


@dataclass(frozen=True)
class Program:
    """The setpoint every vehicle follows along its axis (m/s), as a function of time from the start."""

    step_start_s: float = 0.5
    step_hold_s: float = 3.0
    rest_s: float = 2.0
    sine_amplitude_mps: float = 0.2
    sines: tuple[tuple[float, int], ...] = ((0.5, 3), (1.0, 3), (2.0, 3))  # (frequency Hz, periods)

    @property
    def step_end_s(self) -> float:
        return self.step_start_s + self.step_hold_s

    def sine_windows(self) -> list[tuple[float, float, float]]:
        """(frequency, start s, end s) of each sine segment, in order."""
        windows, t = [], self.step_end_s + self.rest_s
        for frequency_hz, periods in self.sines:
            windows.append((frequency_hz, t, t + periods / frequency_hz))
            t += periods / frequency_hz
        return windows

    @property
    def duration_s(self) -> float:
        windows = self.sine_windows()
        return (windows[-1][2] if windows else self.step_end_s + self.rest_s) + 0.5

    def setpoint_mps(self, time_s: float) -> float:
        if self.step_start_s <= time_s < self.step_end_s:
            return 1.0
        for frequency_hz, start_s, end_s in self.sine_windows():
            if start_s <= time_s < end_s:
                return self.sine_amplitude_mps * math.sin(2.0 * math.pi * frequency_hz * (time_s - start_s))
        return 0.0


QUICK_PROGRAM = Program(step_hold_s=2.0, rest_s=1.0, sines=((1.0, 2), (2.0, 2)))  # --quick: no 0.5 Hz sine


@dataclass
class Trace:
    """One vehicle's run: the states that came back and the setpoints sent, each on the world's sim time (s)."""

    axis: int
    time_s: list[float] = field(default_factory=list)
    velocity_mps: list[tuple[float, float, float]] = field(default_factory=list)
    command_time_s: list[float] = field(default_factory=list)
    command_mps: list[float] = field(default_factory=list)  # along the vehicle's axis

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(time, velocity along the axis, the setpoint in force at each sample: the last one sent at or before it)."""
        time_s = np.array(self.time_s)
        velocity = np.array(self.velocity_mps)[:, self.axis]
        commands_t, commands = np.array(self.command_time_s), np.array(self.command_mps)
        index = np.searchsorted(commands_t, time_s + 1e-9, side="right") - 1
        setpoint = np.where(index >= 0, commands[np.maximum(index, 0)], 0.0)
        return time_s, velocity, setpoint


def scenario_text(vehicle: str, link: str, rate_hz: float, duration_s: float, port_base: int) -> str:
    """The bench's scenario: three vehicles, far apart; the law never runs (the bench plays the agents)."""
    mode = "realtime" if link == "mavlink" else "lockstep"
    mavlink = f'link = "mavlink"\nautopilot = "ardupilot"\nmavlink_port_base = {port_base}\n' if link == "mavlink" else ""
    points = [list(p) for p in BENCH_POSITIONS_M]
    return f"""name = "bench-vehicle"
seed = 1
duration_s = {duration_s}
dimension = 3
mode = "{mode}"
[agents]
count = 3
vehicle = "{vehicle}"
initial = {points}
altitude_m = {BENCH_ALTITUDE_M}
{mavlink}[graph]
edges = "complete"
[formation]
shape = "points"
points = {points}
[control]
rate_hz = {rate_hz}
[world]
record = false
"""


def free_udp_port_base(count: int = 3, attempts: int = 50) -> int:
    """A port p with p .. p + count - 1 free for UDP on 127.0.0.1 now (the MAVLink links listen there)."""
    rng = np.random.default_rng()
    for _ in range(attempts):
        base = int(rng.integers(20000, 60000))
        sockets = []
        try:
            for port in range(base, base + count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sockets.append(s)
                s.bind(("127.0.0.1", port))
            return base
        except OSError:
            continue
        finally:
            for s in sockets:
                s.close()
    raise RuntimeError(f"no {count} consecutive free UDP ports found in {attempts} tries")


def drive_world(vehicle: str, link: str, program: Program, rate_hz: float = 20.0,
                out_dir: Path | None = None) -> list[Trace]:
    """Start a router and the world process, fly the program on the agents' own links, return one trace per axis."""
    from deploy.run.plan import make_plan
    from deploy.run.processes import ProcessGroup, free_tcp_port, until_listening
    from deploy.scenario import load_scenario
    from transport.session import SessionConfig

    out_dir = Path(out_dir or tempfile.mkdtemp(prefix="zenflock-bench-vehicle-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "scenario.toml"
    port_base = free_udp_port_base() if link == "mavlink" else 14550
    path.write_text(scenario_text(vehicle, link, rate_hz, program.duration_s + ENGAGE_S + 3.0, port_base))
    router = f"tcp/127.0.0.1:{free_tcp_port()}"
    plan = make_plan(load_scenario(path), SessionConfig(connect=(router,)))
    procs = ProcessGroup(out_dir / "logs")

    async def main() -> list[Trace]:
        if not await until_listening(router, procs.spawn("router", ["router", "--listen", router]).popen):
            raise RuntimeError(f"bench vehicle: the router did not listen on {router} (logs in {out_dir})")
        procs.spawn("world", ["world", "--scenario", str(path), "--router", router])
        if link == "mavlink":
            return await _fly_mavlink_realtime(plan, program, rate_hz)
        return await _fly_zenoh_lockstep(plan, program)

    try:
        return asyncio.run(main())
    finally:
        procs.close()


async def _fly_zenoh_lockstep(plan, program: Program) -> list[Trace]:
    """Lockstep: the world waits for our command of step k (we hold its agents' liveliness), then steps."""
    from agent.links import LinkContext, open_vehicle
    from transport.bridge import pump_until
    from transport.keys import Keys
    from transport.messages import Counters, OpsMsg, encode
    from transport.session import Transport

    transport = Transport(plan.world.session, asyncio.get_running_loop())
    try:
        wakeup = asyncio.Event()
        keys = Keys(plan.world.swarm)
        vehicles = [open_vehicle(cfg.vehicle_link, LinkContext(transport, cfg, Counters(), wakeup))
                    for cfg in plan.agents]
        for cfg in plan.agents:
            transport.liveliness_token(keys.agent_alive(cfg.agent_id))

        def poll() -> None:
            for v in vehicles:
                v.poll()

        def states_at(step: int) -> bool:
            return all(v.latest_state() is not None and v.latest_state().step >= step for v in vehicles)

        if not await pump_until(poll, lambda: states_at(0), START_TIMEOUT_S, wakeup=wakeup):
            raise RuntimeError(f"bench vehicle: no state from the world within {START_TIMEOUT_S:.0f} s")
        transport.publisher(keys.ops("start")).put(encode(OpsMsg(verb="start")))
        traces = [Trace(axis) for axis in range(3)]
        steps = round(program.duration_s / plan.world.control_period_s)
        for k in range(steps):
            if not await pump_until(poll, lambda: states_at(k), STEP_TIMEOUT_S, wakeup=wakeup):
                raise RuntimeError(f"bench vehicle: no state of step {k} within {STEP_TIMEOUT_S:.0f} s")
            for vehicle, trace in zip(vehicles, traces):
                state = vehicle.latest_state()
                _record(trace, state.time_s, state.velocity_world_mps)
                _command(vehicle, trace, program, state.time_s, step=k)
        transport.publisher(keys.ops("stop")).put(encode(OpsMsg(verb="stop")))
        await asyncio.sleep(0.1)  # let the stop leave before the session closes
        return traces
    finally:
        transport.close()


def _record(trace: Trace, time_s: float, velocity) -> None:
    if not trace.time_s or time_s > trace.time_s[-1]:
        trace.time_s.append(float(time_s))
        trace.velocity_mps.append(tuple(float(v) for v in velocity))


def _command(vehicle, trace: Trace, program: Program, time_s: float, step: int, program_time_s: float | None = None,
             command_time_s: float | None = None) -> None:
    value = program.setpoint_mps(time_s if program_time_s is None else program_time_s)
    velocity = np.zeros(3)
    velocity[trace.axis] = value
    vehicle.send_velocity(velocity, 0.0, step=step, time_s=time_s)
    trace.command_time_s.append(float(time_s if command_time_s is None else command_time_s))
    trace.command_mps.append(value)


TELEMETRY_PERIOD_S = 0.04  # the endpoints' LOCAL_POSITION_NED at 25 Hz, as the bench asks
ENGAGE_S = 1.5  # MAVLink: zero setpoints stream this long first, so every autopilot is in GUIDED when the program starts


def setpoint_sim_time_s(stamp_s: float, stamp_wall_s: float, now_wall_s: float) -> float:
    """A setpoint's time on the world's clock: the newest telemetry stamp plus the wall time since it arrived, no
    further than one telemetry period. A world starved of CPU does not step meanwhile, so its clock stands where its
    last report was (unbounded, setpoints were stamped up to 0.4 s after the world applied them on a loaded machine,
    and the response led its setpoint)."""
    return stamp_s + min(max(now_wall_s - stamp_wall_s, 0.0), TELEMETRY_PERIOD_S)


async def _fly_mavlink_realtime(plan, program: Program, rate_hz: float) -> list[Trace]:
    """Realtime over MAVLink: setpoints at the agent's rate on wall time; telemetry stamped with the autopilot's clock.

    A setpoint's sim time is the autopilot clock at the moment it was sent: the newest telemetry stamp plus the wall
    time since it arrived, at most one telemetry period (the boot clock runs with the world's sim time, ahead by the
    time waited before the start).
    """
    from agent.links.mavlink import MavlinkVehicle
    from transport.keys import Keys
    from transport.messages import Counters, OpsMsg, encode
    from transport.session import Transport

    transport = Transport(plan.world.session, asyncio.get_running_loop())
    vehicles = [MavlinkVehicle(cfg.mavlink_url, cfg.autopilot, Counters(), agent_id=cfg.agent_id)
                for cfg in plan.agents]
    try:
        start = transport.publisher(Keys(plan.world.swarm).ops("start"))
        await asyncio.gather(*(v.connect(START_TIMEOUT_S) for v in vehicles))
        start.put(encode(OpsMsg(verb="start")))
        traces = [Trace(axis) for axis in range(3)]
        anchor: tuple[float, float] | None = None  # (newest telemetry stamp, wall time it arrived): one world clock
        period_s = 1.0 / rate_hz
        next_tick, tick, program_start_s = time.monotonic(), 0, None
        deadline = time.monotonic() + 3.0 * (ENGAGE_S + program.duration_s) + START_TIMEOUT_S
        while time.monotonic() < deadline:
            now = time.monotonic()
            for vehicle, trace in zip(vehicles, traces):
                vehicle.poll()
                state = vehicle.latest_state()
                if state is not None:
                    if anchor is None or state.time_s > anchor[0]:
                        anchor = (state.time_s, now)
                    _record(trace, state.time_s, state.velocity_world_mps)
            if now >= next_tick and anchor is not None:
                sim_s = setpoint_sim_time_s(anchor[0], anchor[1], now)
                if program_start_s is None:
                    program_start_s = sim_s + ENGAGE_S
                program_time_s = sim_s - program_start_s
                if program_time_s >= program.duration_s:
                    break
                for vehicle, trace in zip(vehicles, traces):
                    if program_time_s < 0.0:
                        vehicle.send_velocity(np.zeros(3), 0.0, step=tick, time_s=sim_s)
                    else:
                        _command(vehicle, trace, program, sim_s, tick, program_time_s=program_time_s)
                tick += 1
                next_tick = max(next_tick + period_s, now)  # a late tick is not made up with a burst
            await asyncio.sleep(0.002)  # poll interval of this bounded loop: telemetry arrives at 25 Hz
        else:
            raise RuntimeError("bench vehicle: the world's clock did not run through the program in time")
        transport.publisher(Keys(plan.world.swarm).ops("stop")).put(encode(OpsMsg(verb="stop")))
        await asyncio.sleep(0.1)
        return [_shift(trace, program_start_s) for trace in traces]
    finally:
        for vehicle in vehicles:
            vehicle.close()
        transport.close()


def _shift(trace: Trace, t0: float) -> Trace:
    """Times from the program's start, so every driver's traces share one time axis."""
    return Trace(trace.axis, [t - t0 for t in trace.time_s], trace.velocity_mps,
                 [t - t0 for t in trace.command_time_s], trace.command_mps)


def drive_mavlink_lockstep(program: Program, rate_hz: float = 20.0, autopilot: str = "ardupilot") -> list[Trace]:
    """The world's physics and MAVLink endpoints here, on sim time: the agents' MavlinkVehicle links over loopback UDP.

    Each control step: the links take in telemetry and send the program's setpoints; then the physics advances in
    25 ms slices, the endpoints served after each (as the world process does). Deterministic: nothing waits on wall
    time.
    """
    from agent.links.mavlink import MavlinkVehicle
    from deploy.run.plan import make_plan
    from deploy.scenario import load_scenario
    from sim.mavlink_endpoint import MavlinkEndpoint
    from sim.world_process import build_physics
    from transport.messages import Counters
    from transport.session import SessionConfig

    with tempfile.TemporaryDirectory(prefix="zenflock-bench-vehicle-") as folder:
        path = Path(folder) / "scenario.toml"
        path.write_text(scenario_text("quadrotor", "mavlink", rate_hz, program.duration_s, free_udp_port_base()))
        plan = make_plan(load_scenario(path), SessionConfig())
    physics = build_physics(plan.world)
    clock = [0.0]
    endpoints = [MavlinkEndpoint(physics, i, url, autopilot) for i, url in enumerate(plan.world.mavlink_endpoints)]
    vehicles = [MavlinkVehicle(cfg.mavlink_url, autopilot, Counters(), agent_id=cfg.agent_id, clock=lambda: clock[0],
                               offboard_prestream_s=0.0) for cfg in plan.agents]
    period_s = 1.0 / rate_hz
    slices = max(1, round(period_s / MAVLINK_SLICE_S))
    traces = [Trace(axis) for axis in range(3)]
    try:
        def advance(duration_s: float) -> None:
            for _ in range(slices):
                physics.step(duration_s / slices)
                clock[0] = physics.time_s
                for endpoint in endpoints:
                    endpoint.poll(physics.time_s)
                for vehicle in vehicles:
                    vehicle.poll()

        for _ in range(round(ENGAGE_S / period_s)):  # links up, GUIDED engaged on a stream of zero setpoints
            for vehicle in vehicles:
                vehicle.send_velocity(np.zeros(3), 0.0, step=0, time_s=physics.time_s)
            advance(period_s)
        t0 = physics.time_s
        for k in range(round(program.duration_s / period_s)):
            for vehicle, trace in zip(vehicles, traces):
                state = vehicle.latest_state()
                _record(trace, state.time_s - t0, state.velocity_world_mps)
                _command(vehicle, trace, program, physics.time_s - t0, step=k)
            advance(period_s)
        return traces
    finally:
        for vehicle in vehicles:
            vehicle.close()
        for endpoint in endpoints:
            endpoint.close()
        physics.close()
