"""`zenflock bench faults`: time to converge and final error of the 7-agent bearing formation against loss and latency."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from deploy.bench.dispatch import BenchOptions

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "faults" / "loss30.toml"
LOSSES = (0.0, 0.2, 0.4, 0.6)
LATENCIES_MS = (0.0, 100.0, 200.0, 300.0)


def _points(quick: bool = False) -> list[tuple[str, float, dict]]:
    points = [("iid", p, {"network.loss": p}) for p in LOSSES]
    points += [("bursty", p, {"network.burst_loss": p, "network.burst_length": 10.0}) for p in LOSSES if p > 0]
    points += [("latency", ms, {"network.latency_ms": ms, "network.jitter_ms": 0.3 * ms}) for ms in LATENCIES_MS if ms > 0]
    if quick:  # the clean point and the hardest one (README: bursty 60 % takes longest to converge)
        points = [points[0], next(p for p in points if p[:2] == ("bursty", LOSSES[-1]))]
    return points


def bench_faults(seeds: int = 5, out_dir: Path | None = None, duration_s: float = 30.0, agents: int | None = None,
                 quick: bool = False) -> dict:
    """Each point is `seeds` lockstep runs through the real runtime; writes table.md, results.json, faults.png.

    `agents` overrides the scenario's 7; `quick`: the clean point and 60 % bursty loss only."""
    from deploy.run.plan import make_plan
    from deploy.scenario import load_scenario
    from deploy.run.supervisor import RunOptions, run_scenario
    from transport.session import SessionConfig

    out_dir = out_dir or Path(tempfile.mkdtemp(prefix="zenflock-bench-faults-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for kind, level, overrides in _points(quick):
        ttc, final = [], []
        for seed in range(seeds):
            o = {**overrides, "seed": seed, "duration_s": duration_s, "world.record": False,
                 "network.loss": overrides.get("network.loss", 0.0), "name": f"faults-{kind}-{level:g}-{seed}"}
            if agents is not None:
                o["agents.count"] = agents
            plan = make_plan(load_scenario(SCENARIO, o), SessionConfig())
            s = run_scenario(plan, RunOptions(scenario_path=SCENARIO, out_dir=out_dir / "runs" / o["name"],
                                              overrides=o, progress=False))
            ttc.append(s["time_to_converge_s"] if s["time_to_converge_s"] is not None else np.nan)
            final.append(s["final_bearing_error_deg"]["max"])
        rows.append({"kind": kind, "level": level, "converged_runs": int(np.sum(np.isfinite(ttc))), "runs": seeds,
                     "time_to_converge_s_median": float(np.nanmedian(ttc)) if np.any(np.isfinite(ttc)) else None,
                     "final_max_bearing_error_deg_median": float(np.median(final)),
                     "final_max_bearing_error_deg_worst": float(np.max(final))})
    (out_dir / "results.json").write_text(json.dumps(rows, indent=2) + "\n")
    lines = ["| impairment | level | converged | time to converge (median, s) | final max bearing error (median / worst, deg) |",
             "|---|---|---|---|---|"]
    for r in rows:
        level = f"{r['level']:.0%} loss" if r["kind"] != "latency" else f"{r['level']:.0f} ms ± {0.3 * r['level']:.0f}"
        t = "—" if r["time_to_converge_s_median"] is None else f"{r['time_to_converge_s_median']:.2f}"
        lines.append(f"| {r['kind']} | {level} | {r['converged_runs']}/{r['runs']} | {t} | "
                     f"{r['final_max_bearing_error_deg_median']:.2e} / {r['final_max_bearing_error_deg_worst']:.2e} |")
    (out_dir / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    _plot(rows, out_dir / "faults.png")
    figures = {"runs": len(rows) * seeds, "out_dir": str(out_dir)}
    for r in rows:
        key = f"{r['kind']}_{r['level']:g}"
        figures[f"time_to_converge_s_{key}"] = r["time_to_converge_s_median"]
        figures[f"final_max_bearing_error_deg_{key}"] = r["final_max_bearing_error_deg_median"]
    return figures


def _plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    base = next(r for r in rows if r["kind"] == "iid" and r["level"] == 0.0)
    for kind, ax_x in (("iid", "loss"), ("bursty", "loss"), ("latency", "latency")):
        pts = ([base] if kind != "latency" else [base]) + [r for r in rows if r["kind"] == kind and r is not base]
        x = [p["level"] * (100 if kind != "latency" else 1) for p in pts]
        label = f"{kind} ({'% loss' if ax_x == 'loss' else 'ms'})"
        axes[0].plot(x, [p["time_to_converge_s_median"] or np.nan for p in pts], "o-", label=label)
        axes[1].semilogy(x, [max(p["final_max_bearing_error_deg_median"], 1e-14) for p in pts], "o-", label=label)
    axes[0].set_ylabel("time to converge [s] (median of seeds)")
    axes[1].set_ylabel("final max bearing error [deg]")
    for ax in axes:
        ax.set_xlabel("impairment level (% loss, or ms latency)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(options: BenchOptions) -> dict:
    """`zenflock bench faults`: 5 seeds per point (--quick: 1 seed, 2 points), --duration s each (30), written to
    runs/bench-faults."""
    return bench_faults(seeds=1 if options.quick else 5, out_dir=Path("runs") / "bench-faults",
                        duration_s=options.duration_s or 30.0, agents=options.agents, quick=options.quick)
