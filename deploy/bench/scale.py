"""`zenflock bench scale`: N point agents through the real runtime, realtime or lockstep; realtime factor, misses, CPU
per agent tick, RSS."""

from __future__ import annotations

import tempfile
from pathlib import Path

from deploy.bench.dispatch import BenchOptions

# the scale bench's agents run this much nicer than the world (which plays the hardware) and the router
SCALE_AGENT_NICE = 0


GRID_SPACING_M = 2.0    # the desired formation: a square grid this far apart ...
GRID_JITTER_M = 0.3     # ... each point moved up to this much (seeded), so every knn neighbour set is unique
GRAPH_NEIGHBOURS = 6    # knn:6 on the jittered grid: bearing-rigid (tests/deploy/bench/test_scale_formation.py)
PERTURBED_SPREAD_M = 0.5  # the perturbed start: the formation, each agent moved up to this much
STARTS = ("perturbed", "random")


def scale_formation(agents: int) -> list[list[float]]:
    """The bench's desired formation: a jittered square grid (one agent per ~4 m^2), seeded, bearing-rigid on knn:6.

    The polygon the bench flew before was a ring 0.3 N m in radius (150 m at 500 agents) to be reached from a random
    start 27 m across at 1 m/s: it could not form in the run (179 deg at its end). The grid spans about as much as
    its start, and the summary's live_graph says whether it is rigid.
    """
    import numpy as np
    side = int(np.ceil(agents ** 0.5))
    rng = np.random.default_rng([agents, 0x5CA1E])
    grid = np.array([(i % side, i // side) for i in range(agents)], dtype=float) * GRID_SPACING_M
    grid += rng.uniform(-GRID_JITTER_M, GRID_JITTER_M, grid.shape)
    return np.round(grid - grid.mean(axis=0), 4).tolist()


MODES = ("realtime", "lockstep")
RATE_HZ = 20.0  # the agents' control rate


def scale_scenario_text(agents: int, per_process: int, duration_s: float, start: str = "perturbed",
                        mode: str = "realtime") -> str:
    """The scale benchmark's scenario: point robots, geometric sensing, 20 Hz, a jittered grid on knn:6, from the
    formation perturbed by up to PERTURBED_SPREAD_M or from a random start over the formation's extent; realtime,
    or lockstep (how many sim seconds a wall second buys)."""
    if start not in STARTS:
        raise ValueError(f"start must be one of {', '.join(STARTS)}: got {start!r}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}: got {mode!r}")
    import json
    extent = max(4.0, GRID_SPACING_M * agents ** 0.5)
    initial = ('initial = "perturbed"\ninitial_spread_m = ' + f"{PERTURBED_SPREAD_M}" if start == "perturbed"
               else f'initial = "random"\ninitial_spread_m = {extent:.1f}')
    return f"""name = "bench-scale"
seed = 1
duration_s = {duration_s}
dimension = 2
mode = "{mode}"
[agents]
count = {agents}
vehicle = "point"
{initial}
per_process = {per_process}
[graph]
edges = "knn:{min(GRAPH_NEIGHBOURS, agents - 1)}"
[formation]
shape = "points"
points = {json.dumps(scale_formation(agents))}
[control]
law = "bearing"
gain = 2.0
rate_hz = {RATE_HZ}
[world]
physics_hz = 200.0
record = false
"""


def bench_scale(agents: int, per_process: int, duration_s: float, out_dir: Path | None = None,
                agent_nice: int | None = None, secure: bool = False, start: str = "perturbed", view: bool = False,
                mode: str = "realtime") -> dict:
    """Run N agents and report realtime factor (lockstep: sim seconds per wall second), deadline misses, the agents'
    CPU per agent tick and memory per agent.

    `agent_nice` (default SCALE_AGENT_NICE) lowers the agent processes' priority below the world's and the router's.
    `secure`: a secure run (keys in the run folder, mutual TLS, the router's access control).
    `view`: the run with its live view (`zenflock run --view`: a view process and a Rerun server fed the run).
    """
    from deploy.run.plan import make_plan
    from deploy.scenario import load_scenario
    from deploy.run.supervisor import RunOptions, run_scenario
    from transport.session import SessionConfig

    out_dir = out_dir or Path(tempfile.mkdtemp(prefix="zenflock-bench-scale-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "scenario.toml"
    text = scale_scenario_text(agents, per_process, duration_s, start, mode)
    tls = None
    if secure:
        from deploy.run.keys import write_keys
        from transport.security import OPERATOR_CN, TlsIdentity
        keys = (out_dir / "keys").resolve()
        write_keys(keys, agents, ["main"])
        text += f'[security]\nenabled = true\nkeys = "{keys}"\n'
        tls = TlsIdentity.in_folder(keys, OPERATOR_CN)
    path.write_text(text)
    plan = make_plan(load_scenario(path), SessionConfig(tls=tls))
    nice = SCALE_AGENT_NICE if agent_nice is None else agent_nice
    view_port = None
    if view:
        from deploy.run.processes import free_tcp_port
        from deploy.view.server import rerun_cli
        rerun_cli()  # without the [view] extra: one line
        view_port = free_tcp_port()
    from deploy.bench.machine_probe import cpu_ticks, load_average, python_probe_ms, steal_fraction
    load, probe_ms, ticks = load_average(), python_probe_ms(), cpu_ticks()
    summary = run_scenario(plan, RunOptions(scenario_path=path, out_dir=out_dir, progress=False, agent_nice=nice, tls=tls,
                                            ready_timeout_s=60.0 + 1.0 * agents,
                                            finish_budget_s=10.0 * duration_s + 120.0,
                                            view_port=view_port))  # report a slow world, not fail
    rss = summary["resources"]["rss_mb"]
    cores = summary["resources"]["cpu_core_fraction"]
    private = summary["resources"]["rss_mb_excluding_shared_memory"]
    return {
        "agents": agents,
        "agents_per_process": per_process,
        "agent_nice": nice,
        "secure": secure,
        "view": view,
        "processes": -(-agents // per_process) + 2,
        "duration_sim_s": summary["duration_sim_s"],
        "mode": mode,
        "realtime_factor": summary["realtime_factor"],  # lockstep: sim seconds per wall second
        "cpu_us_per_agent_tick": cpu_us_per_agent_tick(cores["all_agents"], agents, summary["realtime_factor"]),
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
        "world_scheduling": summary["resources"].get("scheduling", {}).get("world"),
        "cpu_core_fraction_per_agent": summary["resources"]["cpu_core_fraction"]["per_agent_mean"],
        "cpu_core_fraction_world": summary["resources"]["cpu_core_fraction"]["world"],
        "cpu_cores_all_agents": summary["resources"]["cpu_core_fraction"]["all_agents"],
        "cpu_core_fraction_router": summary["resources"]["cpu_core_fraction"]["router"],
        "cpu_core_fraction_supervisor": summary["resources"]["cpu_core_fraction"]["supervisor"],
        **({"cpu_core_fraction_view": summary["resources"]["cpu_core_fraction"].get("view")} if view else {}),
        "formation": f"jittered {GRID_SPACING_M:g} m grid, knn:{min(GRAPH_NEIGHBOURS, agents - 1)}",
        "graph_bearing_rigid": summary["live_graph"]["bearing_rigid"],
        "start": start,
        "converged": summary["converged"],
        "time_to_converge_s": summary["time_to_converge_s"],
        "final_max_bearing_error_deg": summary["final_bearing_error_deg"]["max"],
        "machine_probe_ms": probe_ms,  # deploy/bench/machine_probe.py: the machine's speed before the run,
        "load_average_before": load,  # what else wanted its cores then,
        "cpu_steal_fraction": steal_fraction(ticks, cpu_ticks()),  # ... and what other guests took during it
        "run_dir": str(out_dir),
    }


def cpu_us_per_agent_tick(agent_cores: float | None, agents: int, realtime_factor: float | None) -> float | None:
    """The agents' CPU per agent tick, in µs: all agent processes' CPU (cores, over the run) over the ticks they took
    per wall second (agents × RATE_HZ × sim seconds per wall second); every cost of an agent process counted."""
    if not agent_cores or not realtime_factor or agents <= 0:
        return None
    return round(agent_cores * 1e6 / (agents * RATE_HZ * realtime_factor), 1)


def spread(runs: list[dict]) -> dict:
    """Figures of K runs of one bench: each number's min / median / max (`<key>_min`, ...) beside the runs' own list;
    a figure that is not a number is kept when every run gives the same, else listed per run."""
    import statistics
    out: dict = {"repeat": len(runs)}
    for key in runs[0]:
        values = [r.get(key) for r in runs]
        numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
        if len(numbers) == len(values):
            out[f"{key}_min"], out[f"{key}_median"], out[f"{key}_max"] = (min(numbers), statistics.median(numbers),
                                                                         max(numbers))
        elif all(v == values[0] for v in values):
            out[key] = values[0]
        else:
            out[key] = values
    return out


def run(options: BenchOptions) -> dict:
    """`zenflock bench scale`: --agents in realtime, --per-process agents to a process, for --duration seconds,
    from a perturbed start (--start random: a random one; both: one run of each, figures prefixed random_)."""
    if options.start not in (*STARTS, "both"):
        from deploy.user_errors import UsageError
        raise UsageError(f"--start must be perturbed, random or both: got {options.start!r}")
    mode = options.mode or "realtime"
    if mode not in MODES:
        from deploy.user_errors import UsageError
        raise UsageError(f"--mode must be realtime or lockstep: got {mode!r}")

    def one(start: str) -> dict:
        runs = [bench_scale(options.agents or 100, options.per_process, options.duration_s or 20.0,
                            agent_nice=options.agent_nice, secure=options.secure, start=start, view=options.view,
                            mode=mode) for _ in range(options.repeat)]
        return runs[0] if len(runs) == 1 else spread(runs)
    if options.start == "both":
        figures = one("perturbed")
        figures.update({f"random_{k}": v for k, v in one("random").items()})
        return figures
    return one(options.start)
