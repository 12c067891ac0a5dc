"""One robot: sense -> estimate -> control -> actuate on a clock, with its failsafes as explicit states."""

from __future__ import annotations

import asyncio
import collections
import enum
import logging
import time
from typing import NamedTuple

import numpy as np

from agent.algorithm import Observation
from agent.clock import SimClock, Tick, WallClock
from agent.clock_ticks import ClockTicks
from agent.config import AgentConfig
from agent.control_stage import Command, ControlStage
from agent.links import SharedSources
from agent.links.readings import SenseReading, Sensing, Vehicle, VehicleReading
from agent.links.receive_checks import quaternion_wxyz
from agent.neighbours import NeighbourTable
from agent.shares import Shares
from agent.state_pairing import StateSensePairing
from control.leader import leader_velocity
from control.saturation import saturate_speed
from transport.bridge import pump_until
from transport.faults import FaultLayer
from transport.keys import Keys
from transport.messages import (Counters, HoldSpan, OpsMsg, SharedBearing, ShareMsg, StatusMsg,
                                VehicleStateMsg, decode_counted, encode)
from transport.session import Transport


log = logging.getLogger(__name__)

TAKEOFF_TIMEOUT_S = 60.0   # external vehicles: arm and climb to the take-off altitude within this
LANDING_TIMEOUT_S = 60.0   # ... and land and disarm after the run within this
RARE_KEYS_EVERY = 4  # wall clock: liveliness and ops (stop, leader, partition) taken in at 1/4 of the loop rate
LOOP_TIMES_KEPT = 200  # status reports the median and max loop time of the last this many ticks (10 s at 20 Hz)


def _median_of_sorted(values: list[float]) -> float:
    n = len(values)
    return values[n // 2] if n % 2 else 0.5 * (values[n // 2 - 1] + values[n // 2])


def _resolve(future: asyncio.Future) -> None:
    if not future.done():
        future.set_result(None)


class StepInputs(NamedTuple):
    """One tick's inputs as the agent observed them: what the law and the share are made from."""

    state: VehicleReading | None
    sense: SenseReading | None
    world: list[tuple[float, float, float]] | None  # the measured bearings in the world frame
    obs: Observation | None
    failure: str  # why an estimator failed ("" when none did)


class Mode(enum.Enum):
    """The agent's failsafe states: one at a time, each with a reason."""

    STARTING = "starting"   # waiting for the vehicle's first state
    READY = "ready"         # vehicle reports, clock not started
    RUNNING = "running"     # the law drives the vehicle
    HOLDING = "holding"     # a failsafe holds position (stale neighbours, no measurements, lost link)
    LANDING = "landing"     # the vehicle link stayed lost for land_after_link_loss_s: land, and stay landed
    STOPPED = "stopped"


class Agent:
    """Runs one robot's loop. Give it a transport (possibly shared with other agents of its process), its links, and
    the process's share traffic (`shares`) and shared sources (`shared`, which hold `shares` and vehicle batches)."""

    def __init__(self, config: AgentConfig, transport: Transport, vehicle: Vehicle, sensing: Sensing,
                 *, shares: Shares, shared: SharedSources, wakeup: asyncio.Event, counters: Counters,
                 epoch_monotonic_s: float | None = None) -> None:
        self.config = config
        self.keys = Keys(config.swarm)
        self.transport = transport
        self.vehicle = vehicle
        self.sensing = sensing
        self.shares = shares
        self._shared = shared
        self.counters = counters
        self._wakeup = wakeup
        self.mode = Mode.STARTING
        self.hold_reason = ""
        self.table = NeighbourTable(tuple(sorted(config.neighbours)))
        self.faults = FaultLayer(config.agent_id, config.impairment, dict(config.link_impairments), config.seed)
        self.clock: SimClock | WallClock = (SimClock() if config.lockstep
                                              else WallClock(config.rate_hz, epoch_monotonic_s))
        self._dt_s = config.period_s  # lockstep: the world's step, as its clock ticks say
        self._stop = asyncio.Event()
        self.killed = False  # ops/fault kill (one agent of a batched process): gone without a word
        self._thawed = asyncio.Event()  # cleared while frozen (ops/fault freeze ... thaw)
        self._thawed.set()
        # the two as plain flags beside their events: a lockstep process asks each agent for them several times a step
        self.frozen = False
        self.stopping = False
        self._lease_timer: asyncio.TimerHandle | None = None  # frozen: when its liveliness lease runs out
        self._token_dropped = False
        self._tick_sleep: asyncio.Future | None = None
        self._seq = 0
        self._loop_ms: collections.deque[float] = collections.deque(maxlen=LOOP_TIMES_KEPT)
        self._step_s = 0.0  # a batched lockstep tick: the time of its first half (begin_lockstep_tick)
        self._started = False
        # statuses of one process's agents spread over the status period instead of all leaving in one tick; paced by
        # sim time in lockstep (a slow lockstep run would otherwise publish one nearly every tick), wall time otherwise
        spread_s = (config.agent_id % 10) / (10.0 * config.status_hz)
        self._next_status_s = spread_s if config.lockstep else time.monotonic() + spread_s
        self._last_state_step = self._last_sense_step = None
        self._link_lost_since: float | None = None
        self._holds: collections.deque[HoldSpan] = collections.deque(maxlen=16)  # closed holds after running
        self._hold_since: tuple[float, str] | None = None
        self._has_run = False
        self._leader_velocity = (np.array(config.leader_velocity_mps, dtype=float)
                                 if config.leader_velocity_mps is not None else None)
        self.stage = ControlStage(config)  # estimate and control: the plug-ins' own state lives there
        # the law's state and measurements from the same step (or, over MAVLink, the attitude of the measurement's instant)
        self._pairing = StateSensePairing(vehicle.attitude_at)
        self._final_deferred = config.takeoff_altitude_m > 0.0  # it lands first (land_vehicle)
        self._preparing = config.takeoff_altitude_m > 0.0  # starting until it has taken off
        self._reported_out = (transport.publisher(self.keys.vehicle_reported(config.agent_id))
                              if config.report_vehicle else None)
        self._subscribe()

    # ---------------------------------------------------------------- wiring
    def _subscribe(self) -> None:
        t, k, cfg = self.transport, self.keys, self.config
        # a lockstep agent waits for its inputs and is woken by each; a wall-clock agent drains them at its ticks
        w = self._wakeup if cfg.lockstep else None
        # the process's agents read one subscription to world/clock (agent.clock_ticks)
        self._clock_in = (self._shared.kept("clock_ticks", lambda: ClockTicks(t, k)).reader(w) if cfg.lockstep
                          else None)
        self._following = self.shares.follow(cfg.agent_id, cfg.neighbours, self._take_share, self.counters, w,
                                             deliver_many=self._take_shares if cfg.lockstep else None)
        alive, ops = f"{k.prefix}/agent/*", k.ops("**")
        if cfg.lockstep:
            self._alive_in = t.watch_liveliness(alive, maxlen=256, wakeup=w)
            self._ops_in = t.subscribe(ops, maxlen=32, wakeup=w)
        else:
            self._alive_in = t.poll_liveliness(alive, maxlen=256)
            self._ops_in = t.poll(ops, maxlen=32)
        self._status_out = t.publisher(k.agent_status(cfg.agent_id))
        t.liveliness_token(k.agent_alive(cfg.agent_id))

    async def connect_vehicle(self, timeout_s: float) -> None:
        """Wait for the vehicle (an autopilot: link, telemetry, position estimate) with what it still waits for in
        the status reason, reported at the status rate meanwhile; TimeoutError from the vehicle after `timeout_s`.
        With a take-off altitude (external vehicles on the ground), then take off to it: the agent reports
        `starting` until it is there, so the run starts with every vehicle in the air."""
        await self._reporting(self.vehicle.connect(timeout_s), lambda: self.vehicle.status_reason)
        altitude = self.config.takeoff_altitude_m
        if altitude > 0.0:
            await self._reporting(self.vehicle.arm_and_takeoff(altitude, timeout_s=TAKEOFF_TIMEOUT_S),
                                  lambda: f"taking off to {altitude:.2f} m")
        self._preparing = False

    async def land_vehicle(self, timeout_s: float = LANDING_TIMEOUT_S) -> None:
        """External vehicles, after the run: land and disarm (reason `landing` meanwhile), then the final status,
        whose reason says how it ended ("landed and disarmed", or why the landing failed, also logged)."""
        try:
            await self._reporting(self.vehicle.land_and_disarm(timeout_s=timeout_s), lambda: "landing")
            outcome = "landed and disarmed"
        except Exception as exc:  # noqa: BLE001 - the final status must still go out
            log.error("agent %d: landing failed: %s", self.config.agent_id, exc)
            outcome = f"landing failed: {exc}"[:200]
        self._final_deferred = False
        self.hold_reason = outcome
        self.finish()

    async def _reporting(self, work, reason) -> None:
        """Await `work`, publishing the status (reason()) at the status rate meanwhile."""
        running = asyncio.ensure_future(work)
        try:
            while not (await asyncio.wait({running}, timeout=1.0 / self.config.status_hz))[0]:
                self.hold_reason = reason()
                self._publish_status(Tick(-1, 0.0))
            running.result()
        finally:
            running.cancel()
            self.hold_reason = ""

    # ---------------------------------------------------------------- faults on one agent of a process
    def kill(self) -> None:
        """Die as a killed process would (agent.agent_faults): no more commands, shares or statuses, the liveliness
        token dropped (the world and the supervisor see it go), nothing taken in; the process and its other agents
        go on."""
        self.killed = True
        if self._lease_timer is not None:
            self._lease_timer.cancel()
        self.transport.drop_liveliness_token(self.keys.agent_alive(self.config.agent_id))
        self.shares.unfollow(self._following)
        for inbox in (self._clock_in, self._alive_in, self._ops_in):
            if inbox is not None:
                inbox.close()
        self._thawed.set()
        self.frozen = False
        self.stop()

    def freeze(self) -> None:
        """Stop responding, as a stopped (SIGSTOP) process: no ticks, commands, shares or statuses until `thaw()`;
        what arrives meanwhile waits (bounded) as it would in a frozen process. Its liveliness token goes when the
        session's lease (SessionConfig.lease_ms, wall time) runs out, as the router drops a stopped process's, and
        comes back at `thaw()` (the supervisor sees a death and a rejoin, as for a stopped process)."""
        if self.frozen or self.killed:
            return
        self._thawed.clear()
        self.frozen = True
        self._lease_timer = asyncio.get_running_loop().call_later(self.transport.config.lease_ms / 1000.0,
                                                                 self._lease_ran_out)

    def _lease_ran_out(self) -> None:
        if self.frozen and not self.killed:
            self.transport.drop_liveliness_token(self.keys.agent_alive(self.config.agent_id))
            self._token_dropped = True

    def thaw(self) -> None:
        if self._lease_timer is not None:
            self._lease_timer.cancel()
            self._lease_timer = None
        if self._token_dropped and not self.killed:
            self.transport.liveliness_token(self.keys.agent_alive(self.config.agent_id))
        self._token_dropped = False
        self._thawed.set()
        self.frozen = False
        self._wakeup.set()

    def stop(self) -> None:
        self.stopping = True
        self._stop.set()
        self._wakeup.set()
        if self._tick_sleep is not None and not self._tick_sleep.done():
            self._tick_sleep.set_result(None)  # a wall-clock agent asleep until its next tick wakes now

    async def _sleep_to_next_tick(self) -> None:
        """Sleep until the wall clock's next tick: one loop timer and one future, woken early by `stop()`.

        Cheaper per tick than `wait_event(self._stop, delay)` (no timeout context, no Event waiter).
        """
        delay_s = self.clock.delay_to_next_s()
        if delay_s <= 0.0:
            return
        loop = asyncio.get_running_loop()
        sleep = self._tick_sleep = loop.create_future()
        timer = loop.call_at(loop.time() + delay_s, _resolve, sleep)
        try:
            await sleep
        finally:
            timer.cancel()
            self._tick_sleep = None

    # ---------------------------------------------------------------- inputs
    def _pump(self) -> None:
        """Take in everything that arrived: the process's shared sources (shares, vehicle batches), then our own."""
        self._shared.poll()
        self.pump_own()

    def pump_own(self, rare: bool = True) -> None:
        """Our own inputs: vehicle and sensing (reading what the shared sources took in), clock ticks, and (when
        `rare`) liveliness and ops, which change seldom: a wall-clock agent takes those in every RARE_KEYS_EVERY ticks."""
        self.vehicle.poll()
        self.sensing.poll()
        self.pump_clock()
        if rare:
            self._pump_rare()

    def pump_clock(self) -> None:
        """Lockstep: take in the world's clock ticks (all a process waiting for the next step needs to look at)."""
        if self._clock_in is not None:
            for tick in self._clock_in.take(self.counters):
                if isinstance(self.clock, SimClock):
                    self.clock.feed(tick.step, tick.time_s)
                    self._dt_s = tick.dt_s

    def _pump_rare(self) -> None:
        for item in self._alive_in.drain():
            j = self.keys.index_in(item.key, "agent")
            if j is not None and j != self.config.agent_id:
                self.table.set_alive(j, item.kind == "put", self.clock.now_s())
        for item in self._ops_in.drain():
            self._take_ops(item.key, item.payload)
        overflow = self._ops_in.dropped_overflow + self._following.dropped_overflow
        if self._clock_in is not None:
            overflow += self._clock_in.dropped_overflow
        self.counters.dropped_overflow = overflow
        self.counters.dropped_injected = self.faults.counters.dropped_injected
        self.counters.dropped_partition = self.faults.counters.partitioned

    def _take_share(self, share: ShareMsg) -> None:
        """A valid share of a neighbour: seen now, delivered to the loop through the fault layer (on the wall clock
        with no fault injected on its link: taken now)."""
        if not self.config.lockstep and self.faults.passes(share.agent):
            self.table.take(share, self.clock.now_s())
            self.counters.received += 1
            return
        self.table.seen(share.agent, share.step)
        if self.config.lockstep:  # sent at its step's time, delayed from then, used at the next step at the earliest
            self.faults.offer(share.agent, share, share.time_s, earliest_s=share.time_s + self._dt_s)
        else:
            self.faults.offer(share.agent, share, self.clock.now_s())

    def _take_shares(self, shares: list[ShareMsg]) -> None:
        """Lockstep: `_take_share` of each valid share, in order, in one call (seen, then offered to the fault layer
        as each at its step's time, never used before the next step)."""
        self.table.seen_all(shares)
        dt_s = self._dt_s
        self.faults.offer_all([(share.agent, share, share.time_s, share.time_s + dt_s) for share in shares])

    def _take_ops(self, key: str, payload: bytes) -> None:
        ops = decode_counted(payload, OpsMsg, self.counters)
        if ops is None:
            return
        if ops.agents and self.config.agent_id not in ops.agents:
            return
        if ops.verb == "stop":
            self.stop()
        elif ops.verb == "start":
            self._started = True
        elif ops.verb == "leader":
            self._leader_velocity = np.array(ops.velocity_world_mps, dtype=float)
        elif ops.verb == "partition":  # cut off everyone outside my group (no groups: healed)
            mine = next((set(g) for g in ops.groups if self.config.agent_id in g), None)
            blocked = set() if mine is None else set(self.config.neighbours) - mine
            self.faults.set_blocked(blocked)

    async def _wait_until(self, predicate, timeout_s: float | None) -> bool:
        """Pump inputs until predicate() holds, the agent stops, or timeout_s (wall) passes."""
        return await pump_until(self._pump, predicate, timeout_s, wakeup=self._wakeup, stopped=self._stop.is_set)

    # ---------------------------------------------------------------- the loop
    async def run(self) -> None:
        """Until `stop()`: wait for a tick, sense, estimate, control, actuate, share, report."""
        try:
            while not self._stop.is_set():
                if not self._thawed.is_set():
                    await self._thawed.wait()
                    continue
                tick = await self._next_tick()
                if tick is None:
                    break
                self._run_tick(tick)
        finally:
            self.finish()

    def wall_tick(self) -> bool:
        """One wall-clock tick taken now, for a process that ticks its agents together on one timer
        (agent.process.tick_together), which polled the shared sources for all of them; False once the agent has
        stopped (then call `finish()`)."""
        if self._stop.is_set():
            return False
        if self._thawed.is_set():
            self._run_tick(self._take_wall_tick(poll_shared=False))
        return True

    def finish(self) -> None:
        """Stopped: take in what is left and publish the final status (once; after landing, for a vehicle that
        lands at the end: `land_vehicle`)."""
        if self.mode is Mode.STOPPED or self._final_deferred or self.killed:
            return
        self.mode = Mode.STOPPED
        self._pump()
        self._publish_status(Tick(-1, self.clock.now_s()), final=True)

    def _run_tick(self, tick: Tick) -> None:
        started = time.perf_counter()
        self._step(tick)
        self._after_tick(tick, time.perf_counter() - started)

    def _after_tick(self, tick: Tick, loop_s: float) -> None:
        """The tick's loop time kept, and the status when one is due."""
        self._loop_ms.append(loop_s * 1e3)
        period_s = 1.0 / self.config.status_hz
        if self.config.lockstep:  # on the sim-time grid of status periods (steps' times carry rounding: 1e-9 s)
            if tick.time_s >= self._next_status_s - 1e-9:
                while self._next_status_s <= tick.time_s + 1e-9:
                    self._next_status_s += period_s
                self._publish_status(tick)
        elif time.monotonic() >= self._next_status_s:
            self._next_status_s = time.monotonic() + period_s
            self._publish_status(tick)

    # ---------------------------------------------------------------- a lockstep process's one wait (agent.lockstep_batch)
    def begin_lockstep_tick(self, tick: Tick, inputs_ready: bool) -> tuple[StepInputs, Command | None]:
        """The first half of `tick`, taken by the process for all its agents after one wait for the whole batch's
        inputs (a tick that skipped steps, or whose inputs did not all come within lockstep_wait_s, is a deadline
        miss): what it observed, and its command, or None where the stage's batch law (ControlStage.batch_law) is to
        give it, for all the process's agents in one call (agent.lockstep_batch)."""
        if tick.late or not inputs_ready:
            self.counters.deadline_misses += 1
        started = time.perf_counter()
        observed = self._observe_step(tick)
        command = self._decide(tick, observed, batched=self.stage.batch_law is not None)
        self._step_s = time.perf_counter() - started
        return observed, command

    def end_lockstep_tick(self, tick: Tick, observed: StepInputs, command: Command, batch_s: float = 0.0) -> None:
        """The second half: actuate and share `command`, then the loop time (this agent's part of the batch's
        `batch_s` included) and the status."""
        started = time.perf_counter()
        self._complete_step(tick, observed, command)
        self._after_tick(tick, self._step_s + batch_s + time.perf_counter() - started)

    def report_waiting(self) -> None:
        """Before the clock starts: the status that says the agent is ready (or why not)."""
        self._publish_status(Tick(-1, 0.0))

    def _take_wall_tick(self, poll_shared: bool = True) -> Tick:
        if poll_shared:
            self._shared.poll()
        self.pump_own(rare=self.counters.ticks % RARE_KEYS_EVERY == 0)
        tick = self.clock.take()
        if tick.late:
            self.counters.deadline_misses += 1
        return tick

    async def _next_tick(self) -> Tick | None:
        if isinstance(self.clock, SimClock):
            # before the clock starts, keep reporting readiness
            while not self._stop.is_set():
                if await self._wait_until(self.clock.ready, 1.0 / self.config.status_hz):
                    break
                self._publish_status(Tick(-1, 0.0))
            if self._stop.is_set():
                return None
            tick = self.clock.take()
            ready = await self._wait_until(lambda: self.inputs_ready(tick.step), self.config.lockstep_wait_s)
            if tick.late or not ready:
                self.counters.deadline_misses += 1
            return tick
        # wall clock: nothing to react to between ticks, so sleep to the tick and take in everything then
        await self._sleep_to_next_tick()
        if self._stop.is_set():
            return None
        return self._take_wall_tick()

    def inputs_ready(self, step: int) -> bool:
        """Lockstep: this step's vehicle state and measurements, and every live neighbour's previous share."""
        state, sense = self.vehicle.latest_state(), self.sensing.latest()
        if state is None or state.step < step:
            return False
        exposure = self.config.last_exposure_step(step)  # geometric: this step; vision: the newest frame's
        if exposure >= 0 and (sense is None or sense.step < exposure):
            return False
        return all(self.table.entries[j].seen_step >= step - 1 for j in self.table.live())

    def _step(self, tick: Tick) -> None:
        observed = self._observe_step(tick)
        self._complete_step(tick, observed, self._decide(tick, observed))

    def _observe_step(self, tick: Tick) -> StepInputs:
        """The tick's inputs taken in (shares released, counters), paired and observed (the estimators' stage)."""
        self.counters.ticks += 1
        self.counters.received += int(self.config.lockstep)  # the clock tick taken
        if self.counters.ticks == 1:
            for entry in self.table.entries.values():  # a neighbour is not stale before we start
                entry.received_s = tick.time_s
        self.counters.received += self.table.update_all(self.faults.release(tick.time_s), tick.time_s)
        state, sense = self.vehicle.latest_state(), self.sensing.latest()
        # `received` counts what the loop takes in (one new state, one new sense, each share the link delivered):
        # counted here rather than on arrival so a seeded lockstep run reports the same numbers every time
        if state is not None and (state.step, state.time_s) != self._last_state_step:
            self._last_state_step = (state.step, state.time_s)  # hardware reports step -1: use its time too
            self.counters.received += 1
        if sense is not None and (sense.step, sense.time_s) != self._last_sense_step:
            self._last_sense_step = (sense.step, sense.time_s)  # hardware readings have step -1: their time too
            self.counters.received += 1
        if self._reported_out is not None and state is not None:
            self._report_vehicle(tick, state)
        state, sense = self._pairing.pair(state, sense)
        world = self.stage.bearings_world(state, sense)
        obs, failure = (self.stage.observe(tick.time_s, state, sense, world, self.table) if world is not None
                        else (None, ""))
        return StepInputs(state, sense, world, obs, failure)

    def _decide(self, tick: Tick, observed: StepInputs, batched: bool = False) -> Command | None:
        """The tick's command (None: the law's turn, when `batched`: the batch gives it)."""
        return self._control(tick, observed.state, observed.sense, observed.obs, observed.failure, batched)

    def _complete_step(self, tick: Tick, observed: StepInputs, command: Command) -> None:
        obs, sense, world = observed.obs, observed.sense, observed.world
        values: dict = {}
        if obs is not None:
            values, failure = self.stage.share_values(obs)
            if failure:
                command = Command(np.zeros(3), True, failure)
        self._actuate(tick, command)
        if world is not None:
            self._share(tick, sense, world, values)

    def _control(self, tick: Tick, state: VehicleReading | None, sense: SenseReading | None,
                 obs: Observation | None, failure: str, batched: bool = False) -> Command | None:
        """The runtime's failsafes (state, link, leader, staleness), then the law (Tron eq. 7/20/23, IBVR eq. 13,
        or a plug-in) on the estimated observation."""
        cfg = self.config
        if state is None:
            return Command(np.zeros(3), True, "no vehicle state")
        if not self.vehicle.link_ok(time.monotonic()):
            return Command(np.zeros(3), True, "vehicle link lost")
        if self._leader_velocity is not None:
            return Command(saturate_speed(leader_velocity(self._leader_velocity, cfg.dimension),
                                          cfg.max_speed_mps), False)
        why = self.sensing.status_reason  # e.g. "camera stalled": the sensing link knows why nothing fresh comes
        if why:
            return Command(np.zeros(3), True, why)
        if sense is None or self._sense_age_s(tick, sense) > cfg.staleness_s:
            return Command(np.zeros(3), True, "no fresh measurements")
        stale = self.table.stale(tick.time_s, cfg.staleness_s)
        if stale:
            return Command(np.zeros(3), True, f"stale neighbours {stale}")
        if failure:
            return Command(np.zeros(3), True, failure)
        if batched and obs.measurements:
            return None  # the process's batch evaluates the law for this agent and the others (agent.lockstep_batch)
        return self.stage.command(obs, self.table.live())

    def _sense_age_s(self, tick: Tick, sense: SenseReading) -> float:
        """Sim-time age in lockstep; arrival age on the wall clock otherwise (the source's clock is not ours)."""
        if self.config.lockstep:
            return tick.time_s - sense.time_s
        return time.monotonic() - sense.received_monotonic_s

    def _actuate(self, tick: Tick, command: Command) -> None:
        if self.mode is Mode.LANDING:
            return  # terminal: the land command is queued with the vehicle, nothing may override it
        if command.reason == "vehicle link lost":
            lost_since = self._link_lost_since = self._link_lost_since or time.monotonic()
            if time.monotonic() - lost_since > self.config.land_after_link_loss_s:
                self.mode, self.hold_reason = Mode.LANDING, "vehicle link lost too long"
                self.vehicle.land()
                return
        else:
            self._link_lost_since = None
        before = (self.mode, self.hold_reason)
        if command.hold:
            self.mode, self.hold_reason = Mode.HOLDING, command.reason
            if command.yaw_rate_rps:  # halted, but still turning to find what it lost
                self.vehicle.send_velocity(np.zeros(3), command.yaw_rate_rps, step=tick.step, time_s=tick.time_s)
            else:
                self.vehicle.hold(step=tick.step, time_s=tick.time_s)
        else:
            self.mode, self.hold_reason = Mode.RUNNING, ""
            self.vehicle.send_velocity(command.velocity_world_mps, command.yaw_rate_rps, step=tick.step,
                                       time_s=tick.time_s)
        if (self.mode, self.hold_reason) != before:
            self._note_hold(tick.time_s)
        if (self.mode, self.hold_reason) != before and self.counters.ticks > 1:
            self._publish_status(tick)  # a change of state is news: report it at once, not at the next status tick

    def _note_hold(self, time_s: float) -> None:
        """Holds after the agent first ran, as spans for its status (the outage of a cut link as this side saw it)."""
        if self._hold_since is not None:
            start_s, reason = self._hold_since
            self._holds.append(HoldSpan(start_s, time_s, reason[:200]))
            self._hold_since = None
        if self.mode is Mode.RUNNING:
            self._has_run = True
        elif self.mode is Mode.HOLDING and self._has_run:
            self._hold_since = (time_s, self.hold_reason)

    def _holds_for_status(self, time_s: float) -> list[HoldSpan]:
        spans = list(self._holds)
        if self._hold_since is not None:
            spans = (spans + [HoldSpan(self._hold_since[0], time_s, self._hold_since[1][:200])])[-16:]
        return spans

    def _report_vehicle(self, tick: Tick, state: VehicleReading) -> None:
        """External vehicles: the autopilot's state in the swarm frame (a reading in the vehicle's own frame moved by
        its home's place), for the world to measure from, as motion capture would."""
        w, x, y, z = quaternion_wxyz(state.rotation_world_body)
        msg = VehicleStateMsg(agent=self.config.agent_id, step=tick.step, time_s=float(tick.time_s),
                              position_m=tuple(float(x) + o for x, o in zip(state.position_m, state.frame_origin_m)),
                              velocity_world_mps=tuple(map(float, state.velocity_world_mps)),
                              quaternion_wxyz=(w, x, y, z), angular_velocity_body_rps=(0.0, 0.0, 0.0),
                              specific_force_body_mps2=(0.0, 0.0, 0.0), armed=bool(state.armed),
                              landed=bool(state.landed), holding=self.mode is not Mode.RUNNING,
                              vehicle_time_s=float(state.attitude_time_s))
        self._reported_out.put(encode(msg))

    def _share(self, tick: Tick, sense: SenseReading, world: list[tuple[float, float, float]],
               values: dict[str, tuple[float, ...]]) -> None:
        bearings = [SharedBearing(neighbour=m.neighbour, bearing_world=b, range_m=float(m.range_m))
                    for m, b in zip(sense.measurements, world)]
        self._seq += 1
        self.shares.publish(ShareMsg(agent=self.config.agent_id, step=tick.step, seq=self._seq, time_s=tick.time_s,
                                     bearings=bearings, values=values))
        self.counters.sent += 1

    # ---------------------------------------------------------------- reporting
    def _publish_status(self, tick: Tick, final: bool = False) -> None:
        if self.killed:
            return  # a killed agent says nothing more
        if self.mode is Mode.STARTING and not self._preparing and self.vehicle.latest_state() is not None:
            self.mode = Mode.READY
        ms = sorted(self._loop_ms) or [0.0]  # a few hundred floats: cheaper in Python than through an array
        seen = self.sensing.stats()
        self.counters.plugin_errors = self.stage.errors
        msg = StatusMsg(agent=self.config.agent_id, step=max(tick.step, 0), time_s=float(tick.time_s),
                        state=self.mode.value, counters=self.counters, live_neighbours=self.table.live(),
                        loop_ms_p50=_median_of_sorted(ms), loop_ms_max=ms[-1], final=final,
                        reason=self.hold_reason, perception_ms_per_frame=seen.perception_ms_per_frame,
                        frames_skipped=seen.frames_skipped, perception_errors=seen.perception_errors,
                        holds=self._holds_for_status(float(tick.time_s)) if self._holds or self._hold_since else [],
                        **self.stage.estimates_for_status(), **self.stage.qp_times_for_status())
        try:
            self._status_out.put(encode(msg))  # telemetry: not counted in `sent`
        except Exception:  # noqa: BLE001 - a closing session must not turn shutdown into a crash
            pass
