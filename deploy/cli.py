"""The `zenflock` command: each verb a thin function over library calls; errors for people are one line, exit 2."""

from __future__ import annotations

import asyncio
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Optional

import typer

from deploy.scenario import ScenarioError, load_scenario
from deploy.user_errors import RunError, RunInterrupted, UsageError, one_line

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="zenflock: robot teams as asyncio processes over Zenoh, a MuJoCo world, MAVLink autopilots.")

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"


def _overrides(agents: Optional[int], seed: Optional[int], sets: list[str] | None) -> dict:
    out: dict = {}
    for item in sets or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UsageError(f"--set expects KEY=JSON: got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    if agents is not None:
        out["agents.count"] = agents
    if seed is not None:
        out["seed"] = seed
    return out


def _session(router: Optional[str], tls=None):
    from transport.session import DEFAULT_ROUTER_ENDPOINT, SessionConfig
    try:
        return SessionConfig(connect=(router or DEFAULT_ROUTER_ENDPOINT,), tls=tls)
    except ValueError as exc:
        raise UsageError(f"--router: {exc}") from None


def _identity(scenario, common_name: str, must_exist: bool = True):
    """[security] enabled: this process's certificate in security.keys (None on a plain run)."""
    if not scenario.security.enabled:
        return None
    from transport.security import TlsIdentity
    if not scenario.security.keys:
        raise UsageError("security.enabled needs security.keys (a `zenflock keys` folder; `zenflock run` makes one)")
    folder = Path(scenario.security.keys)
    if scenario.folder is not None and not folder.is_absolute():
        folder = scenario.folder / folder
    try:
        return TlsIdentity.in_folder(folder, common_name, must_exist=must_exist)
    except FileNotFoundError as exc:
        raise UsageError(str(exc)) from None


def _plan(scenario_path: Path, overrides: dict, router: Optional[str], common_name: str):
    from deploy.plan import make_plan
    scenario = load_scenario(scenario_path, overrides)
    return make_plan(scenario, _session(router, _identity(scenario, common_name)))


ROUTER_CONNECT_S = 3.0  # `--router`: how long a run tries to reach it before refusing to start
RUN_OUTPUTS = ("summary.json", "resources.json", "log.mcap", "logs", "plots", "keys", "run.rrd", "result.json",
               "scene.json")  # what a run writes into --out


def _prepare_out(out: Path, force: bool) -> None:
    """A run folder that can be written and holds no previous run (with --force, the previous run's files go)."""
    import shutil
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


def _run(scenario_path: Path, out: Optional[Path], overrides: dict, router: Optional[str], quiet: bool,
         force: bool = False, hosts_path: Optional[Path] = None, netns: bool = False,
         sitl: Optional[Path] = None, view_port: Optional[int] = None) -> dict:
    if hosts_path is not None and router is not None:
        raise UsageError("--hosts starts a router per host: give --hosts or --router, not both")
    from deploy.capacity import check_memory
    from deploy.plan import check_plugins, make_plan, run_swarm
    from deploy.supervisor import RunOptions, run_scenario
    scenario = load_scenario(scenario_path, overrides)
    check_memory(scenario)  # before planning: a swarm this machine cannot hold is refused in seconds
    # the children load the scenario themselves: the run's swarm id reaches them as an override
    overrides = {**overrides, "swarm": run_swarm(scenario)}
    sitl_swarm = None
    if sitl is not None:  # one ArduCopter SITL per agent: their URLs reach every process as an override
        sitl_swarm = _sitl_swarm(sitl, scenario)
        overrides["agents.mavlink_urls"] = sitl_swarm.urls
    elif scenario.world.vehicles == "external" and not scenario.agents.mavlink_urls:
        raise UsageError("agents.mavlink_urls: world.vehicles = external needs one MAVLink URL per agent "
                         "(or --sitl ARDUCOPTER, which starts an ArduCopter SITL per agent)")
    out = out or Path("runs") / scenario.name
    made_keys = scenario.security.enabled and not scenario.security.keys
    if made_keys:  # a secure run without a keys folder: new keys in the run folder, made below
        overrides = {**overrides, "security.keys": str((out / "keys").resolve())}
    scenario = load_scenario(scenario_path, overrides)
    from transport.security import OPERATOR_CN
    tls = _identity(scenario, OPERATOR_CN, must_exist=not made_keys)
    session = _session(router, tls)
    if router is not None:
        from transport.session import router_answers
        if not router_answers(router, ROUTER_CONNECT_S, tls):
            raise UsageError(f"--router {router}: no Zenoh router answered within {ROUTER_CONNECT_S:.0f} s")
    if view_port is not None:
        from deploy.view_server import rerun_cli
        rerun_cli()  # without the [view] extra: one line, before anything starts
    plan = make_plan(scenario, session)
    check_plugins(plan)  # a law that cannot be found or made: one line, exit 2, before any process starts
    hosts = _hosts(hosts_path, netns, router, scenario)
    _prepare_out(out, force)  # the last check: nothing is written for a run refused on its input
    if made_keys:
        from deploy.security_keys import write_keys
        write_keys(out / "keys", scenario.agents.count, [h.name for h in hosts] if hosts else ["main"])
    options = RunOptions(scenario_path=scenario_path, out_dir=out, router=router, overrides=overrides,
                         progress=not quiet, tls=tls, hosts=hosts, sitl=sitl_swarm, view_port=view_port)
    if netns:
        from dataclasses import replace as with_changes
        from deploy.netns_network import NamespaceNetwork
        import secrets
        network = NamespaceNetwork(secrets.token_hex(3), hosts)
        with network as laid_out:
            summary = run_scenario(plan, with_changes(options, hosts=laid_out, network=network))
    else:
        summary = run_scenario(plan, options)
    _print_summary(summary, out)
    return summary


def _sitl_swarm(binary: Path, scenario):
    """--sitl ARDUCOPTER: instance numbers for one SITL per agent; refuses a scenario whose vehicles are simulated."""
    import os
    if scenario.world.vehicles != "external":
        raise UsageError("--sitl flies ArduCopter SITL copters: the scenario needs world.vehicles = \"external\" "
                         "(and agents.link = \"mavlink\")")
    if not (binary.is_file() and os.access(binary, os.X_OK)):
        raise UsageError(f"--sitl: {binary} is not an executable ArduCopter SITL binary")
    from deploy.sitl import copter_defaults
    from deploy.sitl_swarm import SitlSwarm
    try:
        copter_defaults(binary)
    except ValueError as exc:
        raise UsageError(f"--sitl: {exc}") from None
    return SitlSwarm.pick(binary, scenario.agents.count)


def _hosts(hosts_path: Optional[Path], netns: bool, router: Optional[str], scenario):
    """--hosts HOSTS.toml: the run's hosts (None without); refuses what cannot be laid out."""
    cuts = [(k, f) for k, f in enumerate(scenario.faults) if f.kind == "link_down"]
    if cuts and not netns:
        raise UsageError(f"faults[{cuts[0][0]}]: link_down takes a host's interface down: run with --hosts and --netns")
    if hosts_path is None:
        if netns:
            raise UsageError("--netns needs --hosts HOSTS.toml")
        return None
    from deploy.host_layout import load_hosts
    from deploy.plan import agent_spans
    hosts = load_hosts(hosts_path, scenario.agents.count)
    for first, last in agent_spans(scenario.agents.count, scenario.agents.per_process):
        on = {h.name for h in hosts for i in range(first, last + 1) if i in h.agents}
        if len(on) > 1:
            raise UsageError(f"--hosts: agents {first}-{last} share a process (agents.per_process) but sit on "
                             f"hosts {sorted(on)}")
    names = [h.name for h in hosts]
    for k, f in cuts:
        if f.host not in names:
            raise UsageError(f"faults[{k}].host: {f.host!r} is not a host of {hosts_path} ({', '.join(names)})")
        if f.host == names[0]:
            raise UsageError(f"faults[{k}].host: {f.host!r} runs the world and the supervisor's router; cut another")
    if netns:
        from deploy.netns_network import netns_available
        why = netns_available()
        if why:
            raise UsageError(f"--netns: {why}")
    return hosts


def _print_summary(summary: dict, out: Path) -> None:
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


def _profiled(body, name: str) -> None:
    """Run a child process body (ends with its supervisor); with ZENFLOCK_PROFILE=DIR, under cProfile into DIR/<name>.prof."""
    import os
    from deploy.processes import exit_with_parent
    exit_with_parent()
    folder = os.environ.get("ZENFLOCK_PROFILE")
    if not folder:
        body()
        return
    import cProfile
    Path(folder).mkdir(parents=True, exist_ok=True)
    import time
    profile = cProfile.Profile(time.thread_time)  # CPU of the main thread, not wall time
    try:
        profile.runcall(body)
    finally:
        profile.dump_stats(str(Path(folder) / f"{name}.prof"))


@app.command()
def run(scenario: Path = typer.Argument(..., help="scenario TOML"),
        out: Optional[Path] = typer.Option(None, "--out", help="run folder (default runs/<name>)"),
        agents: Optional[int] = typer.Option(None, "--agents", help="override agents.count"),
        seed: Optional[int] = typer.Option(None, "--seed", help="override seed"),
        router: Optional[str] = typer.Option(None, "--router", help="attach to this router instead of starting one"),
        set_: Optional[list[str]] = typer.Option(None, "--set", help="override KEY=JSON, e.g. network.loss=0.3"),
        quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
        force: bool = typer.Option(False, "--force", help="replace a previous run in --out (its files are removed)"),
        secure: bool = typer.Option(False, "--secure", help="mutual TLS and access control ([security] enabled)"),
        hosts: Optional[Path] = typer.Option(None, "--hosts", help="HOSTS.toml: a router per host, processes "
                                                                   "placed on hosts as the multi-host recipe says"),
        netns: bool = typer.Option(False, "--netns", help="--hosts: each host its own network namespace (root)"),
        sitl: Optional[Path] = typer.Option(None, "--sitl", help="ARDUCOPTER binary: one SITL copter per agent "
                                                                 "(world.vehicles = external), landed and reaped after"),
        view: bool = typer.Option(False, "--view", help="a live 3-D view (Rerun, [view] extra) served on 127.0.0.1; "
                                                        "prints its URL, writes run.rrd"),
        view_port: Optional[int] = typer.Option(None, "--view-port", min=1, max=65535,
                                                help="--view: the web viewer's port (default a free one)")
        ) -> None:
    """Run a scenario: router, world and agents; writes summary.json, log.mcap and plots/."""
    if _is_carry_scenario(scenario):  # a carrying scenario (carry-*.toml): `zenflock carry FILE --processes`
        given = [flag for flag, value in (("--agents", agents), ("--seed", seed), ("--set", set_), ("--secure", secure),
                                          ("--hosts", hosts), ("--netns", netns), ("--sitl", sitl),
                                          ("--router", router)) if value]  # its router: zenflock carry --router
        if given:
            raise UsageError(f"{scenario}: a carrying scenario takes none of {', '.join(given)} (zenflock carry)")
        from deploy.carry_scenario import load_carry_scenario
        target = out or Path("runs") / load_carry_scenario(scenario).name  # a bad file: one line, nothing written
        _prepare_out(target, force)
        _carry(str(scenario), target, None, True, None, CARRY_SWARM, view, view_port)
        return
    overrides = _overrides(agents, seed, set_)
    if secure:
        overrides["security.enabled"] = True
    if view_port is not None and not view:
        raise UsageError("--view-port needs --view")
    if view:
        from deploy.processes import free_tcp_port
        view_port = view_port or free_tcp_port()
    _run(scenario, out, overrides, router, quiet, force, hosts, netns, sitl, view_port)


def _is_carry_scenario(path: Path) -> bool:
    """Whether `path` is a carrying scenario (its [reference] table names a kind): they run as `zenflock carry`."""
    import tomllib
    try:
        reference = tomllib.loads(path.read_text()).get("reference")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False  # load_scenario names the problem
    return isinstance(reference, dict) and "kind" in reference


@app.command("view")
def view_run(run_dir: Path = typer.Argument(..., help="a run folder (with log.mcap)"),
             port: Optional[int] = typer.Option(None, "--port", min=1, max=65535,
                                                help="the web viewer's port (default a free one)"),
             for_s: Optional[float] = typer.Option(None, "--for", min=0.0, help="serve this many seconds, then end "
                                                                               "(default: until Ctrl-C)")) -> None:
    """Replay a finished run's log.mcap into a 3-D view served on 127.0.0.1 (prints its URL; writes run.rrd)."""
    from deploy.processes import free_tcp_port
    from deploy.view_server import rerun_cli
    from deploy.view_feed import replay_run
    rerun_cli()
    web_port = port or free_tcp_port()
    replay_run(run_dir, web_port, free_tcp_port(other_than=(web_port,)), for_s)


@app.command("live-view", hidden=True)
def live_view(scenario: Path = typer.Option(..., "--scenario"),
              router: Optional[str] = typer.Option(None, "--router"),
              set_: Optional[list[str]] = typer.Option(None, "--set", help="override KEY=JSON"),
              out: Path = typer.Option(..., "--out", help="the run folder (run.rrd, logs/)"),
              web_port: int = typer.Option(..., "--web-port"),
              grpc_port: int = typer.Option(..., "--grpc-port")) -> None:
    """The `view` process of `zenflock run --view` (the run starts it)."""
    from deploy.view_feed import run_live_view
    from transport.security import OPERATOR_CN
    plan = _plan(scenario, _overrides(None, None, set_), router, OPERATOR_CN)
    _profiled(lambda: run_live_view(plan, plan.world.session, out, web_port, grpc_port), "view")


@app.command()
def demo(out: Optional[Path] = typer.Option(None, "--out"),
         set_: Optional[list[str]] = typer.Option(None, "--set", help="override KEY=JSON, e.g. mode=lockstep"),
         quiet: bool = typer.Option(False, "--quiet"),
         force: bool = typer.Option(False, "--force", help="replace a previous run in --out")) -> None:
    """7 quadrotors in 3-D from a random start into a bearing formation with one range edge (realtime)."""
    summary = _run(SCENARIO_DIR / "demo.toml", out, _overrides(None, None, set_), None, quiet, force)
    if not summary["converged"]:
        raise typer.Exit(1)


@app.command()
def agent(scenario: Path = typer.Option(..., "--scenario", help="scenario TOML"),
          id_: Optional[int] = typer.Option(None, "--id", help="agent id"),
          ids: Optional[str] = typer.Option(None, "--ids", help="several agents in this process: 0,1,2"),
          router: Optional[str] = typer.Option(None, "--router", help="router endpoint (default tcp/127.0.0.1:7447)"),
          set_: Optional[list[str]] = typer.Option(None, "--set", help="override KEY=JSON"),
          vehicle: Optional[str] = typer.Option(None, "--vehicle", help="sim | mavlink (default: the scenario's agents.link)"),
          mavlink: Optional[str] = typer.Option(None, "--mavlink", help="autopilot URL, e.g. udpin:0.0.0.0:14550"),
          autopilot: Optional[str] = typer.Option(None, "--autopilot", help="ardupilot | px4"),
          camera: Optional[list[str]] = typer.Option(None, "--camera", help="own camera: a device (/dev/video0, 0), "
                                                     "a URL, a video file or a .mcap recording; repeat for several"),
          calibration: Optional[list[str]] = typer.Option(None, "--calibration", help="--camera: OpenCV YAML/JSON "
                                                          "or ROS camera_info YAML (one, or one per --camera)"),
          mount: Optional[list[str]] = typer.Option(None, "--mount", help="--camera: x,y,z[,roll,pitch,yaw] (m, "
                                                    "deg) on the body; default: sensing.camera_mounts, else forward"),
          record_camera: bool = typer.Option(False, "--record-camera", help="--camera: publish every frame (JPEG) "
                                             "on vehicle/<i>/camera_jpeg, which the run's log records"),
          camera_pace: str = typer.Option("realtime", "--camera-pace", help="--camera file or recording: realtime "
                                          "| every_frame (offline: none dropped)"),
          nice: int = typer.Option(0, "--nice", min=0, max=19,
                                   help="lower this process's CPU priority by N (os.nice) before it starts")) -> None:
    """Run one agent (or several sharing a session) of a scenario, on a simulated or a MAVLink vehicle."""
    from agent.process import run_agents
    from transport.security import agent_cn
    if (id_ is None) == (ids is None):
        raise UsageError("give exactly one of --id N or --ids 0,1,2")
    try:
        wanted = [id_] if id_ is not None else [int(x) for x in ids.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--ids expects comma-separated integers: got {ids!r}") from None
    if not wanted:
        raise UsageError("--ids names no agent")
    plan = _plan(scenario, _overrides(None, None, set_), router, agent_cn(min(wanted)))
    for i in wanted:
        if not 0 <= i < len(plan.agents):
            raise UsageError(f"agent id {i} outside 0..{len(plan.agents) - 1} of {scenario}")
    configs = [plan.agents[i] for i in wanted]
    if vehicle not in (None, "sim", "mavlink"):
        raise UsageError(f"--vehicle must be sim or mavlink: got {vehicle!r}")
    if vehicle == "sim":
        configs = [replace(c, vehicle_link="sim_batch" if c.batches else "sim") for c in configs]
    if vehicle == "mavlink" or configs[0].vehicle_link == "mavlink":
        if len(configs) != 1:
            raise UsageError("a MAVLink vehicle is one robot: give --id, not several --ids")
        url = mavlink or configs[0].mavlink_url
        pilot = autopilot or configs[0].autopilot
        if not url:
            raise UsageError("--vehicle mavlink needs --mavlink URL (e.g. udpin:0.0.0.0:14550)")
        if pilot not in ("ardupilot", "px4"):
            raise UsageError(f"--autopilot must be ardupilot or px4: got {pilot!r}")
        configs = [replace(configs[0], vehicle_link="mavlink", mavlink_url=url, autopilot=pilot)]
    if camera:
        from deploy.camera_flags import camera_specs, with_cameras
        if len(configs) != 1:
            raise UsageError("--camera is one robot's: give --id, not several --ids")
        if not calibration:
            raise UsageError("--camera needs --calibration FILE (zenflock calibrate writes one)")
        specs = camera_specs(camera, calibration, mount or [], load_scenario(scenario, _overrides(None, None, set_)),
                             record=record_camera, pace=camera_pace)
        configs = [with_cameras(configs[0], specs)]
    elif calibration or mount or record_camera:
        raise UsageError("--calibration, --mount and --record-camera go with --camera SOURCE")
    from transport.session import use_compact_runtime
    use_compact_runtime()
    if nice:
        import os
        os.nice(nice)  # before Zenoh starts its thread, which inherits it
    _profiled(lambda: asyncio.run(run_agents(configs, configs[0].session)), f"agents-{wanted[0]}")


@app.command()
def world(scenario: Path = typer.Option(..., "--scenario"),
          router: Optional[str] = typer.Option(None, "--router"),
          set_: Optional[list[str]] = typer.Option(None, "--set", help="override KEY=JSON")) -> None:
    """Run the world process of a scenario: MuJoCo, or (world.vehicles = external) sensing from the autopilots."""
    from transport.security import WORLD_CN
    plan = _plan(scenario, _overrides(None, None, set_), router, WORLD_CN)
    if plan.world.vehicles == "external":  # no MuJoCo: the vehicles are autopilots the agents fly
        from sim.external_world import run_external_world as run_world
    else:
        from sim.world_process import run_world
    _profiled(lambda: asyncio.run(run_world(plan.world)), "world")


@app.command()
def router(listen: list[str] = typer.Option(..., "--listen", help="endpoint to listen on, e.g. tcp/127.0.0.1:7447"),
           connect: Optional[list[str]] = typer.Option(None, "--connect", help="another host's router"),
           keys: Optional[Path] = typer.Option(None, "--keys", help="secure: a `zenflock keys` folder (mutual TLS, "
                                                                    "access control from --scenario)"),
           scenario: Optional[Path] = typer.Option(None, "--scenario", help="secure: the run's scenario"),
           name: str = typer.Option("main", "--name", help="secure: this router's certificate, router-<name>"),
           set_: Optional[list[str]] = typer.Option(None, "--set", help="override KEY=JSON of --scenario")) -> None:
    """Run a Zenoh router (one per host; routers connect to each other)."""
    from transport.router import serve_router
    tls, acl = None, None
    if keys is not None:
        if scenario is None:
            raise UsageError("--keys needs --scenario (the access control follows the run's agents and swarm)")
        from deploy.plan import agent_spans
        from deploy.security_keys import routers_in
        from transport.keys import Keys
        from transport.security import TlsIdentity, access_control, router_cn
        s = load_scenario(scenario, _overrides(None, None, set_))
        try:
            tls = TlsIdentity.in_folder(keys, router_cn(name))
        except FileNotFoundError as exc:
            raise UsageError(str(exc)) from None
        from deploy.plan import name_as_swarm
        acl = access_control(Keys(s.swarm or name_as_swarm(s.name)), agent_spans(s.agents.count, s.agents.per_process),
                             [r for r in routers_in(keys) if r != name])
    try:
        from deploy.processes import exit_with_parent
        exit_with_parent()
        serve_router(list(listen), list(connect or []), tls=tls, access_control=acl)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


@app.command()
def keys(out: Path = typer.Option(..., "--out", help="folder for ca.pem and each <cn>.pem / <cn>.key"),
         agents: int = typer.Option(..., "--agents", min=1, help="robots: certificates agent-0 .. agent-<N-1>"),
         routers: str = typer.Option("main", "--routers", help="router names, comma-separated (router-<name>)")
         ) -> None:
    """A swarm's CA and one certificate per agent, the world, the operator and each router (secure runs)."""
    from deploy.security_keys import write_keys
    try:
        names = write_keys(out, agents, [r.strip() for r in routers.split(",") if r.strip()])
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    print(f"{len(names)} certificates and ca.pem in {out} (private keys mode 0600)")


@app.command()
def check(scenario: Path = typer.Argument(...)) -> None:
    """Validate a scenario and report bearing and distance rigidity of its formation and graph."""
    from deploy.capacity import check_memory
    loaded = load_scenario(scenario)
    check_memory(loaded)  # before importing the planning and rigidity code: a refusal takes no time
    from deploy.check import check_scenario
    ok = check_scenario(loaded)  # refuses what the run would refuse (the estimate includes its rigidity SVD)
    if not ok:
        raise typer.Exit(1)


@app.command()
def bench(name: str = typer.Argument(..., help="scale | transport | qp | formation | perception | faults | soak | mpc "
                                              "| flocking | vehicle | hosts | family (issue 15's quadrotor family: "
                                              "the full sweep takes about 1 h, --quick about 10 min) | liveliness"),
          agents: Optional[int] = typer.Option(None, "--agents", min=1, help="default: scale 100, soak 20, faults 7"),
          per_process: int = typer.Option(1, "--per-process"),
          duration: Optional[float] = typer.Option(None, "--duration", min=0.5,
                                                   help="seconds per run (default: scale 20, soak 1800, faults 30)"),
          quick: bool = typer.Option(False, "--quick", help="faults: 1 seed, the clean point and 60 % bursty loss; "
                                                            "flocking: 2 starts; vehicle: a shorter program; "
                                                            "family: 5 members, one over MAVLink"),
          vehicle: str = typer.Option("quadrotor", "--vehicle", help="vehicle: quadrotor | point"),
          link: str = typer.Option("zenoh", "--link", help="vehicle: zenoh (lockstep) | mavlink (realtime)"),
          agent_nice: Optional[int] = typer.Option(None, "--agent-nice", min=0, max=19,
                                                   help="scale/soak: agent processes' niceness (default: the bench's)"),
          secure: bool = typer.Option(False, "--secure", help="transport: plain vs secure router (p50 ratio); "
                                                               "scale: a secure run"),
          start: str = typer.Option("perturbed", "--start", help="scale: perturbed | random | both"),
          source: Optional[str] = typer.Option(None, "--source", help="perception: a video through the camera "
                                                                      "link (rendered: its own frames via mp4v)"),
          mode: Optional[str] = typer.Option(None, "--mode", help="family: realtime (default) | lockstep (without "
                                                                  "the MAVLink members)"),
          view: bool = typer.Option(False, "--view", help="scale: with the live view (run --view) fed the run"),
          json_path: Optional[Path] = typer.Option(None, "--json", help="also write the figures here")) -> None:
    """Benchmarks that print figures (and write them with --json)."""
    from deploy.bench import run_bench
    plot = json_path.with_suffix(".png") if json_path is not None and name == "vehicle" else None
    figures = run_bench(name, agents=agents, per_process=per_process, duration_s=duration, agent_nice=agent_nice,
                        quick=quick, vehicle=vehicle, link=link, plot_path=plot, secure=secure, start=start,
                        source=source, mode=mode, view=view)
    from rich.console import Console
    from rich.table import Table
    table = Table(title=f"bench {name}")
    table.add_column("figure")
    table.add_column("value")
    rows = {key: value for key, value in figures.items() if isinstance(value, list) and value
            and all(isinstance(r, dict) for r in value)}  # a bench's own table (family: one row per member)
    for key, value in rows.items():
        rows_table = Table(title=f"bench {name}: {key}")
        for column in value[0]:
            rows_table.add_column(column)
        for r in value:
            rows_table.add_row(*(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r.values()))
        Console().print(rows_table)
    for key, value in figures.items():
        if key not in rows:
            table.add_row(key, f"{value:.4g}" if isinstance(value, float) else str(value))
    Console().print(table)
    if json_path is not None:
        json_path.write_text(json.dumps(figures, indent=2) + "\n")


@app.command()
def calibrate(images_dir: Path = typer.Argument(..., help="folder of chessboard views (png, jpg, ...)"),
              board: str = typer.Option("9x6", "--board", help="inner corners, COLUMNSxROWS"),
              square_m: float = typer.Option(..., "--square-m", help="side of one square [m]"),
              out: Path = typer.Option(..., "--out", help="calibration file to write (OpenCV YAML, or .json)")) -> None:
    """Chessboard calibration of a camera (OpenCV); prints K, distortion and the reprojection error."""
    from deploy.calibration import calibrate_folder
    figures = calibrate_folder(images_dir, board, square_m, out)
    print(json.dumps(figures, indent=2))


@app.command()
def dataset(scenario: Path = typer.Argument(..., help="scenario TOML (its agents, sensing camera keys)"),
            frames: int = typer.Option(200, "--frames", min=1),
            out: Path = typer.Option(..., "--out", help="dataset folder")) -> None:
    """Rendered frames with exact YOLO and KITTI labels and calibration, from ground truth."""
    from deploy.dataset import write_dataset
    load_scenario(scenario)  # a bad file is a one-line error before any rendering
    info = write_dataset(scenario, frames, out)
    print(json.dumps({k: v for k, v in info.items() if isinstance(v, (int, float, str))}, indent=2))


@app.command()
def reproduce(name: Optional[str] = typer.Argument(None),
              out: Optional[Path] = typer.Option(None, "--out"),
              seeds: Optional[int] = typer.Option(None, "--seeds"),
              quick: bool = typer.Option(False, "--quick", help="a small size: shows it runs, not the paper's figures"),
              live: bool = typer.Option(False, "--live", help="tron-rotation, tron-localization, poster-kcf: also run "
                                                              "the same case through the runtime (lockstep), batch "
                                                              "beside live"),
              list_: bool = typer.Option(False, "--list", help="list the reproductions")) -> None:
    """Reproduce a paper result in the batch simulator: result.json, plots, and a table beside the paper's."""
    from rich.console import Console
    from deploy.reproduce import format_table, list_reproductions, run_reproduction
    names = dict(list_reproductions())
    names.update(CARRY_REPRODUCTIONS)
    if list_ or name is None:
        for n, text in names.items():
            print(f"{n:20s} {text}")
        return
    if name not in names:
        raise UsageError(f"unknown reproduction {name!r}; try: {', '.join(names)}")
    folder = out or Path("runs") / "reproduce" / name
    if name in CARRY_REPRODUCTIONS:  # real processes and MuJoCo, not the batch simulator: `zenflock carry --processes`
        if quick:
            raise UsageError(f"--quick is for the batch-simulator reproductions; for {name}: zenflock carry --duration")
        if live:
            raise UsageError(f"--live is for tron-rotation, tron-localization and poster-kcf: {name} runs as "
                             "processes already")
        from deploy.carry_processes import run_carry_processes
        result = run_carry_processes(name, folder)
    else:
        try:
            result = run_reproduction(name, folder, seeds, quick, live)
        except ValueError as exc:  # --seeds 0, --live for a batch-only reproduction
            raise UsageError(str(exc)) from None
    Console().print(format_table(result))


CARRY_REPRODUCTIONS = {
    "carry-circle": "Thesis §5.6-5.7: three manipulators carry a box around r = 0.5 m, fixed then rotating heading.",
    "carry-obstacle": "Thesis §5.8: from (1.0, 1.0) to (-1.0, -1.5) around an obstacle, with a 1 s data cut.",
    "carry-push": "Thesis §5.9: an operator pushes the box 5 cm in x; the formation follows.",
}


CARRY_SWARM = "carry"  # the swarm of a carry run, and so where `zenflock push` sends by default


def _carry_keys(swarm: str):
    from transport.keys import Keys
    try:
        return Keys(swarm)
    except ValueError as exc:
        raise UsageError(f"--swarm: {exc}") from None


@app.command()
def carry(name: str = typer.Argument(..., help=f"{' | '.join(CARRY_REPRODUCTIONS)}, or a scenario .toml"),
          out: Path = typer.Option(..., "--out", help="run folder: result.json, plots, logs"),
          duration: Optional[float] = typer.Option(None, "--duration",
                                                   help="seconds of carrying per leg (default: the scenario's)"),
          processes: bool = typer.Option(False, "--processes",
                                         help="router, world, brain and one agent per manipulator as processes"),
          router: Optional[str] = typer.Option(None, "--router",
                                               help="--processes: the router's endpoint, for `zenflock push` "
                                                    "(default a free loopback port)"),
          swarm: str = typer.Option(CARRY_SWARM, "--swarm", help="--processes: the swarm name (keys zf/<swarm>/)"),
          view: bool = typer.Option(False, "--view", help="a live 3-D view (Rerun, [view] extra) served on "
                                                          "127.0.0.1, prints its URL, writes run.rrd; implies "
                                                          "--processes"),
          view_port: Optional[int] = typer.Option(None, "--view-port", min=1, max=65535,
                                                  help="--view: the web viewer's port (default a free one)")
          ) -> None:
    """The thesis' collaborative carrying: three mobile manipulators and a cascaded MPC brain (MuJoCo)."""
    _carry(name, out, duration, processes, router, swarm, view, view_port)


def _carry(name: str, out: Path, duration: Optional[float], processes: bool, router: Optional[str], swarm: str,
           view: bool, view_port: Optional[int]) -> None:
    from deploy.carry_scenario import load_carry_scenario
    load_carry_scenario(name)  # an unknown name or a bad file is a one-line error before anything starts
    if duration is not None and not duration > 0:
        raise UsageError(f"--duration must be > 0: got {duration}")
    if view_port is not None and not view:
        raise UsageError("--view-port needs --view")
    if view:  # the view is fed the processes' traffic
        from deploy.processes import free_tcp_port
        from deploy.view_server import rerun_cli
        rerun_cli()  # without the [view] extra: one line, before anything starts
        processes, view_port = True, view_port or free_tcp_port()
    if processes:
        _carry_keys(swarm)
        if router is not None:
            _session(router)  # a malformed endpoint is a one-line error too
        from deploy.carry_processes import run_carry_processes
        result = run_carry_processes(name, out, duration, swarm=swarm, endpoint=router, view_port=view_port)
    else:
        from deploy.carry_run import run_carry
        result = run_carry(name, out, duration)
    print(json.dumps(result["metrics"], indent=2))


@app.command("carry-role", hidden=True)
def carry_role(role: str = typer.Argument(..., help="world | brain | agent0 | agent1 | agent2"),
               name: str = typer.Argument(..., help="scenario name or .toml"),
               out: Path = typer.Option(..., "--out"),
               router: str = typer.Option(..., "--router"),
               swarm: str = typer.Option(..., "--swarm"),
               orientation: Optional[str] = typer.Option(None, "--orientation", help="the leg: fixed | rotating"),
               duration: float = typer.Option(..., "--duration", help="seconds of carrying")) -> None:
    """One process of a `zenflock carry --processes` leg (the run starts these)."""
    from deploy.carry_processes import ROLES, run_role
    from deploy.carry_scenario import load_carry_scenario
    if role not in ROLES:
        raise UsageError(f"carry role must be one of {', '.join(ROLES)}: got {role!r}")
    scenario, keys = load_carry_scenario(name), _carry_keys(swarm)
    _profiled(lambda: asyncio.run(run_role(role, scenario, router, keys, out, orientation, duration)),
              f"carry-{role}-{orientation}")


@app.command("carry-view", hidden=True)
def carry_view(name: str = typer.Argument(..., help="scenario name or .toml"),
               out: Path = typer.Option(..., "--out", help="the run folder (run.rrd, logs/)"),
               router: str = typer.Option(..., "--router"),
               swarm: str = typer.Option(..., "--swarm"),
               web_port: int = typer.Option(..., "--web-port"),
               grpc_port: int = typer.Option(..., "--grpc-port")) -> None:
    """The `view` process of `zenflock carry --view` (the run starts it)."""
    from deploy.carry_scenario import load_carry_scenario
    from deploy.carry_view_feed import run_carry_view
    scenario = load_carry_scenario(name)
    _carry_keys(swarm)
    _profiled(lambda: run_carry_view(scenario, router, swarm, out, web_port, grpc_port), "view")


@app.command()
def push(dx: float = typer.Option(..., "--dx", help="push of the box in x [m]"),
         dy: float = typer.Option(0.0, "--dy", help="push in y [m]"),
         hold: float = typer.Option(10.0, "--hold", help="how long the operator holds it [s]"),
         router: str = typer.Option("tcp/127.0.0.1:7447", "--router", help="the carry run's router"),
         swarm: str = typer.Option(CARRY_SWARM, "--swarm", help="the carry run's swarm"),
         keys: Optional[Path] = typer.Option(None, "--keys", help="a secure router: the operator's certificate in "
                                                                  "this `zenflock keys` folder")) -> None:
    """Push the carried box (ops/push), as the thesis' human operator does."""
    from deploy.carry_processes import publish_push
    tls = None
    if keys is not None:
        from transport.security import OPERATOR_CN, TlsIdentity
        try:
            tls = TlsIdentity.in_folder(keys, OPERATOR_CN)
        except FileNotFoundError as exc:
            raise UsageError(str(exc)) from None
    try:
        publish_push(dx, dy, hold, endpoint=router, swarm=swarm, tls=tls)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


# click's UsageError (a bad option value, an unknown command), reached through typer's public BadParameter
CLICK_USAGE_ERROR = typer.BadParameter.__mro__[1]


def main() -> None:
    try:
        code = app(standalone_mode=False)  # typer's own argument errors come here too, as one line below
    except CLICK_USAGE_ERROR as exc:
        if not exc.format_message().strip() and exc.ctx is not None:  # no arguments at all: the help
            print(exc.ctx.get_help())
        else:
            print(f"error: {one_line(exc.format_message())} (see --help)", file=sys.stderr)
        sys.exit(2)
    except typer.Abort:  # click's form of Ctrl-C
        sys.exit(130)
    except (ScenarioError, UsageError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    except RunError as exc:  # people get one line; the run folder's logs have the rest
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)
    except RunInterrupted as exc:  # SIGINT/SIGTERM during a run: reaped, partial summary written
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(130)
    except KeyboardInterrupt:
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
