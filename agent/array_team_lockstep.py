"""The lockstep array team: a lockstep process's plain bearing-law agents stepped as arrays (agent.array_team), one
wait per world step, the per-agent run's setpoints bit for bit."""

from __future__ import annotations

import asyncio
import heapq
import itertools
import time

import numpy as np

from agent.agent_faults import ProcessAgents
from agent.array_team import ALWAYS_SEEN_STEP, ArrayTeam
from agent.clock import SimClock
from agent.shares import BatchShares
from transport.bridge import pump_until
from transport.messages import Counters, ShareMsg


class LockstepArrayTeam(ArrayTeam):
    """The lockstep team: one wait per world step for every agent's inputs (agent.lockstep_batch._step_together's),
    shares released at their sender's next step as a clean FaultLayer releases them, and the per-agent run's
    setpoints bit for bit. Any agent that would hold, or inputs late past lockstep_wait_s, hands over too."""

    def __init__(self, group: ProcessAgents, shared, wakeup: asyncio.Event, shares: BatchShares) -> None:
        super().__init__(group, shared, shares)
        self._wakeup = wakeup
        self._reader = self.agents[0]._clock_in._ticks.reader(wakeup)
        self._reader_counters = Counters()
        self._clock = SimClock()
        self._dt_s = self.agents[0]._dt_s
        self._wait_s = self.agents[0].config.lockstep_wait_s
        self._pending: list = []  # (release s, order, share), as each follower's FaultLayer would queue it
        self._order = itertools.count()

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

    def _all_in(self, step: int) -> bool:
        """Agent.inputs_ready of every agent, from the batch and the team's table."""
        live = self._followed[self._alive[self._followed]]
        if self._seen_step[live].min(initial=ALWAYS_SEEN_STEP) < step - 1:
            return False
        states, senses = self._batch.states, self._batch.senses
        for i in self._ids:
            state, sense = states.get(i), senses.get(i)
            if state is None or state[1].step < step or sense is None or sense[1].step < step:
                return False
        return True

    async def run(self) -> None:
        """Step until something sets an agent apart (or the run stops): then return, for `hand_over()`. With
        HAND_OVER_AFTER_ENV=N in the environment, hand over after N steps, once the next step's inputs are in (how
        the tests check the hand-over)."""
        while not self._interrupted() and await self._step():
            pass

    async def _step(self) -> bool:
        """One world step; False: hand over before it (the per-agent path takes its tick again)."""
        status_s = 1.0 / self.agents[0].config.status_hz
        if not await pump_until(self._pump if self._ticked else self._pump_all, self._clock.ready, status_s,
                                wakeup=self._wakeup, stopped=self._interrupted):
            if self._interrupted():
                return self._handing("ops/stop or ops/fault")
            for a in self.agents:  # before the clock starts (or while it is held up), keep reporting readiness
                a.report_waiting()
            return True
        clock = self._clock
        before = (clock._taken_step, clock.skipped)
        tick = clock.take()
        ready = await pump_until(self._pump, lambda: self._all_in(tick.step), self._wait_s, wakeup=self._wakeup,
                                 stopped=self._interrupted)
        why = self._set_apart() or ("" if ready else "inputs late past lockstep_wait_s")
        started = time.perf_counter()
        t = tick.time_s
        released = []
        while not why and self._pending and self._pending[0][0] <= t + 1e-9:  # float sums of dt (FaultLayer.release)
            released.append(heapq.heappop(self._pending))
        received_s, newest, released_from = self._released(t, released)
        plan = None if why else self._plan(tick, received_s, newest)
        if plan is not None:
            why = next((f"agent {self._ids[r]}: {reason}" for r, reason in enumerate(plan[2]) if reason), "")
        if why or plan is None:
            for item in released:
                heapq.heappush(self._pending, item)
            clock._taken_step, clock.skipped = before  # the per-agent path takes this tick again
            return self._handing(why or self.why)
        self._received_s = received_s
        for j, share in newest.items():
            self._share[j], self._last_seq[j] = share, share.seq
        taken = (1 + released_from[self._nbr].sum(axis=1)).tolist()  # the clock tick, the released shares
        self._commit(tick, plan, started, taken)
        return True

    def _released(self, t: float, released: list):
        """The table as the released shares leave it (Agent._observe_step's update_all): received times, each
        sender's newest share, how many each sender released."""
        received_s = self._received_s.copy()
        if not self._ticked:  # a neighbour is not stale before we start (Agent._observe_step)
            received_s[self._followed] = t
        newest: dict[int, ShareMsg] = {}
        released_from = np.zeros(self._count + 1, dtype=np.int64)
        last_seq = self._last_seq
        for _, _, share in released:
            j = share.agent
            released_from[j] += 1
            held = newest.get(j)
            if share.seq > (held.seq if held is not None else last_seq[j]):
                newest[j] = share
        if newest:
            received_s[list(newest)] = t
        return received_s, newest, released_from

    def hand_over(self) -> None:
        """ArrayTeam.hand_over, with the clock and the shares not yet released (queued in each fault layer)."""
        super().hand_over()
        self._reader.close()
        clock, pending = self._clock, sorted(self._pending)
        for a in self.agents:
            mine = a.clock
            mine._newest, mine._taken_step, mine.skipped = clock._newest, clock._taken_step, clock.skipped
            a._dt_s = self._dt_s
            a._clock_in.catch_up()
            a.faults.offer_all([(s.agent, s, s.time_s, due) for due, _, s in pending if s.agent in a.table.entries])
