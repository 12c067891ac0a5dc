"""`zenflock bench flocking`: the poster's safe flocking live, 10 robots from many random starts on the complete, knn:3
and knn:4 graphs: the least distance between two vehicles over every physics step against D_c (per graph), whether
the formation formed, and the QP solve times."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from deploy.bench.dispatch import BenchOptions

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "flocking10.toml"
SAFETY_TOLERANCE_M = 0.02  # the bound: no pair closer than D_c - 0.02 m


GRAPHS = ("complete", "knn:3", "knn:4")  # knn: robots that are not graph neighbours meet; proximity keeps them apart


def bench_flocking(starts: int = 20, out_dir: Path | None = None, duration_s: float | None = None,
                   agents: int | None = None, graphs: tuple[str, ...] = GRAPHS) -> dict:
    """`starts` lockstep runs of scenarios/flocking10.toml (seeds 0..starts-1: each a different random start) on each
    formation graph of `graphs`: the closest pair over every physics step, per graph and over all of them."""
    from deploy.run.plan import make_plan
    from deploy.scenario import load_scenario
    from deploy.run.supervisor import RunOptions, run_scenario
    from transport.session import SessionConfig

    out_dir = out_dir or Path(tempfile.mkdtemp(prefix="zenflock-bench-flocking-"))
    rows = []
    for graph in graphs:
        for seed in range(starts):
            o = {"seed": seed, "world.record": False, "graph.edges": graph,
                 "name": f"flocking-{graph.replace(':', '')}-{seed}"}
            if duration_s is not None:
                o["duration_s"] = duration_s
            if agents is not None:
                o["agents.count"] = agents
            plan = make_plan(load_scenario(SCENARIO, o), SessionConfig())
            s = run_scenario(plan, RunOptions(scenario_path=SCENARIO, out_dir=out_dir / o["name"], overrides=o,
                                              progress=False))
            qp = s.get("qp_ms", {})
            rows.append({"graph": graph, "seed": seed, "status": s["status"],
                         "closest_m": s.get("min_pairwise_distance_physics_m"), "converged": s["converged"],
                         "time_to_converge_s": s["time_to_converge_s"],
                         "qp_ms_p50": qp.get("p50", []), "qp_ms_p99": qp.get("p99", [])})
    (out_dir / "results.json").write_text(json.dumps(rows, indent=2) + "\n")
    safety_m = plan.scenario.control.safety_distance_m
    per_graph = [_figures([r for r in rows if r["graph"] == graph], safety_m) for graph in graphs]
    return {
        "starts": starts, "agents": plan.scenario.agents.count, "safety_distance_m": safety_m,
        "proximity_radius_m": plan.scenario.sensing.proximity_radius_m,
        **_figures(rows, safety_m),
        "graphs": [{"graph": graph, **figures} for graph, figures in zip(graphs, per_graph)],
        "results": str(out_dir / "results.json"),
    }


def _figures(rows: list[dict], safety_m: float) -> dict:
    """The closest pair (least and median over the starts), how many starts broke D_c - 2 cm, convergence, QP times."""
    closest = [r["closest_m"] for r in rows if r["closest_m"] is not None]
    p50 = [x for r in rows for x in r["qp_ms_p50"]]
    p99 = [x for r in rows for x in r["qp_ms_p99"]]
    ttc = [r["time_to_converge_s"] for r in rows if r["time_to_converge_s"] is not None]
    return {
        "completed_runs": sum(r["status"] == "completed" for r in rows),
        "closest_pair_m_min": min(closest) if closest else None,
        "closest_pair_m_median": float(np.median(closest)) if closest else None,
        "starts_closer_than_bound": sum(c < safety_m - SAFETY_TOLERANCE_M for c in closest),
        "converged_runs": len(ttc),
        "time_to_converge_s_median": float(np.median(ttc)) if ttc else None,
        "qp_ms_p50_median": float(np.median(p50)) if p50 else None,
        "qp_ms_p99_max": float(np.max(p99)) if p99 else None,
    }


def run(options: BenchOptions) -> dict:
    return bench_flocking(starts=2 if options.quick else 20, duration_s=options.duration_s, agents=options.agents)
