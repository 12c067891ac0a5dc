"""A process of plain bearing-law agents stepped as arrays: one share table for the process, and each tick's
measurements, failsafes, Tron eq. 20 and the speed limit for all its agents at once (agent.array_step); each agent's own
path from the first fault on. The lockstep team is in agent.array_team_lockstep, the wall-clock one in
agent.array_team_wall."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence

import numpy as np

from agent.agent import Agent, Mode
from agent.agent_faults import FAULT_VERBS, ProcessAgents
from agent.array_step import EdgeTable, failsafes, law_velocities, measurements
from agent.clock import Tick
from agent.control_stage import Command
from agent.links.receive_checks import rotation_from_wxyz
from agent.links.sim import LINK_TIMEOUT_S, check_state, sense_reading
from agent.links.sim_batch import BatchedGeometricSensing, BatchedSimVehicle
from agent.shares import BatchShares
from transport.messages import SCHEMA_VERSION, CommandMsg, OpsMsg, RejectedMessage, SharedBearing, ShareMsg, decode

ALWAYS_SEEN_STEP = 2 ** 62  # the padding neighbour's step: always seen
_IDENTITY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
HAND_OVER_AFTER_ENV = "ZENFLOCK_ARRAY_TEAM_STEPS"  # a test's: hand over to each agent's path after this many steps


def array_team_eligible(agents: Sequence[Agent], shares, lockstep: bool) -> bool:
    """Whether a process's agents may step as one array team: each on the process's one vehicle batch with geometric
    measurements, the built-in bearing law alone (ControlStage.batch_law, no estimator), no impairment on its links,
    no leader, nothing to take off or report; one clock kind, rate, gain, dimension, speed limit and staleness for
    all; `array_ticks` on (AgentConfig)."""
    if len(agents) < 2 or not isinstance(shares, BatchShares):
        return False

    def key(a: Agent) -> tuple:
        c, law = a.config, a.stage.batch_law
        return (law.gain, law.planar, c.max_speed_mps, c.staleness_s, c.count, c.rate_hz) if law else ()

    first = key(agents[0])
    for a in agents:
        c = a.config
        if not (c.array_ticks and c.lockstep == lockstep and isinstance(a.vehicle, BatchedSimVehicle)
                and isinstance(a.sensing, BatchedGeometricSensing) and not a.stage.estimators
                and a.faults.transparent and c.leader_velocity_mps is None and not c.report_vehicle
                and c.takeoff_altitude_m == 0.0 and first and key(a) == first):
            return False
    return len({id(a.vehicle._batch) for a in agents}) == 1


class ArrayTeam:
    """The agents of one process stepped together as arrays while nothing sets one apart (the clock's part is a
    subclass's: agent.array_team_lockstep.LockstepArrayTeam, agent.array_team_wall.WallArrayTeam).

    Each agent gets the commands, shares, counters and statuses its own path would give it. Shares go to one table
    for the process, not one per agent; a tick's measurements are checked and rotated to the world frame as arrays,
    the failsafes judged on the table, eq. 20 run on them (agent.array_step). What the team does not do itself it
    hands over, before the tick: a fault, a stop, a leader or partition, a neighbour gone, a message a link rejects
    (that path counts it). `hand_over()` writes the team's table, clock and readings into the agents.
    """

    lockstep = True

    def __init__(self, group: ProcessAgents, shared, shares: BatchShares) -> None:
        self.agents = agents = group.running()
        self._group, self._shared, self._shares = group, shared, shares
        config = agents[0].config
        self._ids = [a.config.agent_id for a in agents]
        self._count = count = config.count
        self._batch = agents[0].vehicle._batch
        self._staleness_s = config.staleness_s
        law = agents[0].stage.batch_law
        self._law_name = type(law).__name__
        self._gain, self._planar, self._max_speed = law.gain, law.planar, config.max_speed_mps
        width = max(max(len(a.table.ids) for a in agents), 1)
        self._nbr = np.full((len(agents), width), count)  # each agent's neighbours, padded with `count`
        for r, a in enumerate(agents):
            self._nbr[r, :len(a.table.ids)] = a.table.ids
        self._edges = EdgeTable(agents, count)
        self._followed = np.asarray(sorted({j for a in agents for j in a.table.ids}), dtype=int)
        # the share table by sender (index `count`: the padding neighbour, never stale nor awaited)
        self._received_s = np.full(count + 1, -math.inf)
        self._received_s[count] = math.inf
        self._seen_step = np.full(count + 1, -1, dtype=np.int64)
        self._seen_step[count] = ALWAYS_SEEN_STEP
        self._last_seq = [-1] * (count + 1)
        self._alive = np.ones(count + 1, dtype=bool)  # by liveliness (the padding neighbour always)
        self._share: list[ShareMsg | None] = [None] * (count + 1)
        self._made: dict[int, tuple] = {}  # id(a share made here at the last tick) -> (its neighbours, world rows)
        self._good_state: list = [None] * len(agents)  # the newest (received, VehicleStateMsg) that checked
        self._good_sense: list = [None] * len(agents)
        self._rotations: dict[tuple, tuple] = {}  # quaternion -> the rotation's 9 entries, row-major
        self._rare = [(a, a._ops_in._items, a._alive_in._items) for a in agents]  # each agent's ops, liveliness
        # wall clock: the agents' ops wait in polled rings (one per key, shared) until pumped into their inboxes
        self._rare_rings = list({id(r): r for a in agents for r in a._ops_in._sources}.values())
        self._ticked = False
        self.steps = 0  # ticks the team took
        self._limit = int(os.environ.get(HAND_OVER_AFTER_ENV, "0") or 0)
        self.why = ""  # why the team handed over to each agent's own path
        shares.divert(self._take_shares)

    def _take_shares(self, shares: list[ShareMsg]) -> None:
        raise NotImplementedError

    def _interrupted(self) -> bool:
        return self._group.changed.is_set()

    def _set_apart(self) -> str:
        """Why the team must hand over before this tick ("" when it need not)."""
        if self._interrupted() or any(a.stopping or a.frozen or a.killed for a in self.agents):
            return "ops/stop or ops/fault"
        if self._limit and self.steps == self._limit:
            return f"{HAND_OVER_AFTER_ENV}={self._limit}"
        if not self._take_rare_inputs():
            return "ops that change an agent"
        return ""

    def _take_rare_inputs(self) -> bool:
        """Liveliness and ops waiting for each agent, taken in (Agent._pump_rare) when no ops among them changes an
        agent (ops/start, another agent's ops and the faults the process handles do not): a neighbour gone or back
        changes the team's table as each agent's own (NeighbourTable.set_alive). False: left queued, to hand over."""
        taken = False
        for ring in self._rare_rings:
            ring.pump()
        for a, ops_queued, alive_queued in self._rare:
            if not (ops_queued or alive_queued):
                continue
            me = a.config.agent_id
            for item in a._ops_in.peek():
                try:
                    ops = decode(item.payload, OpsMsg)
                except Exception:  # noqa: BLE001 - the agent's own path counts it
                    return False
                if not (ops.verb == "start" or ops.verb in FAULT_VERBS or (ops.agents and me not in ops.agents)):
                    return False
            a._pump_rare()
            taken = True
        if taken:
            self._take_liveliness()
        return True

    def _take_liveliness(self) -> None:
        """Each followed sender alive as its followers' tables say: gone, its share forgotten; back, a fresh entry
        (not stale from now, NeighbourTable.set_alive)."""
        tables = {}
        for a in self.agents:
            for j in a.table.ids:
                tables.setdefault(j, a.table.entries)
        alive = self._alive
        for j, entries in tables.items():
            now = entries[j].alive
            if now == alive[j]:
                continue
            alive[j] = now
            self._share[j] = None
            if now:  # back: a fresh entry
                self._last_seq[j], self._seen_step[j] = -1, -1
                self._received_s[j] = self._clock.now_s()

    def _handing(self, why: str) -> bool:
        self.why = why
        return False

    # ---------------------------------------------------------------- one tick as arrays
    def _readings(self, t: float, now_s: float):
        """Each agent's newest vehicle state and measurements, checked once each as its links check them, and the
        hold its own path's failsafes give on them ("" none: Agent._control's first checks, in its order); None when
        one is bad (its link counts it) or holds what the team does not take (proximity, a target)."""
        states, senses = self._batch.states, self._batch.senses
        staleness_s, lockstep = self._staleness_s, self.lockstep
        state_msgs, sense_msgs, rotations, reasons = [], [], [], []
        for r, i in enumerate(self._ids):
            state, sense = states.get(i), senses.get(i)
            if state is not None and state is not self._good_state[r]:
                msg = state[1]
                try:
                    if msg.v != SCHEMA_VERSION:
                        raise RejectedMessage("VehicleStateMsg.v")
                    if msg.quaternion_wxyz not in self._rotations:  # check_state checks only the attitude
                        check_state(msg)
                except RejectedMessage:
                    return self._none(f"agent {i}: a vehicle state its link rejects")
                self._good_state[r] = state
            if sense is not None and sense is not self._good_sense[r]:
                msg = sense[1]
                if msg.v != SCHEMA_VERSION or msg.proximity or msg.target_bearing_body:
                    return self._none(f"agent {i}: measurements the team does not take (schema, proximity, target)")
            reason = ""
            if state is None:
                reason = "no vehicle state"
            elif now_s - state[0] >= LINK_TIMEOUT_S:
                reason = "vehicle link lost"
            elif sense is None or (t - sense[1].time_s if lockstep else now_s - sense[0]) > staleness_s:
                reason = "no fresh measurements"
            state_msgs.append(None if state is None else state[1])
            reasons.append(reason)
            if state is None or sense is None:  # no world bearings: nothing measured, nothing shared
                sense_msgs.append(None)
                rotations.append(_IDENTITY)
                continue
            q = state[1].quaternion_wxyz
            rotation = self._rotations.get(q)
            if rotation is None:
                rotation = self._rotations[q] = tuple(rotation_from_wxyz(q, "VehicleStateMsg.quaternion_wxyz")
                                                      .ravel().tolist())
            sense_msgs.append(sense[1])
            rotations.append(rotation)
        return state_msgs, sense_msgs, rotations, reasons

    def _none(self, why: str) -> None:
        self.why = why
        return None

    def _plan(self, tick: Tick, received_s: np.ndarray, newest: dict):
        """The tick's commands and shares on the table after this tick's shares (`received_s`, `newest`: sender ->
        its newest share), or None where each agent's own path must take the tick."""
        t, count, n = tick.time_s, self._count, len(self.agents)
        readings = self._readings(t, time.monotonic())
        if readings is None:
            return None
        state_msgs, sense_msgs, rotations, reasons = readings
        measured = measurements(sense_msgs, rotations, count)
        if measured is None:
            return self._none("measurements their links reject")
        counts, neighbours, ranges, world = measured
        owners = np.repeat(np.arange(n), counts)
        at, graph = self._edges.find(np.asarray(self._ids, dtype=np.int64)[owners] * (count + 1) + neighbours)
        graph &= self._alive[neighbours]  # the measured graph neighbours alive (ControlStage.observe's)
        own = owners[graph]
        age_s = t - received_s[self._nbr]
        age_s[~self._alive[self._nbr]] = -math.inf  # a neighbour gone is not stale: it is not live
        failsafes(reasons, self._nbr, self._ids, age_s, self._staleness_s, np.bincount(own, minlength=n))
        mutual = self._edges.with_shares(newest, self._made)
        limited, failed = law_velocities(own, n, world[graph], self._edges.desired[at[graph]], mutual[at[graph]],
                                         self._gain, self._planar, self._max_speed, reasons, self._law_name)
        return state_msgs, sense_msgs, reasons, counts, neighbours, ranges, world, limited, failed, mutual

    def _commit(self, tick: Tick, plan, started: float, received: list[int]) -> None:
        """The tick taken: each agent's counters (`received`: what it took in before its new state and measurements),
        command or hold, share, loop time and status, as its own path gives them."""
        state_msgs, sense_msgs, reasons, counts, neighbours, ranges, world, limited, failed, mutual = plan
        self._edges.mutual = mutual
        t, step, senses = tick.time_s, tick.step, self._batch.senses
        self._ticked = True
        self.steps += 1
        velocities = limited.tolist()
        bearings = [SharedBearing(neighbour=n, bearing_world=w, range_m=r)
                    for n, w, r in zip(neighbours.tolist(), map(tuple, world.tolist()), ranges.tolist())]
        commands: list[CommandMsg] = []
        shares: list[ShareMsg] = []
        made = self._made = {}
        for r in failed:
            self.agents[r].stage.errors += 1
        start, loop_s = 0, (time.perf_counter() - started) / len(self.agents)
        loop_ms, status_now = loop_s * 1e3, (t + 1e-9 if self.lockstep else time.monotonic())
        for r, a in enumerate(self.agents):
            counters, i, state, sense, reason = a.counters, self._ids[r], state_msgs[r], sense_msgs[r], reasons[r]
            counters.ticks += 1
            if tick.late:
                counters.deadline_misses += 1
            took = received[r]
            if state is not None and (state.step, state.time_s) != a._last_state_step:
                a._last_state_step = (state.step, state.time_s)
                took += 1
            sense_entry = senses.get(i)
            if sense_entry is not None and (sense_entry[1].step, sense_entry[1].time_s) != a._last_sense_step:
                a._last_sense_step = (sense_entry[1].step, sense_entry[1].time_s)
                took += 1
            counters.received += took
            if reason or a.mode is not Mode.RUNNING or a._link_lost_since is not None:
                a._actuate(tick, Command(np.array(velocities[r]) if not reason else np.zeros(3), bool(reason), reason))
            else:  # Agent._actuate of a velocity, running already
                commands.append(CommandMsg(agent=i, step=step, time_s=t, mode="velocity",
                                           velocity_world_mps=tuple(velocities[r]), yaw_rate_rps=0.0))
                counters.sent += 1
            end = start + counts[r]
            if sense is not None:
                a._seq += 1
                share = ShareMsg(agent=i, step=step, seq=a._seq, time_s=t, bearings=bearings[start:end], values={})
                made[id(share)] = (neighbours[start:end], world[start:end])
                shares.append(share)
                counters.sent += 1
                self._good_sense[r] = sense_entry
            start = end
            if status_now >= a._next_status_s:  # Agent._after_tick: the loop time, and the status when one is due
                a._after_tick(tick, loop_s)
            else:
                a._loop_ms.append(loop_ms)
        self._batch.send_all(commands)
        self._shares.publish_all(shares)

    # ---------------------------------------------------------------- back to each agent's own path
    def hand_over(self) -> None:
        """Each agent as its own path would have left it: the share table in its table, its newest checked state and
        measurements, the clock (the subclass's); shares to the followers again."""
        self._shares.divert(None)
        count = self._count
        for r, a in enumerate(self.agents):
            for j, entry in a.table.entries.items():
                if entry.alive:
                    entry.share, entry.last_seq = self._share[j], self._last_seq[j]
                    entry.received_s = float(self._received_s[j])
                if self._seen_step[j] > entry.seen_step:
                    entry.seen_step = int(self._seen_step[j])
            state, sense = self._good_state[r], self._good_sense[r]
            if state is not None:
                a.vehicle._taken = state
                a.vehicle.readings.take(*state)
            if sense is not None:
                a.sensing._taken = sense
                a.sensing._latest = sense_reading(sense[0], sense[1], count)
