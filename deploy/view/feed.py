"""What feeds a view: a live run's traffic (`zenflock run --view` spawns this as its `view` process) or a finished
run's log.mcap (`zenflock view RUN_DIR`); both into deploy/view/live_view.py, served by deploy/view/server.py."""

from __future__ import annotations

import asyncio
import json
import os
import time
from pathlib import Path

import msgspec

from deploy.run.recorder import message_type
from deploy.user_errors import RunError, UsageError
from deploy.view.server import ViewerServer, grpc_url, private_home_env
from transport.messages import (CameraMsg, DecodeError, DetectionsMsg, OpsMsg, RejectedMessage, StatusMsg,
                                TruthMsg, WorldStatusMsg, decode)

POLL_S = 0.05  # how often the live view takes in the run's traffic (it samples at 10 Hz of sim time)
VIEW_NICE = 10  # the view (and its server) yields the CPU to the world and the agents: a view must not cost the run
RRD_NAME = "run.rrd"
SCENE_NAME = "scene.json"  # beside summary.json: the desired formation a replay draws its ghost from


def start_viewer_server(run_dir: Path, web_port: int, grpc_port: int,
                        recordings: tuple[Path, ...] = ()) -> ViewerServer:
    """The loopback viewer server (holding `recordings`, .rrd files), this process and it using a HOME in
    run_dir/logs/ (analytics disabled there)."""
    env = private_home_env(run_dir / "logs" / "rerun-home")
    os.environ.update({k: env[k] for k in ("HOME", "XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME")})
    server = ViewerServer.start(web_port, grpc_port, env, run_dir / "logs" / "rerun-server.log",
                                recordings=recordings)
    if not server.wait_listening():
        server.close()
        raise RunError(f"the Rerun viewer did not listen on 127.0.0.1:{web_port} and :{grpc_port} "
                       f"(see {run_dir / 'logs' / 'rerun-server.log'})")
    return server


def scene_of(plan) -> dict:
    """What the view draws besides the traffic and the graph (summary.json has "edges"): the desired formation,
    whether the team's heading is free, whether robots have cameras (a run writes it as scene.json)."""
    s = plan.scenario
    return {"desired_m": [[round(float(x), 6) for x in row] for row in plan.desired_m],
            "heading_free": s.estimation.frame == "local", "vision": s.sensing.mode == "vision"}


def _view(recording, scene: dict, edges):
    import numpy as np
    from deploy.view.live_view import SwarmView
    desired = scene.get("desired_m")
    view = SwarmView(recording, None if desired is None else np.asarray(desired, dtype=float),
                     [tuple(e) for e in edges], heading_free=bool(scene.get("heading_free")))
    view.start()
    return view


class LiveFeed:
    """Takes in a run's truth, status, camera frames and detections, ops and liveliness and hands them to the view
    (decoded, sampled)."""

    def __init__(self, view, keys, agent_count: int) -> None:
        self.view, self.keys, self.agent_count = view, keys, agent_count
        self.last_time_s = 0.0
        self.done = False

    def take(self, key: str, payload: bytes) -> None:
        parts = key.split("/")
        try:
            if key == self.keys.world_truth():
                truth = decode(payload, TruthMsg)
                self.last_time_s = truth.time_s
                self.view.truth(truth)
            elif key == self.keys.world_status():
                status = decode(payload, WorldStatusMsg)
                self.view.world_status(status)
            elif len(parts) == 5 and parts[2] == "agent" and parts[4] == "status":
                self.view.status(decode(payload, StatusMsg, agent_count=self.agent_count))
            elif parts[-1] == "camera":
                if self.view.wants_camera(self.keys.index_in(key, "vehicle"), self.last_time_s):
                    self.view.camera(decode(payload, CameraMsg))  # decoded only when the view draws it
            elif parts[-1] == "detections":
                self.view.detections(decode(payload, DetectionsMsg, agent_count=self.agent_count))
            elif len(parts) >= 4 and parts[2] == "ops":
                ops = decode(payload, OpsMsg)
                self.view.ops(ops, self.last_time_s)
                self.done = self.done or ops.verb == "stop"
        except (DecodeError, RejectedMessage):
            pass

    def liveliness(self, key: str, kind: str) -> None:
        i = self.keys.index_in(key, "agent")
        if i is None:
            return
        if kind == "put":
            if i in self.view.dead:
                self.view.rejoin(i, self.last_time_s)
        elif not self.done:
            self.view.death(i, self.last_time_s)


async def _feed_live(plan, session, run_dir: Path, grpc_port: int) -> None:
    from deploy.view.live_view import close_recording, open_recording
    from transport.keys import Keys
    from transport.process_start import process_started
    from transport.session import Transport
    scene = scene_of(plan)
    recording = open_recording(plan.swarm, [grpc_url(grpc_port), run_dir / RRD_NAME], scene["vision"])
    view = _view(recording, scene, plan.edges)
    keys = Keys(plan.swarm)
    feed = LiveFeed(view, keys, plan.scenario.agents.count)
    stopped = asyncio.Event()
    with Transport(session) as t:
        inbox = None
        wanted = [keys.world_truth(), keys.world_status(), f"{keys.prefix}/agent/*/status", f"{keys.prefix}/ops/**"]
        if scene["vision"]:
            wanted.append(f"{keys.prefix}/vehicle/*/camera")
            wanted.append(f"{keys.prefix}/vehicle/*/detections")
        for key in wanted:
            inbox = t.poll(key, maxlen=10_000, inbox=inbox)
        alive = t.poll_liveliness(f"{keys.prefix}/agent/*", maxlen=10_000)
        process_started(stopped.set)
        while not stopped.is_set():
            for item in inbox.drain():
                feed.take(item.key, item.payload)
            for item in alive.drain():
                feed.liveliness(item.key, item.kind)
            if feed.done:
                break
            try:
                await asyncio.wait_for(stopped.wait(), POLL_S)
            except asyncio.TimeoutError:
                pass
    close_recording(recording)


def run_live_view(plan, session, run_dir: Path, web_port: int, grpc_port: int) -> None:
    """The `view` process of `zenflock run --view`: serve the viewer, feed it the run until the run stops."""
    os.nice(VIEW_NICE)  # before the server starts: it inherits it
    server = start_viewer_server(run_dir, web_port, grpc_port)
    try:
        asyncio.run(_feed_live(plan, session, run_dir, grpc_port))
    finally:
        server.close()


_REPLAYED = (TruthMsg, StatusMsg, CameraMsg, DetectionsMsg, OpsMsg, WorldStatusMsg)


def feed_from_mcap(view, log_path: Path) -> int:
    """Every truth, status, camera, detections and ops message of `log_path` into the view; returns how many were
    taken."""
    from mcap.reader import make_reader
    taken, last_time_s = 0, 0.0
    with open(log_path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            kind = message_type(channel.topic)
            if kind not in _REPLAYED or channel.message_encoding != "json":
                continue
            try:
                value = msgspec.json.decode(message.data, type=kind)
            except (msgspec.DecodeError, msgspec.ValidationError):
                continue
            taken += 1
            if kind is TruthMsg:
                last_time_s = value.time_s
                view.truth(value)
            elif kind is StatusMsg:
                view.status(value)
            elif kind is WorldStatusMsg:
                view.world_status(value)
            elif kind is CameraMsg:
                view.camera(value)
            elif kind is DetectionsMsg:
                view.detections(value)
            else:
                view.ops(value, last_time_s)
    return taken


def _summary_events(view, summary: dict) -> None:
    """The supervisor's record of deaths, rejoins and faults, as events at their sim times."""
    for death in summary.get("deaths_seen", []):
        view.death(int(death["agent"]), float(death["at_s"]))
    for rejoin in summary.get("rejoins_seen", []):
        view.rejoin(int(rejoin["agent"]), float(rejoin["at_s"]))
    for fault in summary.get("faults_applied", []):
        who = fault.get("agent", fault.get("host"))
        view.event(float(fault.get("at_s", 0.0)), f"fault: {fault.get('kind')} {'' if who is None else who}", "WARN")


def replay_run(run_dir: Path, web_port: int, grpc_port: int, for_s: float | None, say=print) -> dict:
    """`zenflock view RUN_DIR`: the run's log.mcap into a served viewer (and run.rrd if missing); serves until Ctrl-C
    or for `for_s` seconds. Returns what it did (url, messages, rrd written)."""
    log_path = run_dir / "log.mcap"
    if not run_dir.is_dir():
        raise UsageError(f"{run_dir}: not a folder (give a run folder, e.g. runs/bearing7)")
    if not log_path.is_file() and (run_dir / RRD_NAME).is_file():  # a carrying run's view records run.rrd only
        return _serve_recording(run_dir, web_port, grpc_port, for_s, say)
    if not log_path.is_file():
        raise UsageError(f"{run_dir}: has no log.mcap (a run with world.record = false cannot be replayed) "
                         f"nor {RRD_NAME}")
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        summary = {}
    try:
        scene = json.loads((run_dir / SCENE_NAME).read_text())
    except (OSError, ValueError):
        scene = {}  # a run from before scene.json: no ghost
    rrd = run_dir / RRD_NAME
    write_rrd = not rrd.exists()
    server = start_viewer_server(run_dir, web_port, grpc_port)
    try:
        say(f"view: {server.url}", flush=True)
        from deploy.view.live_view import close_recording, open_recording
        recording = open_recording(run_dir.name, [grpc_url(grpc_port), *([rrd] if write_rrd else [])],
                                   bool(scene.get("vision")))
        view = _view(recording, scene, summary.get("edges", []))
        taken = feed_from_mcap(view, log_path)
        _summary_events(view, summary)
        close_recording(recording)
        say(f"replayed {taken} messages of {log_path}" + (f"; wrote {rrd}" if write_rrd else ""), flush=True)
        _serve(server, for_s)
    finally:
        server.close()
    return {"url": server.url, "messages": taken, "rrd_written": write_rrd}


def _serve(server: ViewerServer, for_s: float | None) -> None:
    """Until Ctrl-C, the server's end or `for_s` seconds."""
    deadline = None if for_s is None else time.monotonic() + for_s
    try:
        while (deadline is None or time.monotonic() < deadline) and server.popen.poll() is None:
            time.sleep(0.2 if deadline is None else max(0.0, min(0.2, deadline - time.monotonic())))
    except KeyboardInterrupt:
        pass


def _serve_recording(run_dir: Path, web_port: int, grpc_port: int, for_s: float | None, say) -> dict:
    """A run folder with run.rrd and no log.mcap (a carrying run with --view): the recording served as it is."""
    rrd = run_dir / RRD_NAME
    server = start_viewer_server(run_dir, web_port, grpc_port, recordings=(rrd.resolve(),))
    try:
        say(f"view: {server.url}", flush=True)
        say(f"replayed {rrd} (no log.mcap)", flush=True)
        _serve(server, for_s)
    finally:
        server.close()
    return {"url": server.url, "messages": 0, "rrd_written": False}


def replay_verb(run_dir: Path, port: int | None, for_s: float | None) -> dict:
    """`zenflock view RUN_DIR`: the run replayed into a viewer on 127.0.0.1 (a free port unless given)."""
    from deploy.run.processes import free_tcp_port
    from deploy.view.server import rerun_cli
    rerun_cli()
    web_port = port or free_tcp_port()
    return replay_run(run_dir, web_port, free_tcp_port(other_than=(web_port,)), for_s)


def run_live_view_process(scenario: Path, router: str | None, sets: list[str] | None, out: Path, web_port: int,
                          grpc_port: int) -> None:
    """The `view` process of `zenflock run --view` (`zenflock live-view`, which the run starts)."""
    from deploy.cli_inputs import plan_for_process
    from deploy.run.processes import run_child
    from transport.security import OPERATOR_CN
    plan = plan_for_process(scenario, sets, router, OPERATOR_CN)
    run_child(lambda: run_live_view(plan, plan.world.session, out, web_port, grpc_port), "view")
