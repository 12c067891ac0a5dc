"""The `zenflock` command: each verb a thin function over library calls; errors for people are one line, exit 2."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

from deploy.carry.launch import CARRY_REPRODUCTIONS, CARRY_SWARM, launch_carry
from deploy.cli_inputs import overrides_from_flags
from deploy.run.launch import is_carry_scenario, launch_run
from deploy.scenario import ScenarioError, load_scenario
from deploy.user_errors import RunError, RunInterrupted, UsageError, one_line

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="zenflock: robot teams as asyncio processes over Zenoh, a MuJoCo world, MAVLink autopilots.")

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"


def _view_port(view: bool, view_port: Optional[int]) -> Optional[int]:
    """`--view [--view-port N]`: the web viewer's port (a free one unless given); None without --view."""
    if view_port is not None and not view:
        raise UsageError("--view-port needs --view")
    if not view:
        return None
    from deploy.run.processes import free_tcp_port
    return view_port or free_tcp_port()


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
        px4: Optional[Path] = typer.Option(None, "--px4", help="PX4_BUILD folder (build/px4_sitl_default): one PX4 "
                                                               "SIH copter per agent flying px4 (agents.autopilot "
                                                               "/ autopilots), landed and reaped after"),
        view: bool = typer.Option(False, "--view", help="a live 3-D view (Rerun, [view] extra) served on 127.0.0.1; "
                                                        "prints its URL, writes run.rrd"),
        view_port: Optional[int] = typer.Option(None, "--view-port", min=1, max=65535,
                                                help="--view: the web viewer's port (default a free one)")
        ) -> None:
    """Run a scenario: router, world and agents; writes summary.json, log.mcap and plots/."""
    if is_carry_scenario(scenario):  # a carrying scenario (carry-*.toml): `zenflock carry FILE --processes`
        given = [flag for flag, value in (("--agents", agents), ("--seed", seed), ("--set", set_), ("--secure", secure),
                                          ("--hosts", hosts), ("--netns", netns), ("--sitl", sitl), ("--px4", px4),
                                          ("--router", router)) if value]  # its router: zenflock carry --router
        from deploy.carry.launch import launch_carry_file_as_run
        launch_carry_file_as_run(scenario, out, force, view, view_port, given)
        return
    overrides = overrides_from_flags(agents, seed, set_)
    if secure:
        overrides["security.enabled"] = True
    launch_run(scenario, out, overrides, router, quiet, force, hosts, netns, sitl, _view_port(view, view_port), px4)


@app.command("view")
def view_run(run_dir: Path = typer.Argument(..., help="a run folder (with log.mcap)"),
             port: Optional[int] = typer.Option(None, "--port", min=1, max=65535,
                                                help="the web viewer's port (default a free one)"),
             for_s: Optional[float] = typer.Option(None, "--for", min=0.0, help="serve this many seconds, then end "
                                                                               "(default: until Ctrl-C)")) -> None:
    """Replay a finished run's log.mcap into a 3-D view served on 127.0.0.1 (prints its URL; writes run.rrd)."""
    from deploy.view.feed import replay_verb
    replay_verb(run_dir, port, for_s)


@app.command("live-view", hidden=True)
def live_view(scenario: Path = typer.Option(..., "--scenario"),
              router: Optional[str] = typer.Option(None, "--router"),
              set_: Optional[list[str]] = typer.Option(None, "--set", help="override KEY=JSON"),
              out: Path = typer.Option(..., "--out", help="the run folder (run.rrd, logs/)"),
              web_port: int = typer.Option(..., "--web-port"),
              grpc_port: int = typer.Option(..., "--grpc-port")) -> None:
    """The `view` process of `zenflock run --view` (the run starts it)."""
    from deploy.view.feed import run_live_view_process
    run_live_view_process(scenario, router, set_, out, web_port, grpc_port)


@app.command()
def demo(out: Optional[Path] = typer.Option(None, "--out"),
         set_: Optional[list[str]] = typer.Option(None, "--set", help="override KEY=JSON, e.g. mode=lockstep"),
         quiet: bool = typer.Option(False, "--quiet"),
         force: bool = typer.Option(False, "--force", help="replace a previous run in --out")) -> None:
    """7 quadrotors in 3-D from a random start into a bearing formation with one range edge (realtime)."""
    summary = launch_run(SCENARIO_DIR / "demo.toml", out, overrides_from_flags(None, None, set_), None, quiet, force)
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
    from deploy.nodes.agent import AgentFlags, run_agent_process
    run_agent_process(AgentFlags(scenario, id_, ids, router, set_, vehicle, mavlink, autopilot, camera, calibration,
                                 mount, record_camera, camera_pace, nice))


@app.command()
def world(scenario: Path = typer.Option(..., "--scenario"),
          router: Optional[str] = typer.Option(None, "--router"),
          set_: Optional[list[str]] = typer.Option(None, "--set", help="override KEY=JSON")) -> None:
    """Run the world process of a scenario: MuJoCo, or (world.vehicles = external) sensing from the autopilots."""
    from deploy.nodes.world import run_world_process
    run_world_process(scenario, router, set_)


@app.command()
def router(listen: list[str] = typer.Option(..., "--listen", help="endpoint to listen on, e.g. tcp/127.0.0.1:7447"),
           connect: Optional[list[str]] = typer.Option(None, "--connect", help="another host's router"),
           keys: Optional[Path] = typer.Option(None, "--keys", help="secure: a `zenflock keys` folder (mutual TLS, "
                                                                    "access control from --scenario)"),
           scenario: Optional[Path] = typer.Option(None, "--scenario", help="secure: the run's scenario"),
           name: str = typer.Option("main", "--name", help="secure: this router's certificate, router-<name>"),
           set_: Optional[list[str]] = typer.Option(None, "--set", help="override KEY=JSON of --scenario")) -> None:
    """Run a Zenoh router (one per host; routers connect to each other)."""
    from deploy.nodes.router import run_router_process
    run_router_process(list(listen), list(connect or []), keys, scenario, name, set_)


@app.command()
def keys(out: Path = typer.Option(..., "--out", help="folder for ca.pem and each <cn>.pem / <cn>.key"),
         agents: int = typer.Option(..., "--agents", min=1, help="robots: certificates agent-0 .. agent-<N-1>"),
         routers: str = typer.Option("main", "--routers", help="router names, comma-separated (router-<name>)")
         ) -> None:
    """A swarm's CA and one certificate per agent, the world, the operator and each router (secure runs)."""
    from deploy.run.keys import keys_verb
    keys_verb(out, agents, routers)


@app.command()
def check(scenario: Path = typer.Argument(...)) -> None:
    """Validate a scenario and report bearing and distance rigidity of its formation and graph."""
    from deploy.run.capacity import check_memory
    loaded = load_scenario(scenario)
    check_memory(loaded)  # before importing the planning and rigidity code: a refusal takes no time
    from deploy.check import check_scenario
    if not check_scenario(loaded):  # refuses what the run would refuse (the estimate includes its rigidity SVD)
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
          repeat: int = typer.Option(1, "--repeat", min=1, max=20, help="scale: run it K times; figures min / "
                                                                         "median / max (one run swings)"),
          mode: Optional[str] = typer.Option(None, "--mode", help="family, scale: realtime (default) | lockstep "
                                                                  "(family: without the MAVLink members)"),
          view: bool = typer.Option(False, "--view", help="scale: with the live view (run --view) fed the run"),
          json_path: Optional[Path] = typer.Option(None, "--json", help="also write the figures here")) -> None:
    """Benchmarks that print figures (and write them with --json)."""
    from deploy.bench import print_figures, run_bench
    plot = json_path.with_suffix(".png") if json_path is not None and name == "vehicle" else None
    figures = run_bench(name, agents=agents, per_process=per_process, duration_s=duration, agent_nice=agent_nice,
                        quick=quick, vehicle=vehicle, link=link, plot_path=plot, secure=secure, start=start,
                        source=source, mode=mode, view=view, repeat=repeat)
    print_figures(name, figures, json_path)


@app.command()
def calibrate(images_dir: Path = typer.Argument(..., help="folder of chessboard views (png, jpg, ...)"),
              board: str = typer.Option("9x6", "--board", help="inner corners, COLUMNSxROWS"),
              square_m: float = typer.Option(..., "--square-m", help="side of one square [m]"),
              out: Path = typer.Option(..., "--out", help="calibration file to write (OpenCV YAML, or .json)")) -> None:
    """Chessboard calibration of a camera (OpenCV); prints K, distortion and the reprojection error."""
    from deploy.calibration import calibrate_folder
    print(json.dumps(calibrate_folder(images_dir, board, square_m, out), indent=2))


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
    from deploy.reproduce import reproduce_verb
    reproduce_verb(name, out, seeds, quick, live, list_)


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
    launch_carry(name, out, duration, processes, router, swarm, view, view_port)


@app.command("carry-role", hidden=True)
def carry_role(role: str = typer.Argument(..., help="world | brain | agent0 | agent1 | agent2"),
               name: str = typer.Argument(..., help="scenario name or .toml"),
               out: Path = typer.Option(..., "--out"),
               router: str = typer.Option(..., "--router"),
               swarm: str = typer.Option(..., "--swarm"),
               orientation: Optional[str] = typer.Option(None, "--orientation", help="the leg: fixed | rotating"),
               duration: float = typer.Option(..., "--duration", help="seconds of carrying")) -> None:
    """One process of a `zenflock carry --processes` leg (the run starts these)."""
    from deploy.carry.launch import run_carry_role
    run_carry_role(role, name, out, router, swarm, orientation, duration)


@app.command("carry-view", hidden=True)
def carry_view(name: str = typer.Argument(..., help="scenario name or .toml"),
               out: Path = typer.Option(..., "--out", help="the run folder (run.rrd, logs/)"),
               router: str = typer.Option(..., "--router"),
               swarm: str = typer.Option(..., "--swarm"),
               web_port: int = typer.Option(..., "--web-port"),
               grpc_port: int = typer.Option(..., "--grpc-port")) -> None:
    """The `view` process of `zenflock carry --view` (the run starts it)."""
    from deploy.carry.launch import run_carry_view_process
    run_carry_view_process(name, out, router, swarm, web_port, grpc_port)


@app.command()
def push(dx: float = typer.Option(..., "--dx", help="push of the box in x [m]"),
         dy: float = typer.Option(0.0, "--dy", help="push in y [m]"),
         hold: float = typer.Option(10.0, "--hold", help="how long the operator holds it [s]"),
         router: str = typer.Option("tcp/127.0.0.1:7447", "--router", help="the carry run's router"),
         swarm: str = typer.Option(CARRY_SWARM, "--swarm", help="the carry run's swarm"),
         keys: Optional[Path] = typer.Option(None, "--keys", help="a secure router: the operator's certificate in "
                                                                  "this `zenflock keys` folder")) -> None:
    """Push the carried box (ops/push), as the thesis' human operator does."""
    from deploy.carry.launch import push_box
    push_box(dx, dy, hold, router, swarm, keys)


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
