"""What a run's own timing figures say: whether it can be reproduced bit for bit, and whether it kept its pace."""

from __future__ import annotations

# a realtime run kept its pace when the world kept up with the wall clock and the agents met their deadlines; the
# realtime tests assert convergence only on such runs (with no spare CPU they assert what holds under any load)
PACE_MIN_REALTIME_FACTOR = 0.95
PACE_MAX_DEADLINE_MISS_RATIO = 0.02   # of the agents' ticks
PACE_MAX_AGENT_MISS_RATIO = 0.10      # of any one agent's ticks (a starved host or process hides in the totals)
PACE_MAX_SUPERSEDED_RATIO = 0.02      # vehicle batches replaced unread, per agent tick
PACE_MAX_STEP_OVERRUN_RATIO = 0.02    # of the world's steps
PACE_MIN_TICK_RATIO = 0.9             # agent ticks run (a late tick skips the periods it missed) over those due
PACE_MAX_EXPOSURES_DROPPED_RATIO = 0.02  # vision: camera exposures due while the world's render thread was busy


def reproducibility(summary: dict, *, deadline_misses: int, lockstep_deadline_s: float) -> dict:
    """`reproducible` (a seeded lockstep run in which nothing was late: the same summary every time) and, when not,
    `not_reproducible_because`: the late commands, missed commands and missed inputs that did happen."""
    because: list[str] = []
    if summary["mode"] != "lockstep":
        because.append("realtime: the world steps on the wall clock")
    else:
        m = summary["messages"]
        if m["commands_missed"]:
            because.append(f"the world stepped without {m['commands_missed']} commands of live agents "
                           f"(world.lockstep_deadline_s = {lockstep_deadline_s} s passed)")
        if m["late_commands"]:
            because.append(f"{m['late_commands']} commands came after their step (lost)")
        if deadline_misses:
            because.append(f"agents acted {deadline_misses} times without all their inputs "
                           f"(waited world.lockstep_deadline_s) or skipped steps")
        kinds = sorted({f["kind"] for f in summary["faults_applied"]})
        if kinds:  # seeded link impairments are the agents' own; scheduled faults come from the supervisor
            because.append(f"scheduled faults ({', '.join(kinds)}) are applied when the supervisor sees their "
                           f"time, not at a fixed step")
    return {"reproducible": not because, "not_reproducible_because": because}


def pace(summary: dict, *, world_steps: int, agent_ticks: int, ticks_due: float | None = None,
         agent_miss_ratios: dict[int, float] | None = None, exposures: tuple[int, int] = (0, 0)) -> dict:
    """Realtime: `kept_pace` and, when not, `pace_missed_because` (the figures that say the run lacked the CPU).
    `ticks_due`: the agents' loop ticks the run's duration holds (None where faults change who runs);
    `agent_miss_ratios`: each agent's own share of late ticks; `exposures`: vision's (rendered, dropped) vehicle
    exposures. Lockstep keeps no pace: None."""
    if summary["mode"] == "lockstep":
        return {"kept_pace": None, "pace_missed_because": []}
    because: list[str] = []
    factor = summary["realtime_factor"]
    if factor is None or factor < PACE_MIN_REALTIME_FACTOR:
        because.append(f"realtime factor {factor} < {PACE_MIN_REALTIME_FACTOR}")
    if summary["world_stall_s"] > 0:
        because.append(f"the world stalled for {summary['world_stall_s']} s")
    overruns = summary["world_step_overruns"]
    if overruns > PACE_MAX_STEP_OVERRUN_RATIO * max(world_steps, 1):
        because.append(f"{overruns} of {world_steps} world steps began over a period late")
    skipped = summary.get("world_steps_skipped", 0)
    if skipped > PACE_MAX_STEP_OVERRUN_RATIO * max(world_steps, 1):
        because.append(f"the world dropped {skipped} of {world_steps} steps to keep the wall clock "
                       f"(external vehicles fly on)")
    miss = summary["loop_deadline_miss_ratio"]
    if miss > PACE_MAX_DEADLINE_MISS_RATIO:
        because.append(f"agents missed {miss:.1%} of their loop deadlines (> {PACE_MAX_DEADLINE_MISS_RATIO:.0%})")
    starved = sorted(i for i, r in (agent_miss_ratios or {}).items() if r > PACE_MAX_AGENT_MISS_RATIO)
    if starved:
        worst = max(agent_miss_ratios[i] for i in starved)
        because.append(f"agents {starved[:10]} each missed over {PACE_MAX_AGENT_MISS_RATIO:.0%} of their loop "
                       f"deadlines (worst {worst:.1%})")
    rendered, dropped = exposures
    if dropped > PACE_MAX_EXPOSURES_DROPPED_RATIO * max(rendered + dropped, 1):
        because.append(f"the world's render thread was busy for {dropped} of {rendered + dropped} camera exposures "
                       f"(dropped)")
    if ticks_due and agent_ticks < PACE_MIN_TICK_RATIO * ticks_due:  # none reported at all counts as none run
        because.append(f"agents ran {agent_ticks} of the {ticks_due:.0f} loop ticks due")
    superseded = summary["messages"]["superseded"]
    if superseded > PACE_MAX_SUPERSEDED_RATIO * max(agent_ticks, 1):
        because.append(f"agent processes fell behind their clocks: {superseded} vehicle batches replaced unread "
                       f"in {agent_ticks} ticks")
    if summary["watchdog_holds"] and not summary["faults_applied"]:  # no fault to explain a late command
        because.append(f"the world held vehicles {summary['watchdog_holds']} times for want of a fresh command")
    return {"kept_pace": not because, "pace_missed_because": because}
