"""The wall-clock array team: a process's plain bearing-law agents ticked together on one timer as arrays
(agent.array_team), holding where their failsafes say, as each agent's own loop on the wall clock does."""

from __future__ import annotations

import asyncio
import logging
import time

import numpy as np

from agent.agent_faults import ProcessAgents
from agent.array_team import ArrayTeam, array_team_eligible
from agent.clock import WallClock
from agent.shares import BatchShares
from transport.messages import ShareMsg

log = logging.getLogger("agent.lockstep_batch")  # the agent log's line for which path stepped the agents


class WallArrayTeam(ArrayTeam):
    """Wall-clock agents of one process (one epoch and rate: ProcessAgents.tick_together's) ticked as arrays: the
    shares that came are taken at each tick's poll, as each agent takes them on arrival (no impairment: no fault
    layer to pass); an agent whose failsafe holds (a stale neighbour, no fresh measurements, a lost link) holds with
    its reason, the others run the law. A fault, a stop or a bad message hands over to tick_together."""

    lockstep = False

    def __init__(self, group: ProcessAgents, shared, shares: BatchShares) -> None:
        super().__init__(group, shared, shares)
        first = self.agents[0].clock
        self._clock = WallClock(1.0 / first.period_s, first._t0)
        self._clock._k = max(a.clock._k for a in self.agents)
        self._newest: dict[int, ShareMsg] = {}  # sender -> its share taken since the last tick
        self._delivered = np.zeros(self._count + 1, dtype=np.int64)  # shares taken since the last tick, by sender

    def _take_shares(self, shares: list[ShareMsg]) -> None:
        """Valid shares of followed senders, taken now (Agent._take_share on the wall clock: seen, in the table
        unless older than the one it holds, counted in each follower's `received`)."""
        now_s, seen, last_seq, delivered = self._clock.now_s(), self._seen_step, self._last_seq, self._delivered
        for share in shares:
            j = share.agent
            delivered[j] += 1
            if share.step > seen[j]:
                seen[j] = share.step
            if share.seq > last_seq[j]:
                self._share[j], last_seq[j], self._received_s[j] = share, share.seq, now_s
                self._newest[j] = share

    async def run(self) -> None:
        """Tick until something sets an agent apart (or the run stops), then return, for `hand_over()`."""
        clock = self._clock
        while True:
            delay_s = clock.delay_to_next_s()
            if delay_s > 0.0:
                await asyncio.sleep(delay_s)
            self._shared.poll()
            why = self._set_apart()
            if why:
                self.why = why
                return
            started = time.perf_counter()
            k = clock._k
            tick = clock.take()
            if not self._ticked:  # a neighbour is not stale before we start (Agent._observe_step)
                self._received_s[self._followed] = tick.time_s
            plan = self._plan(tick, self._received_s, self._newest)
            if plan is None:
                clock._k = k  # each agent's own path takes this tick
                return
            taken = self._delivered[self._nbr].sum(axis=1).tolist()
            self._delivered[:] = 0
            self._newest = {}
            self._commit(tick, plan, started, taken)

    def hand_over(self) -> None:
        """ArrayTeam.hand_over, with each agent's clock at the team's next tick; the shares taken since the last tick
        are counted in each follower's `received` (on arrival, as its own path counts them)."""
        super().hand_over()
        taken = self._delivered[self._nbr].sum(axis=1).tolist()
        for r, a in enumerate(self.agents):
            a.clock._k = self._clock._k
            a.counters.received += taken[r]


async def tick_wall_team(group: ProcessAgents, shared) -> None:
    """Wall-clock agents of one process: as one array team while it may (agent.array_team_eligible), then
    ProcessAgents.tick_together, each agent on its own path."""
    agents = group.running()
    if not group.changed.is_set() and array_team_eligible(agents, agents[0].shares, lockstep=False):
        team = WallArrayTeam(group, shared, agents[0].shares)
        span = f"{agents[0].config.agent_id}-{agents[-1].config.agent_id}"
        log.info("agents %s tick as arrays on the wall clock (agent.array_team_wall)", span)
        try:
            await team.run()
        finally:
            team.hand_over()
            log.info("agents %s: each agent's own path from tick %d on: %s", span, team.steps, team.why)
    await group.tick_together(shared)
