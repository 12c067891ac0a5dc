"""One agent process's side of a vehicle batch: the world's states and senses of vehicles first..last in one
sample per step, and the process's setpoints back in one message per tick (keys `batch/<first>-<last>/*`)."""

from __future__ import annotations

import asyncio
import math

from transport.keys import Keys
from transport.messages import (CommandBatchMsg, CommandMsg, Counters, RejectedMessage, SenseMsg, VehicleBatchMsg,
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


def check_state(msg: VehicleStateMsg) -> None:
    """What a receiver checks in a vehicle's state beyond the schema (RejectedMessage naming the field)."""
    w, x, y, z = msg.quaternion_wxyz
    if not 0.5 < math.sqrt(w * w + x * x + y * y + z * z) < 1.5:
        raise RejectedMessage("VehicleStateMsg.quaternion_wxyz: norm is not ~1")


def check_sense(msg: SenseMsg) -> None:
    """What a receiver checks in a vehicle's measurements beyond the schema: unit bearings."""
    for m in msg.measurements:
        x, y, z = m.bearing_body
        n = math.sqrt(x * x + y * y + z * z)
        if not 0.5 < n < 1.5:
            raise RejectedMessage(f"SenseMsg.measurements.bearing_body: norm {n:.3g} is not ~1")


class VehicleBatchLink:
    """The batch first..last, shared by the agents of this process whose vehicles lie in it.

    `poll()` decodes the newest VehicleBatchMsg once for all of them and checks each agent's entries
    (a bad entry is counted in that agent's `rejected` and dropped, the others still count); each agent's
    SimVehicle and GeometricSensing then read their own entry. A batch that does not decode at all is
    counted once, in the counters of the first agent registered. Setpoints are queued and leave as one
    CommandBatchMsg when the loop next runs its ready callbacks, i.e. after every agent woken in this
    loop iteration has acted.
    """

    def __init__(self, transport: Transport, keys: Keys, first: int, last: int, *, agent_count: int | None,
                 lockstep: bool) -> None:
        if not 0 <= first <= last:
            raise ValueError(f"a vehicle batch needs 0 <= first <= last: got {first}-{last}")
        self.first, self.last = first, last
        self._agent_count = agent_count
        self._wake = _WakeAll()
        self._inbox = transport.subscribe(keys.batch_state(first, last),
                                          inbox=transport.inbox(8, self._wake if lockstep else None, notify=lockstep))
        out = transport.publisher(keys.batch_cmd(first, last))
        self._commands = PerIteration(lambda commands: out.put(encode(
            CommandBatchMsg(first=first, last=last, commands=commands))))
        self._counters: dict[int, Counters] = {}
        self._process_counters: Counters | None = None
        self.states: dict[int, tuple[float, VehicleStateMsg]] = {}  # agent -> (received monotonic s, newest state)
        self.senses: dict[int, tuple[float, SenseMsg]] = {}
        self.held = False

    def register(self, agent: int, counters: Counters, wakeup: asyncio.Event | None) -> None:
        """Agent `agent` of this process reads its vehicle through this batch."""
        if not self.first <= agent <= self.last:
            raise ValueError(f"agent {agent} is not in vehicle batch {self.first}-{self.last}")
        self._counters[agent] = counters
        if self._process_counters is None:
            self._process_counters = counters
        if wakeup is not None:
            self._wake.events.append(wakeup)

    # ---------------------------------------------------------------- world -> agents
    def poll(self) -> None:
        """Take in what arrived (cheap when nothing did: every agent of the batch calls it each tick).

        While `held` (a process ticking its agents together polled once for all of them), it does nothing.
        """
        if self.held:
            return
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
                self._take(item.received_monotonic_s, batch.states, self.states, check_state)
                self._take(item.received_monotonic_s, batch.senses, self.senses, check_sense)

    def _take(self, received_s: float, entries: list, newest: dict, check) -> None:
        mine = self._counters
        for msg in entries:
            counters = mine.get(msg.agent)
            if counters is None:  # a vehicle of this batch whose agent runs elsewhere, or a bad id
                if not self.first <= msg.agent <= self.last and self._process_counters is not None:
                    self._process_counters.rejected += 1
                continue
            try:
                validate(msg, agent_count=self._agent_count)  # nested messages: decode checked only the schema
                check(msg)
            except RejectedMessage:
                counters.rejected += 1
                continue
            newest[msg.agent] = (received_s, msg)

    # ---------------------------------------------------------------- agents -> world
    def send(self, msg: CommandMsg) -> None:
        """Queue one setpoint; the process's setpoints of this loop iteration leave together."""
        self._commands.add(msg)

    def flush(self) -> None:
        """Send what is queued now (also at close, so a final hold or land is not lost)."""
        self._commands.flush()


def batch_links(transport: Transport, keys: Keys, spans: set[tuple[int, int]], *, agent_count: int | None,
                lockstep: bool) -> dict[tuple[int, int], VehicleBatchLink]:
    """One link per batch span this process's agents use."""
    return {span: VehicleBatchLink(transport, keys, *span, agent_count=agent_count, lockstep=lockstep)
            for span in sorted(spans)}
