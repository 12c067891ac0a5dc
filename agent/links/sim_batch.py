"""The batched link to simulated vehicles, for a process of many agents: the world's states and senses of vehicles
first..last in one sample per step, and the process's setpoints back in one message per tick (`batch/<first>-<last>/*`).
"""

from __future__ import annotations

import asyncio

from agent.links.readings import NO_SENSING_STATS, SenseReading, SensingStats
from agent.links.sim import SimSetpoints, StateReadings, check_state, sense_reading
from transport.keys import Keys
from transport.messages import (CommandBatchMsg, CommandMsg, Counters, RejectedMessage, VehicleBatchMsg,
                                VehicleStateMsg, decode_counted, encode, validate)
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

    `poll()` (the process's, once per round for all its agents) decodes each VehicleBatchMsg once and checks each
    agent's entries (a bad entry is counted in that agent's `rejected` and dropped, the others still count); each
    agent's BatchedSimVehicle and BatchedGeometricSensing then read their own entry. A batch that does not decode at
    all is counted once, in the counters of the first agent registered. Setpoints are queued and leave as one
    CommandBatchMsg when the loop next runs its ready callbacks, i.e. after every agent woken in this loop iteration
    has acted.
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
        self.states: dict[int, tuple[float, VehicleStateMsg]] = {}  # agent -> (received monotonic s, newest state)
        self.senses: dict[int, SenseReading] = {}  # agent -> its newest measurements, checked and converted

    def register(self, agent: int, counters: Counters, wakeup: asyncio.Event | None) -> None:
        """Agent `agent` of this process reads its vehicle through this batch."""
        if not self.first <= agent <= self.last:
            raise ValueError(f"agent {agent} is not in vehicle batch {self.first}-{self.last}")
        if agent in self._counters:
            return  # its vehicle and its sensing both read through this batch
        self._counters[agent] = counters
        if self._process_counters is None:
            self._process_counters = counters
        if wakeup is not None:
            self._wake.events.append(wakeup)

    # ---------------------------------------------------------------- world -> agents
    def poll(self) -> None:
        """Take in what arrived (cheap when nothing did)."""
        items = self._inbox.drain()
        if not items:
            return
        span = (self.first, self.last)

        def check(batch: VehicleBatchMsg) -> None:
            if (batch.first, batch.last) != span:
                raise RejectedMessage(f"VehicleBatchMsg.first/last: {batch.first}-{batch.last} on batch "
                                      f"{span[0]}-{span[1]}'s key")

        counters = self._process_counters or Counters()
        for item in items:  # every payload is checked and counted; the newest valid entries win
            batch = decode_counted(item.payload, VehicleBatchMsg, counters, agent_count=self._agent_count,
                                   check=check)
            if batch is not None:
                self._take(item.received_monotonic_s, batch.states, self.states, _checked_state)
                self._take(item.received_monotonic_s, batch.senses, self.senses, sense_reading)

    def _take(self, received_s: float, entries: list, newest: dict, take) -> None:
        """Each entry of an agent of this process: `take(received_s, msg)` checks it (RejectedMessage: counted in
        that agent's `rejected`) and makes what is kept as its newest."""
        mine = self._counters
        for msg in entries:
            counters = mine.get(msg.agent)
            if counters is None:  # a vehicle of this batch whose agent runs elsewhere, or a bad id
                if not self.first <= msg.agent <= self.last and self._process_counters is not None:
                    self._process_counters.rejected += 1
                continue
            try:
                validate(msg, agent_count=self._agent_count)  # nested messages: decode checked only the schema
                newest[msg.agent] = take(received_s, msg)
            except RejectedMessage:
                counters.rejected += 1

    # ---------------------------------------------------------------- agents -> world
    def send(self, msg: CommandMsg) -> None:
        """Queue one setpoint; the process's setpoints of this loop iteration leave together."""
        self._commands.add(msg)

    def flush(self) -> None:
        """Send what is queued now (also at close, so a final hold or land is not lost)."""
        self._commands.flush()


def _checked_state(received_s: float, msg: VehicleStateMsg) -> tuple[float, VehicleStateMsg]:
    check_state(msg)
    return received_s, msg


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
        """Read this vehicle's newest entry of the batch (which the process polls)."""
        newest = self._batch.states.get(self.index)
        if newest is not None and newest is not self._taken:
            self._taken = newest
            self.readings.take(*newest)

    def _send(self, msg: CommandMsg) -> None:
        self._batch.send(msg)
        self.counters.sent += 1

    def close(self) -> None:
        self._batch.flush()  # a final hold or land queued in this iteration must still leave


class BatchedGeometricSensing:
    """Synthetic bearings/ranges for agent i from its entry of the process's VehicleBatch."""

    status_reason = ""

    def __init__(self, ctx) -> None:
        self.index = ctx.config.agent_id
        self._batch = vehicle_batch(ctx)
        self._batch.register(self.index, ctx.counters, ctx.wakeup)
        self._latest: SenseReading | None = None

    def poll(self) -> None:
        self._latest = self._batch.senses.get(self.index, self._latest)

    def latest(self) -> SenseReading | None:
        return self._latest

    def stats(self) -> SensingStats:
        return NO_SENSING_STATS

    def close(self) -> None:
        pass
