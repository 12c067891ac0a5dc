"""`zenflock bench scale`: N point agents in realtime through the real runtime; realtime factor, misses, RSS, CPU."""

from __future__ import annotations

import tempfile
from pathlib import Path

from deploy.bench.dispatch import BenchOptions

# the scale bench's agents run this much nicer than the world (which plays the hardware) and the router
SCALE_AGENT_NICE = 0


def scale_scenario_text(agents: int, per_process: int, duration_s: float) -> str:
    """The scale benchmark's scenario: point robots, realtime, geometric sensing, 20 Hz, knn:4."""
    return f"""name = "bench-scale"
seed = 1
duration_s = {duration_s}
dimension = 2
mode = "realtime"
[agents]
count = {agents}
vehicle = "point"
initial = "random"
initial_spread_m = {max(4.0, 1.2 * agents ** 0.5):.1f}
per_process = {per_process}
[graph]
edges = "knn:{min(4, agents - 1)}"
[formation]
shape = "polygon"
scale_m = {max(2.0, 0.3 * agents):.1f}
[control]
law = "bearing"
rate_hz = 20.0
[world]
physics_hz = 200.0
record = false
"""


def bench_scale(agents: int, per_process: int, duration_s: float, out_dir: Path | None = None,
                agent_nice: int | None = None, secure: bool = False) -> dict:
    """Run N agents in realtime and report realtime factor, deadline misses and memory per agent.

    `agent_nice` (default SCALE_AGENT_NICE) lowers the agent processes' priority below the world's and the router's.
    `secure`: a secure run (keys in the run folder, mutual TLS, the router's access control).
    """
    from deploy.plan import make_plan
    from deploy.scenario import load_scenario
    from deploy.supervisor import RunOptions, run_scenario
    from transport.session import SessionConfig

    out_dir = out_dir or Path(tempfile.mkdtemp(prefix="zenflock-bench-scale-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "scenario.toml"
    text = scale_scenario_text(agents, per_process, duration_s)
    tls = None
    if secure:
        from deploy.security_keys import write_keys
        from transport.security import OPERATOR_CN, TlsIdentity
        keys = (out_dir / "keys").resolve()
        write_keys(keys, agents, ["main"])
        text += f'[security]\nenabled = true\nkeys = "{keys}"\n'
        tls = TlsIdentity.in_folder(keys, OPERATOR_CN)
    path.write_text(text)
    plan = make_plan(load_scenario(path), SessionConfig(tls=tls))
    nice = SCALE_AGENT_NICE if agent_nice is None else agent_nice
    summary = run_scenario(plan, RunOptions(scenario_path=path, out_dir=out_dir, progress=False, agent_nice=nice, tls=tls,
                                            ready_timeout_s=60.0 + 1.0 * agents,
                                            finish_budget_s=10.0 * duration_s + 120.0))  # report a slow world, not fail
    rss = summary["resources"]["rss_mb"]
    private = summary["resources"]["rss_mb_excluding_shared_memory"]
    return {
        "agents": agents,
        "agents_per_process": per_process,
        "agent_nice": nice,
        "secure": secure,
        "processes": -(-agents // per_process) + 2,
        "duration_sim_s": summary["duration_sim_s"],
        "realtime_factor": summary["realtime_factor"],
        "loop_deadline_miss_ratio": summary["loop_deadline_miss_ratio"],
        "late_commands": summary["messages"]["late_commands"],
        "messages_sent": summary["messages"]["sent"],
        "rss_mb_per_agent": rss["per_agent_mean"],
        "rss_mb_per_agent_max": rss["per_agent_max"],
        "rss_mb_world": rss["world"],
        # Zenoh moves large messages (batches) through shared-memory pools that every process maps: their pages
        # count in each process's RSS, so these figures (RSS less mapped shared memory) are what a swarm adds
        "rss_mb_per_agent_excluding_shm": private["per_agent_mean"],
        "rss_mb_world_excluding_shm": private["world"],
        "cpu_core_fraction_per_agent": summary["resources"]["cpu_core_fraction"]["per_agent_mean"],
        "cpu_core_fraction_world": summary["resources"]["cpu_core_fraction"]["world"],
        "cpu_cores_all_agents": summary["resources"]["cpu_core_fraction"]["all_agents"],
        "cpu_core_fraction_router": summary["resources"]["cpu_core_fraction"]["router"],
        "cpu_core_fraction_supervisor": summary["resources"]["cpu_core_fraction"]["supervisor"],
        "final_max_bearing_error_deg": summary["final_bearing_error_deg"]["max"],
        "run_dir": str(out_dir),
    }


def run(options: BenchOptions) -> dict:
    """`zenflock bench scale`: --agents in realtime, --per-process agents to a process, for --duration seconds."""
    return bench_scale(options.agents or 100, options.per_process, options.duration_s or 20.0,
                       agent_nice=options.agent_nice, secure=options.secure)
