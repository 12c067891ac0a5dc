"""`zenflock bench family`: issue 15's quadrotor family, each member beside the same scenario on point vehicles.

The acceptance: quadrotors — 3 to 7, 3-D, `bearing` and `bearing_distance`, complete and knn graphs, 0-0.5 deg
bearing noise, direct and MAVLink links — converge below max(1 deg, 3x the noise) within 40 s and stay there, in at
most twice the point vehicles' time. tests/deploy/run/test_quadrotor_family.py runs one member; this bench runs the rest:
40 members (60 realtime runs of 40 s, about 1 h on 2 cores), --quick 5 of them (about 10 min).
"""

from __future__ import annotations

import itertools
import json
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from deploy.bench.dispatch import BenchOptions
from deploy.user_errors import RunError, UsageError

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "quad3.toml"  # rate, speed limit, altitude
SIZES = (3, 5, 7)
LAWS = ("bearing", "bearing_distance")
GRAPHS = ("complete", "knn")
NOISES_DEG = (0.0, 0.5)
LINKS = ("zenoh", "mavlink")
MODES = ("realtime", "lockstep")
DURATION_S = 40.0  # the acceptance's "within 40 s"
MAX_TIME_RATIO = 2.0  # quadrotor time to converge <= 2x the point vehicles'
FORMATION_SCALE_M = 2.0  # the crown polygon (formation_points): non-planar from 4 agents, a triangle at 3
PERTURBED_SPREAD_M = 1.0  # the start: the formation, each coordinate moved by up to this much (seeded)
SEED = 1
DISTANCE_GAIN = 0.25  # bearing_distance, as scenarios/demo.toml: f_D = 0.25 x^2 on the one range edge [0, 1]
PORT_BASE = 24000  # MAVLink members: member k listens on PORT_BASE + PORT_STRIDE k ... (+ count - 1)
PORT_STRIDE = 10  # > the largest member (7 agents), so no two members' port ranges overlap
# the quick subset: small and large, both laws, both graphs, noise and none, one MAVLink member
QUICK = (
    (3, "bearing", "complete", 0.0, "zenoh"),
    (3, "bearing_distance", "complete", 0.5, "mavlink"),
    (5, "bearing_distance", "knn", 0.5, "zenoh"),
    (7, "bearing", "knn", 0.5, "zenoh"),
    (7, "bearing_distance", "complete", 0.0, "zenoh"),
)


def desired_formation(count: int):
    """(N,3) m: the family's formation, the crown polygon of FORMATION_SCALE_M (control.formation_shapes)."""
    from control.formation_shapes import formation_points
    return formation_points("polygon", count, 3, FORMATION_SCALE_M)


def rigid_knn(count: int) -> str:
    """The smallest `knn:K` whose graph on the family's formation is infinitesimally bearing-rigid in 3-D."""
    from control.graphs import edges_from_spec
    from control.rigidity import bearing_rigidity
    desired = desired_formation(count)
    for k in range(1, count):
        if bearing_rigidity(desired, edges_from_spec(f"knn:{k}", desired), 3).rigid:
            return f"knn:{k}"
    raise ValueError(f"no knn graph on {count} agents is bearing-rigid")  # complete always is, from 3 agents


@dataclass(frozen=True)
class Member:
    """One scenario of the family; `graph` is the edges spec ("complete" or "knn:K")."""

    count: int
    law: str
    graph: str
    noise_deg: float
    link: str
    port_base: int

    @property
    def name(self) -> str:
        return (f"family-n{self.count}-{self.law}-{self.graph.replace(':', '')}-noise{self.noise_deg:g}-"
                f"{self.link}")

    @property
    def threshold_deg(self) -> float:
        return max(1.0, 3.0 * self.noise_deg)

    def overrides(self, *, vehicle: str = "quadrotor", mode: str = "realtime",
                  duration_s: float = DURATION_S) -> dict:
        """--set style overrides of SCENARIO: this member on `vehicle` (point vehicles fly the direct link)."""
        link = self.link if vehicle == "quadrotor" else "zenoh"
        o = {"name": f"{self.name}-{vehicle}", "seed": SEED, "duration_s": duration_s, "dimension": 3, "mode": mode,
             "world.record": False,
             "agents.count": self.count, "agents.vehicle": vehicle, "agents.initial": "perturbed",
             "agents.initial_spread_m": PERTURBED_SPREAD_M, "agents.link": link, "agents.mavproxy": [],
             "formation.shape": "polygon", "formation.scale_m": FORMATION_SCALE_M, "formation.points": [],
             "graph.edges": self.graph, "control.law": self.law,
             "control.converge_bearing_deg": self.threshold_deg,
             "sensing.bearing_noise_deg": self.noise_deg,
             "sensing.range_edges": [[0, 1]] if self.law == "bearing_distance" else []}
        if self.law == "bearing_distance":
            o["control.distance_gain"] = DISTANCE_GAIN
        if link == "mavlink":
            o["agents.mavlink_port_base"] = self.port_base
        return o


def family_members(*, quick: bool = False, mode: str = "realtime") -> list[Member]:
    """The sweep: N x law x graph x noise x link. knn members whose knn graph is the complete one (3 agents) are left
    out, and in lockstep the MAVLink ones (autopilots keep wall time). Port bases follow the full sweep's order, so a
    member keeps its name and ports in --quick."""
    from control.graphs import edges_from_spec
    if mode not in MODES:
        raise UsageError(f"--mode must be realtime or lockstep: got {mode!r}")
    members = []
    for k, (n, law, graph, noise, link) in enumerate(itertools.product(SIZES, LAWS, GRAPHS, NOISES_DEG, LINKS)):
        spec = "complete" if graph == "complete" else rigid_knn(n)
        desired = desired_formation(n)
        if graph == "knn" and len(edges_from_spec(spec, desired)) == n * (n - 1) // 2:
            continue
        if mode == "lockstep" and link == "mavlink":
            continue
        if quick and (n, law, graph, noise, link) not in QUICK:
            continue
        members.append(Member(n, law, spec, noise, link, PORT_BASE + PORT_STRIDE * k))
    return members


def _run(member: Member, vehicle: str, mode: str, duration_s: float, out_dir: Path) -> dict:
    """One run's summary (a failed run's summary as recorded; a run that never started: status and reason)."""
    from deploy.run.plan import make_plan
    from deploy.scenario import load_scenario
    from deploy.run.supervisor import RunFailed, RunOptions, run_scenario
    from transport.session import SessionConfig

    o = member.overrides(vehicle=vehicle, mode=mode, duration_s=duration_s)
    plan = make_plan(load_scenario(SCENARIO, o), SessionConfig())
    try:
        return run_scenario(plan, RunOptions(scenario_path=SCENARIO, out_dir=out_dir / o["name"], overrides=o,
                                             progress=False))
    except RunFailed as exc:
        return exc.summary
    except RunError as exc:
        return {"status": "not started", "failure": {"reason": str(exc)}, "converged": False}


def member_row(member: Member, quad: dict, point: dict) -> dict:
    """The table's row: the quadrotor run against the point run, passed or the first reason why not."""
    ttc_q, ttc_p = quad.get("time_to_converge_s"), point.get("time_to_converge_s")
    ratio = ttc_q / ttc_p if ttc_q is not None and ttc_p else None
    final = (quad.get("final_bearing_error_deg") or {}).get("max")
    why = ("quadrotor run " + quad.get("status", "?") if quad.get("status") != "completed"
           else f"not below {member.threshold_deg:g} deg to the end" if not quad.get("converged")
           else "point run did not converge" if not point.get("converged")
           else f"ratio > {MAX_TIME_RATIO:g}" if ratio is None or ratio > MAX_TIME_RATIO else "")
    miss = quad.get("loop_deadline_miss_ratio")
    return {"N": member.count, "law": member.law, "graph": member.graph,
            "noise_deg": member.noise_deg, "link": member.link, "threshold_deg": member.threshold_deg,
            "converged": bool(quad.get("converged")), "ttc_quad_s": None if ttc_q is None else round(ttc_q, 3),
            "ttc_point_s": None if ttc_p is None else round(ttc_p, 3),
            "ratio": None if ratio is None else round(ratio, 2),
            "final_max_deg": None if final is None else round(final, 3),
            "rt_factor": quad.get("realtime_factor"), "missed_deadline_ratio": None if miss is None else round(miss, 4),
            "passed": not why, "why": why}


def knn_graphs_text() -> str:
    """Which knn graph each size flies (the smallest bearing-rigid one), and which sizes have none but complete."""
    from control.graphs import edges_from_spec
    parts = []
    for n in SIZES:
        spec = rigid_knn(n)
        complete = len(edges_from_spec(spec, desired_formation(n))) == n * (n - 1) // 2
        parts.append(f"N={n}: {spec}" + (" = complete (no knn member)" if complete else ""))
    return ", ".join(parts)


def bench_family(*, quick: bool = False, mode: str = "realtime", duration_s: float = DURATION_S,
                 out_dir: Path | None = None) -> dict:
    """Every member's quadrotor run and its point run (one per N x law x graph x noise: the links share it)."""
    members = family_members(quick=quick, mode=mode)
    out_dir = out_dir or Path(tempfile.mkdtemp(prefix="zenflock-bench-family-"))
    points: dict[tuple, dict] = {}
    rows, folders = [], []
    for k, m in enumerate(members, 1):
        wall0 = time.monotonic()
        key = (m.count, m.law, m.graph, m.noise_deg)
        if key not in points:
            points[key] = _run(m, "point", mode, duration_s, out_dir)
        row = member_row(m, _run(m, "quadrotor", mode, duration_s, out_dir), points[key])
        rows.append(row)
        folders.append({"member": m.name, "quadrotor": str(out_dir / f"{m.name}-quadrotor"),
                        "point": str(out_dir / f"{m.name}-point")})
        print(f"family {k}/{len(members)} {m.name}: {'passed' if row['passed'] else 'FAILED: ' + row['why']} "
              f"({time.monotonic() - wall0:.0f} s wall)", file=sys.stderr, flush=True)
    (out_dir / "results.json").write_text(json.dumps([{**f, **r} for f, r in zip(folders, rows)], indent=2) + "\n")
    return {"mode": mode, "duration_s": duration_s, "start": f"perturbed {PERTURBED_SPREAD_M:g} m, seed {SEED}",
            "formation": f"crown polygon {FORMATION_SCALE_M:g} m",
            "knn_graphs": knn_graphs_text(),
            "members_passing": f"{sum(r['passed'] for r in rows)} / {len(rows)}",
            "results": str(out_dir / "results.json"), "members": rows}


def run(options: BenchOptions) -> dict:
    return bench_family(quick=options.quick, mode=options.mode or "realtime",
                        duration_s=options.duration_s or DURATION_S)
