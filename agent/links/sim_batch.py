"""The batched link to simulated vehicles, for a process of many agents: the world's states and senses of vehicles
first..last in one sample per step, and the process's setpoints back in one message per tick (`batch/<first>-<last>/*`).
"""

from __future__ import annotations

import asyncio

from agent.links.readings import NO_SENSING_STATS, SenseReading, SensingStats
from agent.links.sim import SimSetpoints, StateReadings, check_state, sense_reading
from transport.keys import Keys
from transport.messages import (SCHEMA_VERSION, CommandBatchMsg, CommandMsg, Counters, RejectedMessage, SenseMsg,
                                VehicleBatchMsg, VehicleStateMsg, decode_counted, encode)
from transport.per_iteration import PerIteration
from transport.session import Transport


class _WakeAll:
    """Several agents' wake-up events behind the one `set()` an Inbox calls (lockstep: each agent waits on its own)."""

    def __init__(self) -> None:
        self.events: list[asyncio.Event] = []

    def set(self) -> None:
        for event in self.events:
            event.set()


class VehicleBatch:
    """The batch first..last, shared by the agents of this process whose vehicles lie in it (one per process).

    `poll()` (the process's, once per round for all its agents) decodes the newest VehicleBatchMsg once; each
    agent's BatchedSimVehicle and BatchedGeometricSensing then read and check their own entry (a bad entry is
    counted in that agent's `rejected` and dropped, the others still count). A batch that does not decode at all is
    counted once, in the counters of the first agent registered; so are batches a newer one replaced (`superseded`).
    Setpoints are queued and leave as one CommandBatchMsg when the loop next runs its ready callbacks, i.e. after
    every agent woken in this loop iteration has acted.
    """

    def __init__(self, transport: Transport, keys: Keys, first: int, last: int, *, agent_count: int | None,
                 lockstep: bool) -> None:
        if not 0 <= first <= last:
            raise ValueError(f"a vehicle batch needs 0 <= first <= last: got {first}-{last}")
        self.first, self.last = first, last
        self._agent_count = agent_count
        self._wake = _WakeAll()
        key = keys.batch_state(first, last)
        self._inbox = transport.subscribe(key, maxlen=8, wakeup=self._wake) if lockstep else transport.poll(key, maxlen=8)
        out = transport.publisher(keys.batch_cmd(first, last))
        self._commands = PerIteration(lambda commands: out.put(encode(
            CommandBatchMsg(first=first, last=last, commands=commands))))
        self._counters: dict[int, Counters] = {}
        self._process_counters: Counters | None = None
        # agent -> (received monotonic s, its newest entry), as decoded: each agent's link checks what it reads
        self.states: dict[int, tuple[float, VehicleStateMsg]] = {}
        self.senses: dict[int, tuple[float, SenseMsg]] = {}

    def register(self, agent: int, counters: Counters, wakeup: asyncio.Event | None) -> None:
        """Agent `agent` of this process reads its vehicle through this batch."""
        if not self.first <= agent <= self.last:
            raise ValueError(f"agent {agent} is not in vehicle batch {self.first}-{self.last}")
        if self._counters.get(agent) is counters:
            return  # its vehicle and its sensing both read through this batch
        # new counters for a registered agent: it was restarted in this process (agent.agent_faults), fresh
        self._counters[agent] = counters
        if self._process_counters is None:
            self._process_counters = counters
        if wakeup is not None and all(e is not wakeup for e in self._wake.events):
            self._wake.events.append(wakeup)

    # ---------------------------------------------------------------- world -> agents
    def poll(self) -> None:
        """Take in what arrived (cheap when nothing did): the newest batch that decodes and checks.

        Batches that a newer one replaced before the loop got to them (a process behind its clock takes several in
        one poll) are not decoded, only counted in the process's `superseded`: each agent reads its newest entry
        anyway, and decoding every one of them is what kept an overloaded process behind.
        """
        items = self._inbox.drain()
        if not items:
            return
        span = (self.first, self.last)

        def check(batch: VehicleBatchMsg) -> None:
            if (batch.first, batch.last) != span:
                raise RejectedMessage(f"VehicleBatchMsg.first/last: {batch.first}-{batch.last} on batch "
                                      f"{span[0]}-{span[1]}'s key")

        counters = self._process_counters or Counters()
        for n, item in enumerate(reversed(items)):  # a batch that fails is counted, and the one before it tried
            batch = decode_counted(item.payload, VehicleBatchMsg, counters, agent_count=self._agent_count,
                                   check=check)
            if batch is not None:
                counters.superseded += len(items) - 1 - n
                self._take(item.received_monotonic_s, batch.states, self.states)
                self._take(item.received_monotonic_s, batch.senses, self.senses)
                return

    def _take(self, received_s: float, entries: list, newest: dict) -> None:
        """Each entry of an agent of this process becomes its newest, unchecked: the agent's link checks it when it
        reads it (once, however often it is read), and counts a bad one in that agent's `rejected`."""
        mine = self._counters
        for msg in entries:
            agent = msg.agent
            if agent in mine:
                newest[agent] = (received_s, msg)
            elif not self.first <= agent <= self.last and self._process_counters is not None:
                self._process_counters.rejected += 1  # else a vehicle of this batch whose agent runs elsewhere

    # ---------------------------------------------------------------- agents -> world
    def send(self, msg: CommandMsg) -> None:
        """Queue one setpoint; the process's setpoints of this loop iteration leave together."""
        self._commands.add(msg)

    def send_all(self, msgs: list[CommandMsg]) -> None:
        """`send` of each, in order."""
        for msg in msgs:
            self._commands.add(msg)

    def flush(self) -> None:
        """Send what is queued now (also at close, so a final hold or land is not lost)."""
        self._commands.flush()


def vehicle_batch(ctx) -> VehicleBatch:
    """The process's one VehicleBatch holding this agent's vehicle (made by the first agent that needs it)."""
    cfg = ctx.config
    span = cfg.batch_of(cfg.agent_id)
    if span is None:
        raise ValueError(f"agent {cfg.agent_id} is in none of the batches {cfg.batches}")
    return ctx.shared.get(("vehicle_batch", span), lambda: VehicleBatch(
        ctx.transport, ctx.keys, *span, agent_count=cfg.count, lockstep=cfg.lockstep))


class BatchedSimVehicle(SimSetpoints):
    """Vehicle i of the MuJoCo world read from (and commanded through) the process's VehicleBatch."""

    def __init__(self, ctx) -> None:
        self.index, self.counters = ctx.config.agent_id, ctx.counters
        self._batch = vehicle_batch(ctx)
        self._batch.register(self.index, ctx.counters, ctx.wakeup)
        self._taken: tuple | None = None  # the (received, message) last converted
        self.readings = StateReadings()

    def poll(self) -> None:
        """Read this vehicle's newest entry of the batch (which the process polls), checked once: a bad one is
        counted in `rejected` and the reading before it kept."""
        newest = self._batch.states.get(self.index)
        if newest is not None and newest is not self._taken:
            self._taken = newest
            received_s, msg = newest
            try:
                if msg.v != SCHEMA_VERSION:
                    raise RejectedMessage(f"VehicleStateMsg.v: schema version {msg.v}, expected {SCHEMA_VERSION}")
                check_state(msg)
            except RejectedMessage:
                self.counters.rejected += 1
                return
            self.readings.take(received_s, msg)

    def _send(self, msg: CommandMsg) -> None:
        self._batch.send(msg)
        self.counters.sent += 1

    def close(self) -> None:
        self._batch.flush()  # a final hold or land queued in this iteration must still leave


class BatchedGeometricSensing:
    """Synthetic bearings/ranges for agent i from its entry of the process's VehicleBatch."""

    status_reason = ""

    def __init__(self, ctx) -> None:
        self.index, self._counters, self._count = ctx.config.agent_id, ctx.counters, ctx.config.count
        self._batch = vehicle_batch(ctx)
        self._batch.register(self.index, ctx.counters, ctx.wakeup)
        self._latest: SenseReading | None = None
        self._taken: tuple | None = None  # the (received, message) last converted

    def poll(self) -> None:
        """Read this agent's newest measurements of the batch, checked and converted once (agent.links.sim.
        sense_reading); a bad entry is counted in `rejected` and the reading before it kept."""
        newest = self._batch.senses.get(self.index)
        if newest is not None and newest is not self._taken:
            self._taken = newest
            try:
                self._latest = sense_reading(newest[0], newest[1], self._count)
                self._counters.rejected += self._latest.rejected_entries
            except RejectedMessage:
                self._counters.rejected += 1

    def latest(self) -> SenseReading | None:
        return self._latest

    def stats(self) -> SensingStats:
        return NO_SENSING_STATS

    def close(self) -> None:
        pass
