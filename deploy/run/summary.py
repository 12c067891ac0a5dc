"""What a run leaves behind: the truth timeline, the metrics of summary.json, and the files it writes."""

from __future__ import annotations

import contextlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control.formation_metrics import (bearing_errors_deg, bearing_errors_up_to_yaw_deg, distance_errors_m,
                                      min_pairwise_distance_m)
from deploy.metrics.target import TargetRecord
from deploy.run.reproducibility import pace, reproducibility
from transport.messages import ShareBatchMsg, ShareMsg, StatusMsg, TruthMsg, WorldStatusMsg, decode

CONVERGE_HOLD_S = 2.0  # converged = max bearing error below the threshold for this long, to the end


@dataclass
class RunRecord:
    """Filled by the supervisor while the run goes; turned into summary.json at the end."""

    plan: object
    times_s: list[float] = field(default_factory=list)
    positions_m: list[np.ndarray] = field(default_factory=list)
    last_time_s: float = 0.0
    deaths: list[tuple[int, float]] = field(default_factory=list)
    rejoins: list[tuple[int, float]] = field(default_factory=list)
    faults_applied: list[dict] = field(default_factory=list)
    statuses: dict[int, StatusMsg] = field(default_factory=dict)
    world_status: WorldStatusMsg | None = None
    killed: set[int] = field(default_factory=set)
    alive_at_end: list[int] = field(default_factory=list)
    wall_s: float = 0.0
    startup_s: float = 0.0
    supervisor_decode_errors: int = 0
    router_tls: bool = False  # the run's router endpoint is tls/ (secure runs)
    refused: dict[str, int] = field(default_factory=dict)  # what the supervisor did not believe, by kind (truth, status)
    prearm: dict[int, list[str]] = field(default_factory=dict)  # MAVLink: each agent's autopilot prearm refusals seen
    status: str = "completed"            # completed | failed | interrupted
    failure: dict | None = None          # what failed, when and how (None when completed)
    summary_written: bool = False        # summary.json of this run is on disk
    created_s: float = field(default_factory=time.monotonic)  # the supervisor's start: failures' wall times
    rss_mb: dict[str, list[float]] = field(default_factory=dict)   # process name -> samples
    shm_mb: dict[str, list[float]] = field(default_factory=dict)   # process name -> shared-memory part of each sample
    cpu_s: dict[str, list[tuple[float, float]]] = field(default_factory=dict)  # name -> (monotonic, cpu s)
    estimates: list[tuple[float, int, list[float], list[float]]] = field(default_factory=list)  # (t, i, R_i, T_i)

    last_shares: dict[int, ShareMsg] = field(default_factory=dict)  # position estimated: each agent's latest
    target: TargetRecord = field(default_factory=TargetRecord)      # [target]: truth, measurements, estimates
    closest_pair_m: float = math.inf  # the least vehicle distance over every physics step (when the world tracks it)
    closest_pairs: list[tuple[float, float]] = field(default_factory=list)  # (t, least distance since last truth)
    # the live edges as an index array, for the alive set they were made for: made again only when it changes (a
    # 500-robot run's 1,500 edges as a fresh list and array at every truth were most of the supervisor's CPU)
    _live_edges_for: tuple[frozenset, np.ndarray] | None = None
    _max_error_for: tuple[float, float] = (math.nan, math.nan)  # (truth time, its max bearing error): when asked
    scheduling: dict[str, str] = field(default_factory=dict)  # world, routers: the CPU class each ran in

    @property
    def keeps_shares(self) -> bool:
        """Whether the supervisor keeps the agents' latest shares: their measurements, for the centralized
        localization the `estimation` block compares with."""
        estimation = self.plan.scenario.estimation
        return estimation.position != "none" or estimation.target != "none"

    def add_shares(self, payload: bytes, batch: bool) -> None:
        shares = decode(payload, ShareBatchMsg).shares if batch else [decode(payload, ShareMsg)]
        for share in shares:
            self.last_shares[share.agent] = share
            if share.values:
                self.target.add_share(share.agent, share.values)

    def add_prearm(self, status: StatusMsg) -> None:
        """The autopilot's prearm refusals ("PreArm: ...", "Arm: ..." STATUSTEXT) an agent's status reason names, each
        kept once (the last 8): why a vehicle took long to arm, or never did."""
        for part in status.reason.split("; "):
            if part.startswith(("PreArm:", "Arm:")):
                seen = self.prearm.setdefault(status.agent, [])
                if part not in seen:
                    seen.append(part)
                    del seen[:-8]

    def add_estimates(self, status: StatusMsg) -> None:
        """An agent's status with an [estimation] estimate in it: kept for the `estimation` block."""
        if status.estimated_rotation or status.estimated_position_m:
            self.estimates.append((status.time_s, status.agent, list(status.estimated_rotation),
                                   list(status.estimated_position_m)))

    def fail(self, what: str, reason: str, *, exit_code: int | None = None, signal: str | None = None,
             status: str = "failed") -> None:
        """Note why the run did not complete: the first cause is `failure`, later ones are listed under its `also`.

        When: the sim time of the last world step seen and the wall time since the supervisor started."""
        if self.failure is not None:
            self.failure.setdefault("also", []).append(reason)
            if status == "failed":
                self.status = "failed"  # a failed write after an interrupt still makes the outputs incomplete
            return
        self.status = status
        self.failure = {"what": what, "reason": reason, "at_sim_s": self.last_time_s,
                        "at_wall_s": round(time.monotonic() - self.created_s, 3), "exit_code": exit_code,
                        "signal": signal}

    def refuse(self, kind: str) -> None:
        self.refused[kind] = self.refused.get(kind, 0) + 1

    def truth_belongs_to_the_run(self, truth: TruthMsg) -> bool:
        """The world's truth of this run: every vehicle, a step k at time k dt (to half a step) within the run.
        Anything else on world/truth (a forged sample at t = 1000 s, another run's) is refused and counted."""
        dt = self.plan.world.control_period_s
        duration_s = self.plan.scenario.duration_s
        ok = (len(truth.positions_m) == self.plan.scenario.agents.count and 0.0 <= truth.time_s <= duration_s + dt
              and abs(truth.time_s - truth.step * dt) <= 0.5 * dt)
        if not ok:
            self.refuse("truth")
        return ok

    def add_truth(self, truth: TruthMsg) -> None:
        if not self.truth_belongs_to_the_run(truth):
            return
        if truth.closest_pair_m >= 0:
            self.closest_pair_m = min(self.closest_pair_m, truth.closest_pair_m)
            self.closest_pairs.append((truth.time_s, truth.closest_pair_m))
        if truth.target_k >= 0:
            self.target.add_truth(truth.target_k, truth.target_m)
            if self.plan.scenario.control.follow == "target":
                self.target.add_centroid(truth.target_k, truth.time_s, truth.positions_m)
        if self.times_s and truth.time_s <= self.times_s[-1]:
            return  # the world repeats its initial state until the clock starts
        positions = np.asarray(truth.positions_m, dtype=float)
        self.times_s.append(truth.time_s)
        self.positions_m.append(positions)
        self.last_time_s = truth.time_s

    @property
    def last_max_error_deg(self) -> float:
        """The max bearing error over the live edges at the newest truth sample (NaN before one or without edges),
        computed when asked, once per sample: the progress bar asks ten times a second, the world sends 20 truths."""
        if not self.positions_m:
            return math.nan
        time_s, error_deg = self._max_error_for
        if time_s == self.last_time_s:
            return error_deg
        positions = self.positions_m[-1]
        alive = frozenset(range(len(positions))) - self.killed
        if self._live_edges_for is None or self._live_edges_for[0] != alive:
            self._live_edges_for = (alive, np.array(_live_edges(self.plan.edges, alive), dtype=int).reshape(-1, 2))
        edges = self._live_edges_for[1]
        error_deg = (float(bearing_errors(self.plan)(positions, self.plan.desired_m, edges).max()) if len(edges)
                     else math.nan)
        self._max_error_for = (self.last_time_s, error_deg)
        return error_deg


def bearing_errors(plan):
    """The bearing-error metric of a run: with [estimation] frame = "local" the robots share no heading (only
    gravity), so the formation's is free and errors are taken up to one yaw."""
    return bearing_errors_up_to_yaw_deg if plan.scenario.estimation.frame == "local" else bearing_errors_deg


def _live_edges(edges, alive: set[int]) -> list[tuple[int, int]]:
    return [(i, j) for i, j in edges if i in alive and j in alive]


def time_to_converge(times_s: np.ndarray, max_error_deg: np.ndarray, threshold_deg: float) -> float | None:
    """Earliest time after which the max error stays below threshold to the end, if that lasts >= 2 s."""
    if len(times_s) == 0:
        return None
    below = max_error_deg < threshold_deg
    if not below[-1]:
        return None
    k = len(below) - 1
    while k > 0 and below[k - 1]:
        k -= 1
    if times_s[-1] - times_s[k] < CONVERGE_HOLD_S - 1e-9:
        return None
    return float(times_s[k])


def outcome_fields(record: RunRecord) -> dict:
    """`status` and, unless the run completed, its `failure` (only a completed run can have converged)."""
    return {"status": record.status, **({"failure": record.failure} if record.failure is not None else {})}


def compute_summary(record: RunRecord) -> tuple[dict, dict]:
    """(summary.json dict, arrays for plots)."""
    plan = record.plan
    s = plan.scenario
    alive = set(record.alive_at_end)
    edges = _live_edges(plan.edges, alive)
    times = np.asarray(record.times_s)
    traj = np.asarray(record.positions_m) if record.positions_m else np.zeros((0, s.agents.count, 3))
    per_edge = (np.array([bearing_errors(plan)(p, plan.desired_m, edges) for p in traj])
                if len(traj) and edges else np.zeros((len(traj), 0)))
    max_err = per_edge.max(axis=1) if per_edge.size else np.full(len(traj), np.nan)
    allow_scale = s.control.law == "bearing"
    dist_edge = (np.array([distance_errors_m(p, plan.desired_m, edges, allow_scale) for p in traj])
                 if len(traj) and edges else np.zeros((len(traj), 0)))
    desired_len = np.array([np.linalg.norm(plan.desired_m[j] - plan.desired_m[i]) for i, j in edges])
    rel_edge = np.abs(dist_edge) / desired_len if dist_edge.size else dist_edge
    if s.control.law == "ibvr":  # IBVR regulates distances (areas): converged on the relative distance error
        ttc = (time_to_converge(times, rel_edge.max(axis=1), s.control.converge_distance_rel)
               if rel_edge.size else None)
    else:
        ttc = time_to_converge(times, max_err, s.control.converge_bearing_deg) if per_edge.size else None
    alive_idx = sorted(alive)
    min_dist = (min(min_pairwise_distance_m(p[alive_idx]) for p in traj) if len(traj) and len(alive_idx) > 1
                else math.inf)
    counters = [st.counters for st in record.statuses.values()]
    ticks = sum(c.ticks for c in counters)
    ws = record.world_status
    sim_s = float(times[-1]) if len(times) else 0.0
    wall = ws.wall_s if ws is not None and ws.wall_s > 0 else record.wall_s

    def stats(values: np.ndarray) -> dict:
        if values.size == 0:
            return {"max": None, "mean": None}
        return {"max": float(values.max()), "mean": float(values.mean())}

    summary = {
        "scenario": s.name,
        "seed": s.seed,
        **outcome_fields(record),
        "agents": s.agents.count,
        "alive_at_end": len(alive),
        "duration_sim_s": sim_s,
        "wall_s": round(record.wall_s, 3),
        "realtime_factor": round(sim_s / wall, 4) if wall > 0 else None,
        "converged": ttc is not None and record.status == "completed",
        "time_to_converge_s": ttc,
        "final_bearing_error_deg": stats(per_edge[-1] if len(per_edge) else np.zeros(0)),
        "final_distance_error_m": stats(dist_edge[-1] if len(dist_edge) else np.zeros(0)),
        "final_distance_error_rel": stats(rel_edge[-1] if len(rel_edge) else np.zeros(0)),
        "min_pairwise_distance_m": None if not math.isfinite(min_dist) else float(min_dist),
        **_physics_rate_closest(record),
        "messages": {
            "sent": sum(c.sent for c in counters) + (ws.published if ws else 0),
            "received": sum(c.received for c in counters) + (ws.commands if ws else 0),
            "dropped_injected": sum(c.dropped_injected for c in counters),
            "dropped_partition": sum(c.dropped_partition for c in counters),
            "dropped_overflow": sum(c.dropped_overflow for c in counters),
            "decode_errors": sum(c.decode_errors for c in counters) + (ws.decode_errors if ws else 0),
            "rejected": sum(c.rejected for c in counters) + (ws.rejected if ws else 0),
            "late_commands": ws.late_commands if ws else 0,
            "commands_missed": ws.commands_missed if ws else 0,  # lockstep: stepped without them (deadline)
            # vehicle batches a newer one replaced before an agent process read them (it was behind its clock)
            "superseded": sum(c.superseded for c in counters),
        },
        "loop_deadline_miss_ratio": (sum(c.deadline_misses for c in counters) / ticks) if ticks else 0.0,
        "mode": s.mode,
        "vehicle": s.agents.vehicle,
        "dimension": s.dimension,
        "law": s.control.law,
        "edges": [list(e) for e in plan.edges],
        "faults_applied": record.faults_applied,
        "deaths_seen": [{"agent": i, "at_s": t} for i, t in record.deaths],
        "rejoins_seen": [{"agent": i, "at_s": t} for i, t in record.rejoins],
        "watchdog_holds": ws.watchdog_holds if ws else 0,
        "world_step_overruns": ws.step_overruns if ws else 0,
        "world_stall_s": round(ws.stall_s, 3) if ws else 0.0,
        "world_steps_skipped": ws.steps_skipped if ws else 0,
        "live_graph": _live_graph(plan, alive_idx, edges),
    }
    summary.update(reproducibility(summary, deadline_misses=sum(c.deadline_misses for c in counters),
                                   lockstep_deadline_s=s.world.lockstep_deadline_s))
    ticks_due = None if record.faults_applied else s.agents.count * s.control.rate_hz * sim_s
    miss_ratios = {i: st.counters.deadline_misses / st.counters.ticks for i, st in record.statuses.items()
                   if st.counters.ticks}
    exposures = ((ws.camera_frames // max(s.sensing.cameras, 1), ws.camera_exposures_dropped)
                 if ws and s.sensing.mode == "vision" else (0, 0))
    summary.update(pace(summary, world_steps=ws.step if ws else 0, agent_ticks=ticks, ticks_due=ticks_due,
                        agent_miss_ratios=miss_ratios, exposures=exposures))
    if s.security.enabled:  # plain runs keep their keys
        summary["security"] = {"enabled": True, "keys": s.security.keys, "router_tls": record.router_tls}
    outages = _link_outages(record)
    if outages:
        summary["link_outages"] = outages
    if record.refused:  # what reached the supervisor that it did not believe (defence in depth, secure or not)
        summary["refused_by_supervisor"] = dict(sorted(record.refused.items()))
    if record.prearm:  # MAVLink: what the autopilots refused to arm for, on the way to the run
        summary["prearm_refusals"] = {str(i): texts for i, texts in sorted(record.prearm.items())}
    if s.world.vehicles == "external":  # autopilots that took off for the run and land after it
        finals = {i: st.reason for i, st in sorted(record.statuses.items()) if st.final}
        summary["external_vehicles"] = {
            "landed": [i for i, reason in finals.items() if reason == "landed and disarmed"],
            "not_landed": {str(i): finals.get(i, "no final status")
                           for i in range(s.agents.count) if finals.get(i) != "landed and disarmed"}}
    plugin_errors = sum(c.plugin_errors for c in counters)
    if plugin_errors:  # ticks a law or estimator raised on (each held its robot, reason in the agent's status)
        summary["plugin_errors"] = plugin_errors
        summary["plugin_failures"] = sorted({st.reason for st in record.statuses.values() if " raised " in st.reason})
    if s.sensing.mode == "vision":
        perception = [st.perception_ms_per_frame for st in record.statuses.values() if st.perception_ms_per_frame]
        summary["vision"] = {
            "camera_frames": ws.camera_frames if ws else 0,
            "render_ms_per_frame": round(ws.render_ms_per_frame, 3) if ws else None,
            "perception_ms_per_frame_mean": round(float(np.mean(perception)), 3) if perception else None,
            "frames_skipped": sum(st.frames_skipped for st in record.statuses.values()),
            "world_exposures_dropped": ws.camera_exposures_dropped if ws else 0,  # realtime: no time to draw them
            "perception_errors": sum(st.perception_errors for st in record.statuses.values()),
        }
    qp = _qp_times(record)
    if qp:
        summary["qp_ms"] = qp
    arrays = {"times_s": times, "trajectory_m": traj, "bearing_error_deg": per_edge, "distance_error_m": dist_edge,
              "edges": edges}
    from deploy.metrics.estimation import estimation_summary
    estimation, arrays["estimation"] = estimation_summary(record)
    from deploy.metrics.target import target_summary
    tracked, arrays["target"] = target_summary(record)
    if tracked is not None:
        estimation = {**(estimation or {}), **tracked}
    if estimation is not None:  # only runs that estimate: other summaries keep their keys
        summary["estimation"] = estimation
    return summary, arrays


def _link_outages(record: RunRecord) -> list[dict]:
    """Each link_down as the rest of the swarm saw it (through liveliness): when the cut host's agents were seen
    gone, and when they were seen back after the link came up."""
    applied = record.faults_applied
    out = []
    for down in (f for f in applied if f.get("kind") == "link_down"):
        up = next((f for f in applied if f.get("kind") == "link_up" and f["host"] == down["host"]
                   and f["at_s"] >= down["at_s"]), None)
        agents = set(down["agents"])
        gone = [(i, t) for i, t in record.deaths if i in agents and t >= down["at_s"]]
        back = [(i, t) for i, t in record.rejoins if i in agents and up is not None and t >= up["at_s"]]
        end_s = (up["at_s"] if up else math.inf) + 1.0
        held = {i: [h for h in record.statuses[i].holds if down["at_s"] - 1.0 <= h.start_s <= end_s]
                for i in sorted(agents) if i in record.statuses}
        first_hold = [min(h.start_s for h in spans) for spans in held.values() if spans]
        out.append({"host": down["host"], "agents": sorted(agents), "down_at_s": down["at_s"],
                    # the cut side: when its agents held (their own statuses, delivered once the link was back)
                    "cut_side_holds": [{"agent": i, "from_s": h.start_s, "to_s": h.end_s, "reason": h.reason}
                                       for i, spans in held.items() for h in spans],
                    "all_held_after_s": (max(first_hold) - down["at_s"] if len(first_hold) == len(agents)
                                         else None),
                    "up_at_s": up["at_s"] if up else None,
                    "seen_gone": [{"agent": i, "at_s": t} for i, t in gone],
                    "seen_back": [{"agent": i, "at_s": t} for i, t in back],
                    "all_seen_gone_after_s": (max(t for _, t in gone) - down["at_s"]
                                              if {i for i, _ in gone} == agents else None),
                    "all_back_after_s": (max(t for _, t in back) - up["at_s"]
                                         if up and {i for i, _ in back} == agents else None)})
    return out


def _physics_rate_closest(record: RunRecord) -> dict:
    """Flocking and safety cbf runs: the least distance between any two vehicles over every physics step (the world
    tracks it), beside the alive agents' figure at the control rate above."""
    if not record.plan.world.track_closest_pair:
        return {}
    closest = record.closest_pair_m
    return {"min_pairwise_distance_physics_m": float(closest) if math.isfinite(closest) else None,
            "safety_distance_m": record.plan.scenario.control.safety_distance_m}


def _qp_times(record: RunRecord) -> dict:
    """Per agent: the median and p99 of its recent QP solve times (ms), and the QPs it solved, from its last status."""
    rows = {i: st for i, st in sorted(record.statuses.items()) if st.qp_solves}
    if not rows:
        return {}
    return {"agents": list(rows), "p50": [round(st.qp_ms_p50, 4) for st in rows.values()],
            "p99": [round(st.qp_ms_p99, 4) for st in rows.values()],
            "solves": [st.qp_solves for st in rows.values()],
            "p50_max": round(max(st.qp_ms_p50 for st in rows.values()), 4)}


def rss_growth(samples: dict[str, list[float]], settle_samples: int = 5) -> dict:
    """Per process: RSS growth from a settled early sample to the last one, in percent (the soak figure)."""
    out = {}
    for name, values in samples.items():
        if len(values) > settle_samples + 1:
            base = values[settle_samples]
            out[name] = 100.0 * (values[-1] - base) / base
    return out


def _live_graph(plan, alive: list[int], edges: list[tuple[int, int]]) -> dict:
    """The graph among the agents alive at the end, and whether its formation is still bearing-rigid."""
    from control.rigidity import bearing_rigidity
    index = {a: k for k, a in enumerate(alive)}
    report = bearing_rigidity(plan.desired_m[alive], [(index[i], index[j]) for i, j in edges],
                              plan.scenario.dimension) if len(alive) >= 2 else None
    return {"agents": alive, "edges": [list(e) for e in edges],
            "bearing_rigid": bool(report.rigid) if report else False,
            "reason": report.reason if report else "fewer than two agents alive"}


def _rss_summary(samples: dict[str, list[float]], per_process: int) -> dict:
    """Last RSS sample per process: the world's, and per agent (agent processes divided by agents in them)."""
    agents = [v[-1] for k, v in samples.items() if k.startswith("agents-") and v]
    world = samples.get("world", [])
    return {
        "world": round(world[-1], 1) if world else None,
        "per_agent_mean": round(sum(agents) / len(agents) / per_process, 1) if agents else None,
        "per_agent_max": round(max(agents) / per_process, 1) if agents else None,
    }


def _cpu_summary(samples: dict[str, list[tuple[float, float]]], per_process: int) -> dict:
    """CPU used while running (first to last sample, start-up excluded), as a fraction of one core."""
    def share(v: list[tuple[float, float]]) -> float | None:
        return (v[-1][1] - v[0][1]) / (v[-1][0] - v[0][0]) if len(v) >= 2 and v[-1][0] > v[0][0] else None
    agents = [x for k, v in samples.items() if k.startswith("agents-") and (x := share(v)) is not None]
    world = share(samples.get("world", []))
    others = {name: share(samples.get(name, [])) for name in ("router", "supervisor", "view") if name != "view"
              or name in samples}  # the view process of `run --view` (its Rerun server is its child, not counted)
    return {
        "world": round(world, 4) if world is not None else None,
        **{name: round(x, 4) if x is not None else None for name, x in others.items()},
        "per_agent_mean": round(sum(agents) / len(agents) / per_process, 4) if agents else None,
        "all_agents": round(sum(agents), 3) if agents else None,
    }


def plan_per_process(record: RunRecord) -> int:
    return record.plan.scenario.agents.per_process


def write_outputs(record: RunRecord, out_dir: Path) -> dict:
    """summary.json, resources.json and plots/ into out_dir; returns the summary.

    A write that fails (a full disk) is noted in the record as the run's failure, not raised: summary.json goes
    first (small, so it most likely fits) and is written again saying which later write failed. Plots are not
    attempted on a disk that already refused a write."""
    summary, arrays = compute_summary(record)
    # machine-dependent figures live apart, so summary.json of a seeded lockstep run is reproducible
    without_shm = {k: [r - m for r, m in zip(v, record.shm_mb.get(k, [0.0] * len(v)))]
                   for k, v in record.rss_mb.items()}
    ws = record.world_status
    resources = {"rss_mb": _rss_summary(record.rss_mb, plan_per_process(record)),
                 "rss_mb_excluding_shared_memory": _rss_summary(without_shm, plan_per_process(record)),
                 "cpu_core_fraction": _cpu_summary(record.cpu_s, plan_per_process(record)),
                 "rss_growth_percent": {k: round(v, 2) for k, v in rss_growth(record.rss_mb).items()},
                 "world_longest_step_gap_s": round(ws.longest_step_gap_s, 3) if ws else None,
                 "startup_s": round(record.startup_s, 3), "wall_s": round(record.wall_s, 3),
                 "scheduling": dict(record.scheduling)}

    def attempt(name: str, write) -> bool:
        try:
            write()
            return True
        except OSError as exc:
            record.fail(f"write {name}", f"could not write {out_dir / name}: {exc.strerror or exc}")
            summary.update(outcome_fields(record), converged=False)
            return False

    def plots() -> None:
        from deploy.metrics.plots import write_run_plots
        write_run_plots(out_dir / "plots", record.plan, arrays)
        from deploy.metrics.estimation import write_estimation_plot
        write_estimation_plot(out_dir / "plots", arrays["estimation"])
        from deploy.metrics.target import write_target_plot
        write_target_plot(out_dir / "plots", arrays.get("target", {}))
        from deploy.metrics.plots import write_closest_pair_plot
        write_closest_pair_plot(out_dir / "plots", record.closest_pairs, record.plan.scenario.control.safety_distance_m)

    record.summary_written = attempt("summary.json", lambda: _write_json(out_dir / "summary.json", summary))
    from deploy.view.feed import SCENE_NAME, scene_of  # what `zenflock view` draws besides the log
    later = [attempt("resources.json", lambda: _write_json(out_dir / "resources.json", resources)),
             attempt(SCENE_NAME, lambda: _write_json(out_dir / SCENE_NAME, scene_of(record.plan)))]
    if not (record.failure or {}).get("what", "").startswith("write "):
        later.append(attempt("plots/", plots))
    if record.summary_written and not all(later):  # say which write failed
        record.summary_written = attempt("summary.json", lambda: _write_json(out_dir / "summary.json", summary))
    return {**summary, "resources": resources}


def _write_json(path: Path, content: dict) -> None:
    """Whole or not at all: a file a full disk cut short is removed, not left as half a JSON document."""
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        path.write_text(json.dumps(content, indent=2) + "\n")
    except OSError:
        with contextlib.suppress(OSError):
            path.unlink(missing_ok=True)
        raise
