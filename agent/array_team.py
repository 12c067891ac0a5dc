"""A lockstep process of plain bearing-law agents stepped as arrays: one share table for the process, and each step's
measurements, Tron eq. 20 and the speed limit for all its agents at once; the per-agent path from the first fault on.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import math
import os
import time
from collections.abc import Sequence
from itertools import chain

import numpy as np

from agent.agent import Agent, Mode
from agent.agent_faults import FAULT_VERBS, ProcessAgents
from agent.clock import SimClock, Tick
from agent.links.receive_checks import rotation_from_wxyz
from agent.links.sim import LINK_TIMEOUT_S, SENSE_BEARING_TOLERANCE, UNIT_SQUARED_NORM_TOLERANCE, check_state, sense_reading
from agent.links.sim_batch import BatchedGeometricSensing, BatchedSimVehicle
from agent.shares import BatchShares
from control.bearing_formation_batch import bearing_velocity_batch, saturate_speeds_batch
from transport.bridge import pump_until
from transport.messages import (MAX_ABS_VALUE, SCHEMA_VERSION, CommandMsg, Counters, OpsMsg, RejectedMessage,
                                SharedBearing, ShareMsg, decode)

_LOW, _HIGH = (1.0 - SENSE_BEARING_TOLERANCE) ** 2, (1.0 + SENSE_BEARING_TOLERANCE) ** 2
_NAN3 = (math.nan, math.nan, math.nan)
_NEVER = 2 ** 62  # the padding neighbour's step: always seen
HAND_OVER_AFTER_ENV = "ZENFLOCK_ARRAY_TEAM_STEPS"  # a test's: hand over to each agent's path after this many steps


def array_team_eligible(agents: Sequence[Agent], shares) -> bool:
    """Whether a lockstep process's agents may step as one array team: each reading its vehicle and geometric
    measurements from the process's one vehicle batch, the built-in bearing law alone (ControlStage.batch_law, no
    estimator), no impairment into it, no leader, nothing to take off or report; one gain, dimension, speed limit and
    staleness for all; `array_ticks` on (AgentConfig)."""
    if len(agents) < 2 or not isinstance(shares, BatchShares):
        return False

    def key(a: Agent) -> tuple:
        c, law = a.config, a.stage.batch_law
        return (law.gain, law.planar, c.max_speed_mps, c.staleness_s, c.count) if law is not None else ()

    first = key(agents[0])
    for a in agents:
        c = a.config
        if not (c.array_ticks and c.lockstep and isinstance(a.vehicle, BatchedSimVehicle)
                and isinstance(a.sensing, BatchedGeometricSensing) and not a.stage.estimators
                and a.faults.transparent and c.leader_velocity_mps is None and not c.report_vehicle
                and c.takeoff_altitude_m == 0.0 and key(a) == first and first):
            return False
    return len({id(a.vehicle._batch) for a in agents}) == 1


class ArrayTeam:
    """The agents of one lockstep process stepped together as arrays while nothing sets one apart.

    The same commands and shares, bit for bit, as the per-agent path (agent.lockstep_batch with agent.laws_batch),
    and the same counters and statuses in each agent: shares go to one table for the process (a share is released at
    its sender's next step, as a clean FaultLayer releases it), a step's measurements are checked and rotated to the
    world frame as arrays, eq. 20 runs on them (control.bearing_formation_batch). What the team does not do itself it
    hands over, before the step: a fault, a stop, a leader or partition, a neighbour gone, an agent late past its
    deadline, a failsafe that would hold, a bad message (each agent's path counts it). `hand_over()` writes the team's
    table, clock and readings into the agents, and the per-agent path goes on from there.
    """

    def __init__(self, group: ProcessAgents, shared, wakeup: asyncio.Event, shares: BatchShares) -> None:
        self.agents = agents = group.running()
        self._group, self._shared, self._wakeup, self._shares = group, shared, wakeup, shares
        config = agents[0].config
        self._ids = [a.config.agent_id for a in agents]
        self._count = count = config.count
        self._batch = agents[0].vehicle._batch
        self._reader = agents[0]._clock_in._ticks.reader(wakeup)
        self._reader_counters = Counters()
        self._clock = SimClock()
        self._dt_s = agents[0]._dt_s
        self._staleness_s = config.staleness_s
        self._wait_s = config.lockstep_wait_s
        law = agents[0].stage.batch_law
        self._gain, self._planar, self._max_speed = law.gain, law.planar, config.max_speed_mps
        width = max(len(a.table.ids) for a in agents)
        self._nbr = np.full((len(agents), max(width, 1)), count)  # each agent's neighbours, padded with `count`
        keys, units = [], []
        for r, a in enumerate(agents):
            self._nbr[r, :len(a.table.ids)] = a.table.ids
            desired = a.stage.batch_law.desired_units
            for j in a.table.ids:
                keys.append(a.config.agent_id * (count + 1) + j)
                units.append(desired[j] or _NAN3)
        order = np.argsort(keys)
        self._graph_keys = np.asarray(keys, dtype=np.int64)[order]
        self._desired = np.asarray(units, dtype=float).reshape(-1, 3)[order]
        followed = sorted({j for a in agents for j in a.table.ids})
        self._followed = np.asarray(followed, dtype=int)
        # the process's share table, by sender (index `count`: the padding neighbour, never stale nor awaited)
        self._received_s = np.full(count + 1, -math.inf)
        self._received_s[count] = math.inf
        self._seen_step = np.full(count + 1, -1, dtype=np.int64)
        self._seen_step[count] = _NEVER
        self._last_seq = [-1] * (count + 1)
        self._share: list[ShareMsg | None] = [None] * (count + 1)
        self._own_rows: dict[int, tuple] = {}  # id(a share made here last step) -> (its neighbours, world rows)
        self._edge_sender = self._graph_keys % (count + 1)  # edge (i, j): j
        self._edge_mutual = np.full((len(keys), 3), math.nan)  # edge (i, j): j's bearing to i in its share
        self._pending: list = []  # (release s, order, share), as each follower's FaultLayer would queue it
        self._order = itertools.count()
        self._good_state: list = [None] * len(agents)  # the newest (received, VehicleStateMsg) that checked
        self._good_sense: list = [None] * len(agents)
        self._rotations: dict[tuple, tuple] = {}  # quaternion -> the rotation's 9 entries, row-major
        self._ticked = False
        self.steps = 0  # steps the team took
        self._limit = -1  # HAND_OVER_AFTER_ENV's
        self.why = ""  # why the team handed over to each agent's own path
        shares.divert(self._take_shares)

    # ---------------------------------------------------------------- inputs
    def _take_shares(self, shares: list[ShareMsg]) -> None:
        """Valid shares of followed senders: seen now, released at the sender's next step (Agent._take_shares)."""
        seen, dt_s, push, order, pending = self._seen_step, self._dt_s, heapq.heappush, self._order, self._pending
        for share in shares:
            j = share.agent
            if share.step > seen[j]:
                seen[j] = share.step
            push(pending, (max(share.time_s, share.time_s + dt_s), next(order), share))

    def _read_clock(self) -> None:
        for tick in self._reader.take(self._reader_counters):
            self._clock.feed(tick.step, tick.time_s)
            self._dt_s = tick.dt_s
        bad = self._reader_counters
        if bad.decode_errors or bad.rejected:  # each agent's own reader would have counted it
            for a in self.agents:
                a.counters.decode_errors += bad.decode_errors
                a.counters.rejected += bad.rejected
            bad.decode_errors = bad.rejected = 0

    def _pump(self) -> None:
        self._shared.poll()
        self._read_clock()

    def _pump_all(self) -> None:  # before the first tick, every agent's own inputs too (their readiness)
        self._shared.poll()
        for a in self.agents:
            a.pump_own()
        self._read_clock()

    def _interrupted(self) -> bool:
        return self._group.changed.is_set()

    def _ready(self, r: int, step: int) -> bool:
        """Agent.inputs_ready of row r from the batch and the team's table."""
        i = self._ids[r]
        state, sense = self._batch.states.get(i), self._batch.senses.get(i)
        return (state is not None and state[1].step >= step and sense is not None and sense[1].step >= step
                and bool((self._seen_step[self._nbr[r]] >= step - 1).all()))

    def _all_in(self, step: int) -> bool:
        if self._seen_step[self._followed].min(initial=_NEVER) < step - 1:
            return False
        states, senses = self._batch.states, self._batch.senses
        for i in self._ids:
            state, sense = states.get(i), senses.get(i)
            if state is None or state[1].step < step or sense is None or sense[1].step < step:
                return False
        return True

    def _rare_inputs_harmless(self) -> bool:
        """Liveliness and ops waiting for each agent: taken in when they change nothing the team does (a neighbour
        already alive, ops/start, another agent's ops, a fault the process handles); else False, left queued."""
        for a in self.agents:
            if not (len(a._ops_in) or len(a._alive_in)):
                continue
            me, entries = a.config.agent_id, a.table.entries
            for item in a._alive_in.peek():
                j = a.keys.index_in(item.key, "agent")
                entry = entries.get(j) if j is not None and j != me else None
                if entry is not None and (item.kind != "put" or not entry.alive):
                    return False
            for item in a._ops_in.peek():
                try:
                    ops = decode(item.payload, OpsMsg)
                except Exception:  # noqa: BLE001 - the agent's own path counts it
                    return False
                if not (ops.verb == "start" or ops.verb in FAULT_VERBS or (ops.agents and me not in ops.agents)):
                    return False
            a._pump_rare()
        return True

    # ---------------------------------------------------------------- the loop
    async def run(self) -> None:
        """Step until something sets an agent apart (or the run stops): then return, for `hand_over()`. With
        HAND_OVER_AFTER_ENV=N in the environment, hand over after N steps (how the tests check the hand-over)."""
        self._limit = int(os.environ.get(HAND_OVER_AFTER_ENV, "0") or 0)
        while not self._interrupted() and await self._step():
            pass

    async def _step(self) -> bool:
        """One world step (the wait of agent.lockstep_batch._step_together); False: hand over before it."""
        agents = self.agents
        if any(a.stopping or a.frozen or a.killed for a in agents):
            return self._handing("an agent stopped, froze or was killed")
        status_s = 1.0 / agents[0].config.status_hz
        if not await pump_until(self._pump if self._ticked else self._pump_all, self._clock.ready, status_s,
                                wakeup=self._wakeup, stopped=self._interrupted):
            if self._interrupted():
                return self._handing("ops/stop or ops/fault")
            for a in agents:  # before the clock starts (or while it is held up), keep reporting readiness
                a.report_waiting()
            return True
        clock = self._clock
        before = (clock._taken_step, clock.skipped)
        tick = clock.take()
        step = tick.step
        ready = await pump_until(self._pump, lambda: self._all_in(step), self._wait_s, wakeup=self._wakeup,
                                 stopped=self._interrupted)
        why = ("ops/stop or ops/fault" if self._interrupted() else "inputs late past lockstep_wait_s" if not ready
               else f"{HAND_OVER_AFTER_ENV}={self._limit}" if self._limit and self.steps == self._limit
               else "" if self._rare_inputs_harmless() else "liveliness or ops that change an agent")
        if why:
            clock._taken_step, clock.skipped = before  # the per-agent path takes this tick again
            return self._handing(why)
        started = time.perf_counter()
        plan = self._plan(tick)
        if plan is None:
            clock._taken_step, clock.skipped = before
            return self._handing(self.why)
        self._commit(tick, plan, started)
        return True

    def _handing(self, why: str) -> bool:
        self.why = why
        return False

    # ---------------------------------------------------------------- one step as arrays
    def _plan(self, tick: Tick):
        """What the step does, or None where an agent's own path must take it (nothing is changed here but the
        popped releases, pushed back on None)."""
        t = tick.time_s
        readings = self._readings(t)
        if readings is None:
            return None
        sense_msgs, rotations = readings
        measured = _measurements(sense_msgs, rotations, self._count)
        if measured is None:
            return self._none("measurements their links reject")
        counts, neighbours, ranges, world = measured
        released = []
        while self._pending and self._pending[0][0] <= t + 1e-9:  # float sums of dt (FaultLayer.release)
            released.append(heapq.heappop(self._pending))
        plan = self._law(tick, counts, neighbours, world, released)
        if plan is None:
            for item in released:
                heapq.heappush(self._pending, item)
            return None
        return (sense_msgs, counts, neighbours, ranges, world, released) + plan

    def _none(self, why: str) -> None:
        self.why = why
        return None

    def _readings(self, t: float):
        """Each agent's newest vehicle state and measurements, checked once each, as its links check them; None:
        a bad one (its link counts it), a lost link, or measurements older than staleness_s."""
        states, senses = self._batch.states, self._batch.senses
        now_s, staleness_s = time.monotonic(), self._staleness_s
        sense_msgs, rotations = [], []
        for r, i in enumerate(self._ids):
            state, sense = states.get(i), senses.get(i)
            if state is None or sense is None:
                return self._none(f"agent {i}: no state or measurements yet")
            if state is not self._good_state[r]:
                msg = state[1]
                try:
                    if msg.v != SCHEMA_VERSION:
                        raise RejectedMessage("VehicleStateMsg.v")
                    check_state(msg)
                except RejectedMessage:
                    return self._none(f"agent {i}: a vehicle state its link rejects")
                self._good_state[r] = state
            if now_s - state[0] >= LINK_TIMEOUT_S:
                return self._none(f"agent {i}: vehicle link lost")
            q = state[1].quaternion_wxyz
            rotation = self._rotations.get(q)
            if rotation is None:
                rotation = self._rotations[q] = tuple(rotation_from_wxyz(q, "VehicleStateMsg.quaternion_wxyz")
                                                      .ravel().tolist())
            msg = sense[1]
            if sense is not self._good_sense[r] and (msg.v != SCHEMA_VERSION or msg.proximity
                                                     or msg.target_bearing_body):
                return self._none(f"agent {i}: measurements the team does not take (schema, proximity, target)")
            if t - msg.time_s > staleness_s:
                return self._none(f"agent {i}: no fresh measurements")
            sense_msgs.append(msg)
            rotations.append(rotation)
        return sense_msgs, rotations

    def _law(self, tick: Tick, counts, neighbours, world, released):
        """The share table after this step's releases, the failsafes on it, and eq. 20 with the speed limit."""
        t, count = tick.time_s, self._count
        received_s = self._received_s.copy()
        if not self._ticked:  # a neighbour is not stale before we start (Agent._observe_step)
            received_s[self._followed] = t
        newest: dict[int, ShareMsg] = {}
        released_from = np.zeros(count + 1, dtype=np.int64)
        last_seq = self._last_seq
        for _, _, share in released:
            j = share.agent
            released_from[j] += 1
            held = newest.get(j)
            if share.seq > (held.seq if held is not None else last_seq[j]):
                newest[j] = share
        if newest:
            received_s[list(newest)] = t
        if ((t - received_s[self._nbr]) > self._staleness_s).any():
            return self._none("a stale neighbour")  # the agent's own path holds
        n = len(self.agents)
        owners = np.repeat(np.arange(n), counts)
        ids = np.asarray(self._ids)[owners]
        keys = ids.astype(np.int64) * (count + 1) + neighbours
        at = np.minimum(np.searchsorted(self._graph_keys, keys), len(self._graph_keys) - 1)
        graph = self._graph_keys[at] == keys  # measured graph neighbours (every one alive)
        rows = np.bincount(owners[graph], minlength=n)
        if not rows.all():
            return self._none("an agent measures no live neighbour")  # its own path holds
        mutual_edges = self._mutual_edges(newest)
        mutual = mutual_edges[at[graph]]
        width = int(rows.max())
        starts = np.concatenate(([0], np.cumsum(rows)[:-1]))
        own = owners[graph]
        k = np.arange(len(own)) - starts[own]
        padded = np.full((3, n, width, 3), math.nan)
        padded[0, own, k] = world[graph]
        padded[1, own, k] = self._desired[at[graph]]
        padded[2, own, k] = mutual
        velocities = bearing_velocity_batch(padded[0], padded[1], padded[2], self._gain, self._planar)
        if not np.isfinite(velocities).all():
            return self._none("a velocity that is not finite")  # the agent's own path says why it holds
        limited = saturate_speeds_batch(velocities, self._max_speed)
        return received_s, newest, released_from, limited, mutual_edges

    def _mutual_edges(self, newest: dict[int, ShareMsg]) -> np.ndarray:
        """For each graph edge (i, j) of this process, j's bearing to i from its share (the first row for i, as
        BearingLaw.mutual_bearings takes it), NaN where j shared none: the table's, with the senders of `newest`
        taking theirs from their new shares."""
        if not newest:
            return self._edge_mutual
        shares, own, count = list(newest.values()), self._own_rows, self._count
        theirs = [share for share in shares if id(share) not in own]  # the other processes' (ours: as made)
        rows = [b for share in theirs for b in share.bearings]
        n = len(rows)
        measured = [np.fromiter((b.neighbour for b in rows), np.int64, n)]
        bearings = [np.fromiter(chain.from_iterable(b.bearing_world for b in rows), float, 3 * n).reshape(n, 3)]
        sizes = [len(share.bearings) for share in theirs]
        for share in shares:
            made = own.get(id(share))
            if made is not None:
                measured.append(made[0])
                bearings.append(made[1])
                sizes.append(len(made[0]))
        senders = np.fromiter((share.agent for share in chain(theirs, (s for s in shares if id(s) in own))),
                              np.int64, len(shares))
        measured, bearings = np.concatenate(measured), np.concatenate(bearings)
        keys = measured * (count + 1) + np.repeat(senders, sizes)
        unique, first = np.unique(keys, return_index=True)  # a share's first row for each neighbour
        at = np.minimum(np.searchsorted(self._graph_keys, unique), len(self._graph_keys) - 1)
        hit = self._graph_keys[at] == unique
        out = self._edge_mutual.copy()
        out[np.isin(self._edge_sender, senders)] = math.nan
        out[at[hit]] = bearings[first[hit]]
        return out

    def _commit(self, tick: Tick, plan, started: float) -> None:
        """The step taken: the table, each agent's counters, command, share, loop time and status."""
        (sense_msgs, counts, neighbours, ranges, world, released, received_s, newest, released_from, limited,
         self._edge_mutual) = plan
        t, step, senses = tick.time_s, tick.step, self._batch.senses
        self._ticked = True
        self.steps += 1
        self._received_s = received_s
        for j, share in newest.items():
            self._share[j], self._last_seq[j] = share, share.seq
        taken = released_from[self._nbr].sum(axis=1).tolist()
        velocities = limited.tolist()
        world_rows = world.tolist()
        neighbour_ids, range_list = neighbours.tolist(), ranges.tolist()
        send, publish = self._batch.send, self._shares.publish
        own = self._own_rows = {}  # this step's shares as made, id -> (neighbours, world bearings): used next step
        start, loop_s = 0, (time.perf_counter() - started) / len(self.agents)
        for r, a in enumerate(self.agents):
            counters, i = a.counters, self._ids[r]
            counters.ticks += 1
            if tick.late:
                counters.deadline_misses += 1
            state, sense = self._good_state[r][1], sense_msgs[r]
            received = 1 + taken[r]  # the clock tick and the released shares, then a new state and a new sense
            key = (state.step, state.time_s)
            if key != a._last_state_step:
                a._last_state_step = key
                received += 1
            key = (sense.step, sense.time_s)
            if key != a._last_sense_step:
                a._last_sense_step = key
                received += 1
            counters.received += received
            if a.mode is not Mode.RUNNING:
                a.mode, a.hold_reason = Mode.RUNNING, ""
                a._note_hold(t)
                if counters.ticks > 1:
                    a._publish_status(tick)
            x, y, z = velocities[r]
            send(CommandMsg(agent=i, step=step, time_s=t, mode="velocity", velocity_world_mps=(x, y, z),
                            yaw_rate_rps=0.0))
            end = start + counts[r]
            bearings = [SharedBearing(neighbour=neighbour_ids[k], bearing_world=tuple(world_rows[k]),
                                      range_m=range_list[k]) for k in range(start, end)]
            start = end
            a._seq += 1
            share = ShareMsg(agent=i, step=step, seq=a._seq, time_s=t, bearings=bearings, values={})
            own[id(share)] = (neighbours[start - counts[r]:start], world[start - counts[r]:start])
            publish(share)
            counters.sent += 2
            a._after_tick(tick, loop_s)
            self._good_sense[r] = senses.get(i)

    # ---------------------------------------------------------------- back to each agent's own path
    def hand_over(self) -> None:
        """Each agent as its own path would have left it: the clock, the share table (released shares in its table,
        the others queued in its fault layer), its newest checked state and measurements; shares to the followers."""
        self._shares.divert(None)
        self._reader.close()
        clock, count = self._clock, self._count
        pending = sorted(self._pending)
        for r, a in enumerate(self.agents):
            mine = a.clock
            mine._newest, mine._taken_step, mine.skipped = clock._newest, clock._taken_step, clock.skipped
            a._dt_s = self._dt_s
            a._clock_in.catch_up()
            for j, entry in a.table.entries.items():
                if entry.alive:
                    entry.share, entry.last_seq = self._share[j], self._last_seq[j]
                    entry.received_s = float(self._received_s[j])
                if self._seen_step[j] > entry.seen_step:
                    entry.seen_step = int(self._seen_step[j])
            a.faults.offer_all([(s.agent, s, s.time_s, due) for due, _, s in pending if s.agent in a.table.entries])
            state, sense = self._good_state[r], self._good_sense[r]
            if state is not None:
                a.vehicle._taken = state
                a.vehicle.readings.take(*state)
            if sense is not None:
                a.sensing._taken = sense
                a.sensing._latest = sense_reading(sense[0], sense[1], count)


def _measurements(sense_msgs: list, rotations: list, count: int):
    """Every agent's measurements of the step (SenseMsg.measurements), checked as agent.links.sim.sense_reading
    checks them, normalised as it does, and rotated to the world frame (R_wb b, as ControlStage.bearings_world
    computes it, element by element); None when one is bad."""
    counts = [len(msg.measurements) for msg in sense_msgs]
    rows = [m for msg in sense_msgs for m in msg.measurements]
    total = len(rows)
    neighbours = np.fromiter((m.neighbour for m in rows), np.int64, total)
    ranges = np.fromiter((m.range_m for m in rows), float, total)
    body = np.fromiter(chain.from_iterable(m.bearing_body for m in rows), float, 3 * total).reshape(total, 3)
    x, y, z = body[:, 0], body[:, 1], body[:, 2]
    squared = x * x + y * y + z * z
    with np.errstate(invalid="ignore"):
        bad = ((neighbours >= count) | ((ranges == ranges) & ~((ranges >= 0.0) & (ranges <= MAX_ABS_VALUE)))
               | ~((squared >= _LOW) & (squared <= _HIGH)))
    if bad.any():
        return None
    off = ~((squared - 1.0 > -UNIT_SQUARED_NORM_TOLERANCE) & (squared - 1.0 < UNIT_SQUARED_NORM_TOLERANCE))
    if off.any():
        norm = np.sqrt(squared[off])
        x, y, z = x.copy(), y.copy(), z.copy()
        x[off], y[off], z[off] = x[off] / norm, y[off] / norm, z[off] / norm
    r = np.asarray(rotations, dtype=float)[np.repeat(np.arange(len(sense_msgs)), counts)]
    world = np.stack((r[:, 0] * x + r[:, 1] * y + r[:, 2] * z, r[:, 3] * x + r[:, 4] * y + r[:, 5] * z,
                      r[:, 6] * x + r[:, 7] * y + r[:, 8] * z), axis=-1)
    return counts, neighbours, ranges, world
