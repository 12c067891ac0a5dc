"""`zenflock run` and `zenflock demo` behind the CLI: every check of the input, then the run folder, then the run."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Optional

from deploy.cli_inputs import process_identity, router_session
from deploy.scenario import load_scenario
from deploy.user_errors import UsageError

ROUTER_CONNECT_S = 3.0  # `--router`: how long a run tries to reach it before refusing to start
RUN_OUTPUTS = ("summary.json", "resources.json", "log.mcap", "logs", "plots", "keys", "run.rrd", "result.json",
               "scene.json")  # what a run writes into --out


def prepare_out(out: Path, force: bool) -> None:
    """A run folder that can be written and holds no previous run (with --force, the previous run's files go)."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    previous = [name for name in RUN_OUTPUTS if (out / name).exists()]
    if previous and not force:
        raise UsageError(f"--out {out}: holds a previous run ({', '.join(previous)}); give --force to replace it")
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name in previous:
            path = out / name
            shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()
        probe = out / ".zenflock-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there: {exc.strerror or exc}") from None


def launch_run(scenario_path: Path, out: Optional[Path], overrides: dict, router: Optional[str], quiet: bool,
               force: bool = False, hosts_path: Optional[Path] = None, netns: bool = False,
               sitl: Optional[Path] = None, view_port: Optional[int] = None, px4: Optional[Path] = None) -> dict:
    """A whole run of `scenario_path`: refused with one line before anything starts, else its summary (printed)."""
    if hosts_path is not None and router is not None:
        raise UsageError("--hosts starts a router per host: give --hosts or --router, not both")
    from deploy.hosts.layout import hosts_for_run
    from deploy.hosts.sitl_swarm import sitl_swarm_for_run
    from deploy.run.capacity import check_memory
    from deploy.run.plan import check_plugins, make_plan, run_swarm
    from deploy.run.supervisor import RunOptions, run_scenario
    scenario = load_scenario(scenario_path, overrides)
    check_memory(scenario)  # before planning: a swarm this machine cannot hold is refused in seconds
    # the children load the scenario themselves: the run's swarm id reaches them as an override
    overrides = {**overrides, "swarm": run_swarm(scenario)}
    sitl_swarm = None
    if sitl is not None or px4 is not None:  # one SITL per agent: their URLs reach every process as an override
        sitl_swarm = sitl_swarm_for_run(sitl, scenario, px4)
        overrides["agents.mavlink_urls"] = sitl_swarm.urls
    elif scenario.world.vehicles == "external" and not scenario.agents.mavlink_urls:
        raise UsageError("agents.mavlink_urls: world.vehicles = external needs one MAVLink URL per agent "
                         "(or --sitl ARDUCOPTER / --px4 PX4_BUILD, which start a SITL per agent)")
    out = out or Path("runs") / scenario.name
    new_signing_key = scenario.agents.mavlink_signing and not scenario.agents.mavlink_signing_key
    if new_signing_key:  # the swarm's key: the keys folder's (`zenflock keys`), else a new one in the run folder
        from deploy.run.keys import SIGNING_KEY_FILE
        folder = Path(scenario.security.keys) if scenario.security.keys else out / "keys"
        overrides = {**overrides, "agents.mavlink_signing_key": str((folder / SIGNING_KEY_FILE).resolve())}
        new_signing_key = not (folder / SIGNING_KEY_FILE).is_file()
    made_keys = scenario.security.enabled and not scenario.security.keys
    if made_keys:  # a secure run without a keys folder: new keys in the run folder, made below
        overrides = {**overrides, "security.keys": str((out / "keys").resolve())}
    scenario = load_scenario(scenario_path, overrides)
    from transport.security import OPERATOR_CN
    tls = process_identity(scenario, OPERATOR_CN, must_exist=not made_keys)
    session = router_session(router, tls)
    if router is not None:
        from transport.session import router_answers
        if not router_answers(router, ROUTER_CONNECT_S, tls):
            raise UsageError(f"--router {router}: no Zenoh router answered within {ROUTER_CONNECT_S:.0f} s")
    if view_port is not None:
        from deploy.view.server import rerun_cli
        rerun_cli()  # without the [view] extra: one line, before anything starts
    plan = make_plan(scenario, session)
    check_plugins(plan)  # a law that cannot be found or made: one line, exit 2, before any process starts
    hosts = hosts_for_run(hosts_path, netns, router, scenario)
    if netns:
        from deploy.hosts.netns import netns_available
        why = netns_available()
        if why:
            raise UsageError(f"--netns: {why}")
    prepare_out(out, force)  # the last check: nothing is written for a run refused on its input
    if made_keys:
        from deploy.run.keys import write_keys
        write_keys(out / "keys", scenario.agents.count, [h.name for h in hosts] if hosts else ["main"])
    elif new_signing_key:
        from deploy.run.keys import write_signing_key
        write_signing_key(Path(scenario.agents.mavlink_signing_key).parent)
    if scenario.agents.mavlink_signing:
        from agent.links.mavlink_signing import read_signing_key
        try:
            read_signing_key(Path(scenario.agents.mavlink_signing_key))
        except ValueError as exc:
            raise UsageError(f"agents.mavlink_signing_key: {exc}") from None
    options = RunOptions(scenario_path=scenario_path, out_dir=out, router=router, overrides=overrides,
                         progress=not quiet, tls=tls, hosts=hosts, sitl=sitl_swarm, view_port=view_port)
    if netns:
        import secrets
        from dataclasses import replace as with_changes
        from deploy.hosts.netns import NamespaceNetwork
        network = NamespaceNetwork(secrets.token_hex(3), hosts)
        with network as laid_out:
            summary = run_scenario(plan, with_changes(options, hosts=laid_out, network=network))
    else:
        summary = run_scenario(plan, options)
    print_summary(summary, out)
    return summary


def print_summary(summary: dict, out: Path) -> None:
    """The summary's headline figures as a table on the terminal."""
    from rich.console import Console
    from rich.table import Table
    table = Table(title=f"{summary['scenario']} -> {out}")
    table.add_column("metric")
    table.add_column("value")
    for key in ("agents", "alive_at_end", "converged", "time_to_converge_s", "final_bearing_error_deg",
                "final_distance_error_m", "min_pairwise_distance_m", "realtime_factor", "loop_deadline_miss_ratio",
                "messages", "external_vehicles"):
        if key not in summary:
            continue
        table.add_row(key, json.dumps(summary[key]))
    Console().print(table)


def is_carry_scenario(path: Path) -> bool:
    """Whether `path` is a carrying scenario (its [reference] table names a kind): they run as `zenflock carry`."""
    import tomllib
    try:
        reference = tomllib.loads(path.read_text()).get("reference")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False  # load_scenario names the problem
    return isinstance(reference, dict) and "kind" in reference
