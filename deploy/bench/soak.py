"""`zenflock bench soak`: the scale bench run for a long time (issue 5); RSS growth per process."""

from __future__ import annotations

import json
from pathlib import Path

from deploy.bench.dispatch import BenchOptions
from deploy.bench.scale import bench_scale


def bench_soak(agents: int = 20, duration_s: float = 1800.0, out_dir: Path | None = None,
               agent_nice: int | None = None) -> dict:
    """Issue 5's soak: N agents in realtime for a long time; RSS growth per process after the first 10 s."""
    figures = bench_scale(agents, 1, duration_s, out_dir, agent_nice)
    resources = json.loads((Path(figures["run_dir"]) / "resources.json").read_text())
    growth = resources["rss_growth_percent"]
    agent_growth = [v for k, v in growth.items() if k.startswith("agents-")]
    figures.update({
        "rss_growth_percent_agent_max": max(agent_growth) if agent_growth else None,
        "rss_growth_percent_agent_mean": sum(agent_growth) / len(agent_growth) if agent_growth else None,
        "rss_growth_percent_world": growth.get("world"),
    })
    return figures


def run(options: BenchOptions) -> dict:
    """`zenflock bench soak`: --agents (20), one to a process, in realtime for --duration seconds (1800)."""
    return bench_soak(options.agents or 20, options.duration_s or 1800.0, agent_nice=options.agent_nice)
