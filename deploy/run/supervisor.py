"""`zenflock run`: start router, world and agents, wait for readiness, start the clock, apply faults, stop, summarise."""

from __future__ import annotations

import asyncio
import json
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

from agent.agent import LANDING_TIMEOUT_S, TAKEOFF_TIMEOUT_S
from agent.process import EXTERNAL_CONNECT_TIMEOUT_S
from deploy.view.foxglove_scene import SceneSpec
from deploy.run.readiness import ReadyProgress
from deploy.run.plan import RunPlan, agent_spans
from deploy.run.processes import ProcessGroup, free_tcp_port, until_listening
from deploy.run.ros_master import start_master
from deploy.user_errors import RunError, RunFailed, RunInterrupted, one_line
from deploy.run.recorder import Recorder
from deploy.run.outcome import WORLD_STALL_LIMIT_S, RunWatch, RuntimeFailure, raise_unless_completed
from deploy.run.progress import RunProgress, sample_resources
from deploy.run.scheduling import enter_realtime_class, scheduling_of
from deploy.run.summary import RunRecord, write_outputs
from transport.bridge import pump_until
from transport.keys import Keys
from transport.process_start import STOP_SIGNALS
from transport.messages import (DecodeError, OpsMsg, RejectedMessage, StatusMsg, TruthMsg, WorldStatusMsg,
                                decode, encode)
from transport.session import SessionConfig, Transport


@dataclass
class RunOptions:
    scenario_path: Path
    out_dir: Path
    router: str | None = None            # attach to this router instead of starting one
    overrides: dict = field(default_factory=dict)
    progress: bool = True
    ready_timeout_s: float | None = None
    extra_agent_routers: dict[int, str] = field(default_factory=dict)  # agent id -> router endpoint (multi-host tests)
    world_router: str | None = None
    finish_budget_s: float | None = None  # wall-time bound on the world finishing (default from the mode)
    # agent processes run this much nicer than the world and router (0: same priority). On an oversubscribed
    # machine the world plays the hardware and must keep sim time; late agents then show as deadline misses
    agent_nice: int = 0
    tls: object | None = None  # [security] enabled: the operator's TlsIdentity (transport.security)
    hosts: list | None = None  # --hosts: deploy.hosts.layout.Host per host (with netns and address under --netns)
    network: object | None = None  # --netns: the deploy.hosts.netns.NamespaceNetwork (link_down acts on it)
    sitl: object | None = None  # --sitl: the deploy.hosts.sitl_swarm.SitlSwarm whose instances the agents fly
    view_port: int | None = None  # --view: the web viewer's port (a `view` process feeds it: deploy/view/feed.py)


EXTERNAL_READY_S = EXTERNAL_CONNECT_TIMEOUT_S + TAKEOFF_TIMEOUT_S  # external vehicles: connect, then take off
POLL_S = 0.05  # realtime: how often the supervisor takes in the run's traffic
ROUTER_LOSS_WINDOW_S = 1.0  # liveliness lost this shortly before the router's loss was found: the router's, no death


def _scenario_args(opts: RunOptions) -> list[str]:
    """The scenario and the run's overrides, as every child (and a secure router, for its access control) takes
    them."""
    args = ["--scenario", str(Path(opts.scenario_path).resolve())]
    for key, value in opts.overrides.items():
        args += ["--set", f"{key}={json.dumps(value)}"]
    return args


def _child_args(opts: RunOptions, router: str) -> list[str]:
    return [*_scenario_args(opts), "--router", router]


def _agent_args(opts: RunOptions, ids: str, router: str) -> list[str]:
    nice = ["--nice", str(opts.agent_nice)] if opts.agent_nice else []
    return ["agent", "--ids", ids, *nice, *_child_args(opts, router)]


def _agent_groups(plan: RunPlan) -> list[list[int]]:
    return [list(range(first, last + 1))
            for first, last in agent_spans(plan.scenario.agents.count, plan.scenario.agents.per_process)]


class Supervisor:
    """Runs one scenario to completion; always reaps every process it started."""

    def __init__(self, plan: RunPlan, opts: RunOptions) -> None:
        self.plan = plan
        self.opts = opts
        self.keys = Keys(plan.swarm)
        self.procs = ProcessGroup(opts.out_dir / "logs")
        self.record = RunRecord(plan)
        self.recorder: Recorder | None = None
        self.statuses: dict[int, StatusMsg] = {}
        self.world_status: WorldStatusMsg | None = None
        self.alive: set[int] = set()
        self.killed: set[int] = set()
        self._ever_alive: set[int] = set()
        self._wakeup = asyncio.Event()
        self._polled = False
        self._inboxes: tuple = ()  # what _pump drains: the run's traffic (lockstep: polled statuses, then the rest)
        self._started = False
        self._stopping = False          # ops/stop sent: liveliness lost from now on is a normal shutdown, not a death
        self._alive_at_end: list[int] | None = None
        self._death_walls: list[float] = []  # when each of record.deaths was seen (monotonic)
        self._watch: RunWatch | None = None
        self.interrupted_by: str | None = None  # the signal (SIGINT, SIGTERM) that stopped the run
        self._external = plan.scenario.world.vehicles == "external"

    # ------------------------------------------------------------------ helpers
    def _world_as_hardware(self) -> None:
        """A realtime run's world loop plays the hardware: the realtime class for its main thread if the OS allows
        it (deploy/run/scheduling.py; lockstep runs wait for every agent anyway). What the world and the routers ran in
        goes to resources.json."""
        for name, child in self.procs.children.items():
            if name == "world" and self.plan.scenario.mode == "realtime":
                self.record.scheduling[name] = enter_realtime_class(child.popen.pid)
            elif name == "world" or name.startswith("router"):
                self.record.scheduling[name] = scheduling_of(child.popen.pid)

    def _pump(self) -> None:
        for item in (item for inbox in self._inboxes for item in inbox.drain()):
            if self.recorder is not None:
                self.recorder.record(item.key, item.payload, item.received_monotonic_s)
            parts = item.key.split("/")
            try:
                if item.key == self.keys.world_truth():
                    self.record.add_truth(decode(item.payload, TruthMsg))
                elif item.key == self.keys.world_status():
                    self.world_status = decode(item.payload, WorldStatusMsg)
                elif len(parts) == 5 and parts[2] == "agent" and parts[4] == "status":
                    status = decode(item.payload, StatusMsg, agent_count=self.plan.scenario.agents.count)
                    if str(status.agent) != parts[3]:  # agent j's status on agent i's key: not agent i's
                        self.record.refuse("status")
                        continue
                    self.statuses[status.agent] = status
                    self.record.add_estimates(status)
                    if status.reason:
                        self.record.add_prearm(status)
                elif parts[-1] == "share" and self.record.keeps_shares:
                    self.record.add_shares(item.payload, batch=parts[2] == "batch")
            except (DecodeError, RejectedMessage):
                self.record.supervisor_decode_errors += 1
        for item in self._alive_in.drain():
            i = self.keys.index_in(item.key, "agent")
            if i is not None:
                if item.kind == "put":
                    if i in self._ever_alive and i not in self.alive:
                        self.record.rejoins.append((i, self.record.last_time_s))
                    self.alive.add(i)
                    self._ever_alive.add(i)
                else:
                    self.alive.discard(i)
                    if not self._stopping:
                        self.record.deaths.append((i, self.record.last_time_s))
                        self._death_walls.append(time.monotonic())

    async def _wait(self, predicate, timeout_s: float, on_tick=None) -> bool:
        def pump() -> None:
            try:
                self._pump()
            except OSError as exc:  # the log could not be written (a full disk): the run fails, cleanly
                raise RuntimeFailure("write log.mcap", f"could not write {self.opts.out_dir / 'log.mcap'}: "
                                     f"{exc.strerror or exc}") from None
            if on_tick is not None:
                on_tick()
        return await pump_until(pump, predicate, timeout_s, wakeup=self._wakeup,
                                max_sleep_s=POLL_S if self._polled or len(self._inboxes) > 1 else 0.2)

    def _killed_processes(self) -> set[str]:
        """The agent processes a [[faults]] kill ended (one agent of a process of several dies alone: none)."""
        if self.plan.scenario.agents.per_process > 1:
            return set()
        return {f"agents-{i}" for i in self.killed}

    def _check_children(self) -> None:
        for name, child in self.procs.children.items():
            if not child.alive and name not in self._killed_processes():
                if name.startswith("agents-") and self._started:
                    continue  # an agent process may end on its own once stopped
                last = self.procs.tail(name, lines=1).strip()
                raise RunError(one_line(f"{name} exited with code {child.popen.returncode} before the run started"
                                        f"{': ' + last if last else ''} (see {child.log_path})"))

    # ------------------------------------------------------------------ the run
    async def run(self) -> dict:
        """The summary of a completed run; RunFailed or RunInterrupted (with the summary written) otherwise."""
        opts, plan = self.opts, self.plan
        opts.out_dir.mkdir(parents=True, exist_ok=True)
        graceful = False
        wall0 = time.monotonic()
        try:
            router = opts.router
            if opts.hosts:  # one router per host, linked to the world host's (deploy/hosts/layout.py)
                router = await self._start_host_routers(opts.hosts)
            elif router is None:
                secure = plan.scenario.security.enabled
                router = f"{'tls' if secure else 'tcp'}/127.0.0.1:{free_tcp_port()}"
                args = ["router", "--listen", router]
                if secure:  # mutual TLS, and the access control of this run's roles (transport.security)
                    args += ["--keys", plan.scenario.security.keys, "--name", "main", *_scenario_args(opts)]
                if not await until_listening(router, self.procs.spawn("router", args).popen):
                    raise RunError(f"the run's router did not listen on {router} (logs in {opts.out_dir})")
            session = SessionConfig(connect=(router,), tls=opts.tls)
            self.record.router_tls = router.startswith("tls/")
            loop = asyncio.get_running_loop()
            self.transport = Transport(session, loop, separate_liveliness=True)
            t = self.transport
            # realtime: the traffic waits in Zenoh rings until the loop's next pass (every POLL_S), so no Zenoh
            # thread runs Python per sample; lockstep runs faster than the wall clock and is woken per sample
            self._polled = plan.scenario.mode == "realtime"
            polled_keys = []  # lockstep: keys taken in whenever the loop wakes, without waking it
            if plan.scenario.world.record:  # the log wants every message (camera frames only when asked)
                keys = self.keys.recorded(cameras=plan.scenario.world.record_cameras)
            else:  # only what the summary needs: a large swarm's traffic would cost this process a core
                keys = [self.keys.world_truth(), self.keys.world_status()]
                polled_keys = [f"{self.keys.prefix}/agent/*/status"]
                if self.record.keeps_shares:  # the measurements the centralized localization is solved from
                    polled_keys += [f"{self.keys.prefix}/agent/*/share", f"{self.keys.prefix}/batch/*/share"]
                if self._polled:
                    keys, polled_keys = keys + polled_keys, []
            # lockstep: the world's truth and status wake the loop (faults are due at the truth's sim time); the
            # agents' statuses (2 Hz of sim time each: 200 per sim second at 100 agents, ten times the truths) wait
            # in a ring for the next wake-up (at most POLL_S apart) instead of each waking this process
            inbox = polled = None
            for key in keys:
                inbox = (t.poll(key, maxlen=100_000, inbox=inbox) if self._polled else
                         t.subscribe(key, maxlen=100_000, wakeup=self._wakeup, inbox=inbox))
            for key in polled_keys:
                polled = t.poll(key, maxlen=100_000, inbox=polled)
            self._inboxes = tuple(box for box in (polled, inbox) if box is not None)
            self._alive_in = t.watch_liveliness(f"{self.keys.prefix}/agent/*", maxlen=10_000, wakeup=self._wakeup)
            self._ops_start = t.publisher(self.keys.ops("start"))
            self._ops_stop = t.publisher(self.keys.ops("stop"))
            self._ops_partition = t.publisher(self.keys.ops("partition"))
            self._ops_fault = t.publisher(self.keys.ops("fault"))  # kill, freeze, restart one agent of a process
            self._ops_hide = {verb: t.publisher(self.keys.ops(verb)) for verb in ("hide", "show")}
            self._pending_faults: list = []
            self._router = router
            if plan.scenario.world.record:
                self.recorder = Recorder(opts.out_dir / "log.mcap", lockstep=plan.scenario.mode == "lockstep",
                                         scene=SceneSpec.of_plan(plan))  # + foxglove.* 3-D channels
            self._spawn_mavproxies()
            await self._start_ros_master()
            if opts.sitl is not None:  # the autopilots first: each SITL boots while the processes import
                opts.sitl.start(plan.initial_m, tuple(plan.scenario.world.origin))
            if opts.view_port is not None:
                await self._start_view(router)
            world_router, prefix = opts.world_router or router, ()
            if opts.hosts:
                world_router, prefix = self._host_endpoints[0], self._host_prefixes[0]
            self.procs.spawn("world", ["world", *_child_args(opts, world_router)], prefix=prefix)
            for group in _agent_groups(plan):
                self._spawn_agents(group)
            n = plan.scenario.agents.count
            # a loaded machine can take tens of seconds to import numpy, MuJoCo and OpenCV in every process;
            # external vehicles also connect, wait for a position estimate and take off first. The budget is for
            # progress: it restarts each time another process comes up, within READY_CAP_FACTOR x budget in all
            ready_timeout = opts.ready_timeout_s or (60.0 + 0.5 * n + (EXTERNAL_READY_S if self._external else 0.0))

            def ready_agents() -> list[int]:
                return [i for i in range(n) if i in self.alive and self.statuses.get(i) is not None
                        and self.statuses[i].state != "starting"]

            def all_ready() -> bool:
                self._check_children()
                return len(self.alive) == n and self.world_status is not None and len(ready_agents()) == n

            progress = ReadyProgress(ready_timeout, lambda: (len(self.alive), self.world_status is not None,
                                                             len(ready_agents())))
            if not await self._wait(lambda: all_ready() or progress.stalled(), progress.cap_s) or not all_ready():
                missing = sorted(set(range(n)) - set(ready_agents()))
                raise RunError(f"not every process was ready: none more came up for {progress.stalled_for_s():.0f} s"
                               f" (budget {ready_timeout:.0f} s, {progress.elapsed_s():.0f} s in all; agents "
                               f"missing: {missing[:20]}, world seen: {self.world_status is not None})")
            self.record.startup_s = time.monotonic() - wall0
            self._world_as_hardware()
            self._started = True
            await self._supervise()
            graceful = True
        except RuntimeFailure as failure:
            self.record.fail(failure.what, failure.reason, exit_code=failure.exit_code, signal=failure.signal_name)
            if failure.what == "router" and self._watch is not None:  # its loss ends every liveliness token: no deaths
                # the deaths seen before the router was last known to work (its last alive check), and not in the
                # last ROUTER_LOSS_WINDOW_S before its loss was found: a killed process still waiting for the CPU to
                # finish dying can pass an alive check after its sockets closed and every token was lost (seen beside a
                # CPU hog). A real death in that last second is not told apart from the router's loss.
                cutoff = min(self._watch.router_seen_at, time.monotonic() - ROUTER_LOSS_WINDOW_S)
                kept = [k for k, wall in enumerate(self._death_walls) if wall < cutoff]
                self.record.deaths = [self.record.deaths[k] for k in kept]
        except asyncio.CancelledError:  # SIGINT/SIGTERM: stop everything, keep what was recorded so far
            asyncio.current_task().uncancel()
            self.record.fail("interrupted", f"interrupted by {self.interrupted_by or 'a cancellation'}",
                             signal=self.interrupted_by, status="interrupted")
        finally:  # also after a RunError at start-up, which has no summary
            await self._shutdown(graceful)
        return self._write_summary()

    async def _supervise(self) -> None:
        s = self.plan.scenario
        faults = sorted(s.faults, key=lambda f: f.at_s)
        progress = RunProgress(s.duration_s, enabled=self.opts.progress)

        def started() -> bool:
            return self.world_status is not None and self.world_status.step > 0

        start = encode(OpsMsg(verb="start"))
        wall_start = time.monotonic()
        while not started():
            self._ops_start.put(start)
            if not await self._wait(started, 0.3):
                if time.monotonic() - wall_start > 20:
                    raise RunError("the world did not start stepping within 20 s of ops/start")

        sample_resources(self.procs, self.record)  # CPU from the clock's start to the end: a short run has two samples
        next_rss = [time.monotonic() + 2.0]
        self._wall_start = wall_start
        watch = self._watch = RunWatch(self.procs, self._killed_processes, own_router=self.opts.router is None,
                         stall_limit_s=WORLD_STALL_LIMIT_S + (s.world.lockstep_deadline_s if s.mode == "lockstep" else 0))

        def on_tick() -> None:
            ws = self.world_status
            watch.check(world_progress=(ws.step if ws else -1, len(self.record.times_s)),
                        world_final=ws is not None and ws.final, agents_alive=len(self.alive))
            if time.monotonic() >= next_rss[0]:
                next_rss[0] = time.monotonic() + 2.0
                sample_resources(self.procs, self.record)
            while faults and self.record.last_time_s >= faults[0].at_s:
                fault = faults.pop(0)
                self._apply_fault(fault)
            self._end_timed_faults()
            progress.update(self.record.last_time_s, lambda: self.record.last_max_error_deg)

        def finished() -> bool:  # a world that ends without its final status is a failure (RunWatch)
            ws = self.world_status
            return ws is not None and ws.final

        budget = self.opts.finish_budget_s or s.duration_s * (1.5 if s.mode == "realtime" else 30.0) + 60.0
        with progress:
            done = await self._wait(finished, budget, on_tick)
        if not done:
            raise RuntimeFailure("world stalled", f"the world did not finish within {budget:.0f} s")
        self.record.wall_s = time.monotonic() - wall_start
        sample_resources(self.procs, self.record)
        await self._stop_agents(5.0 + (LANDING_TIMEOUT_S if self._external else 0.0))  # external: they land first

    async def _stop_agents(self, timeout_s: float) -> None:
        """ops/stop, then the agents' final counters (up to timeout_s); who holds a liveliness token is alive at the end."""
        self._stopping = True
        self._ops_stop.put(encode(OpsMsg(verb="stop")))
        live = (set(range(self.plan.scenario.agents.count)) - self.killed) & self.alive
        self._alive_at_end = sorted(live)

        def finals() -> bool:
            return all(self.statuses.get(i) is not None and self.statuses[i].final for i in live)

        await self._wait(finals, timeout_s)

    def _write_summary(self) -> dict:
        """summary.json (and resources, plots) from what was recorded; raises RunFailed/RunInterrupted after writing."""
        record, out = self.record, self.opts.out_dir
        record.statuses = dict(self.statuses)
        record.world_status = self.world_status
        record.killed = set(self.killed)
        if self._alive_at_end is None:
            self._alive_at_end = sorted((set(range(self.plan.scenario.agents.count)) - self.killed) & self.alive)
        record.alive_at_end = self._alive_at_end
        if not record.wall_s and getattr(self, "_wall_start", None) is not None:
            record.wall_s = time.monotonic() - self._wall_start
        summary = write_outputs(record, out)
        raise_unless_completed(record, summary, out)
        return summary

    async def _start_ros_master(self) -> None:
        """world.serve = ros with [ros] master = auto: a rosmaster of the run's own (its URI reaches every child as
        --set ros.master, and ros_master.txt in the run folder says it to tools such as rostopic and rosbag)."""
        s = self.plan.scenario
        if s.world.serve != "ros" or s.ros.master != "auto":
            return
        uri = await start_master(self.procs)
        self.opts.overrides = {**self.opts.overrides, "ros.master": uri}
        (self.opts.out_dir / "ros_master.txt").write_text(uri + "\n")

    def _spawn_mavproxies(self) -> None:
        """A real MAVProxy router between the simulated autopilot and the agent, for agents.mavproxy."""
        mav = self.plan.scenario.agents
        if mav.link != "mavlink":
            return
        for i in mav.mavproxy:
            self.procs.spawn(f"mavproxy-{i}", [
                f"--master=udpin:127.0.0.1:{mav.mavlink_port_base + 100 + i}",
                f"--out=udpout:127.0.0.1:{mav.mavlink_port_base + i}", "--daemon", "--non-interactive",
                "--no-state", "--default-modules=", "--streamrate=-1"], module="MAVProxy.mavproxy", in_log_dir=True)

    def _apply_fault(self, fault) -> None:
        """Process faults by signal (on one agent of a process of several: by `ops/fault`), partitions by
        `ops/partition`; each one noted in the summary."""
        name = f"agents-{fault.agent}"
        now = self.record.last_time_s
        if fault.kind in ("kill", "freeze", "restart") and self.plan.scenario.agents.per_process > 1:
            self._ops_fault.put(encode(OpsMsg(verb=fault.kind, agents=[fault.agent])))
            if fault.kind == "freeze":
                self._pending_faults.append((now + fault.for_s, "thaw", fault))
            elif fault.kind == "kill":
                self.killed.add(fault.agent)
                self.record.killed.add(fault.agent)
            else:
                self.killed.discard(fault.agent)
                self.record.killed.discard(fault.agent)
        elif fault.kind == "kill":
            self.procs.kill(name)
            self.killed.add(fault.agent)
            self.record.killed.add(fault.agent)
        elif fault.kind == "freeze":
            self.procs.children[name].popen.send_signal(signal.SIGSTOP)
            self._pending_faults.append((now + fault.for_s, "thaw", fault))
        elif fault.kind == "restart":
            self.procs.kill(name)  # no-op when it is already dead
            self._spawn_agents([fault.agent])
            self.killed.discard(fault.agent)
            self.record.killed.discard(fault.agent)
        elif fault.kind == "partition":
            self._ops_partition.put(encode(OpsMsg(verb="partition", groups=fault.groups)))
            self._pending_faults.append((now + fault.for_s, "heal", fault))
        elif fault.kind == "hide":
            self._ops_hide["hide"].put(encode(OpsMsg(verb="hide", agents=[fault.agent])))
            self._pending_faults.append((now + fault.for_s, "show", fault))
        elif fault.kind == "link_down":
            at_s = now + self._set_link(fault.host, up=False)
            self._pending_faults.append((at_s + fault.for_s, "link_up", fault))
            self.record.faults_applied.append({"at_s": at_s, "kind": fault.kind, "host": fault.host,
                                               "for_s": fault.for_s, "ordered_at_s": now,
                                               "agents": list(self.opts.hosts[self._host_index(fault.host)].agents)})
            return
        self.record.faults_applied.append({"at_s": now, "kind": fault.kind, "agent": fault.agent,
                                           "for_s": fault.for_s, "groups": fault.groups})

    def _set_link(self, host: str, up: bool) -> float:
        """Host `host`'s interface up or down; the seconds `ip` took (a busy machine's `ip` can take a good part of a
        second: the cut begins when it returns, and realtime sim time went on meanwhile)."""
        t0 = time.monotonic()
        self.opts.network.set_link(self._host_index(host), up=up)
        return time.monotonic() - t0

    def _host_index(self, name: str) -> int:
        return next(k for k, h in enumerate(self.opts.hosts) if h.name == name)

    def _end_timed_faults(self) -> None:
        due = [f for f in self._pending_faults if self.record.last_time_s >= f[0]]
        for item in due:
            self._pending_faults.remove(item)
            _, action, fault = item
            if action == "thaw" and self.plan.scenario.agents.per_process > 1:
                self._ops_fault.put(encode(OpsMsg(verb="thaw", agents=[fault.agent])))
            elif action == "thaw":
                child = self.procs.children.get(f"agents-{fault.agent}")
                if child is not None and child.alive:
                    child.popen.send_signal(signal.SIGCONT)
            elif action == "show":
                self._ops_hide["show"].put(encode(OpsMsg(verb="show", agents=[fault.agent])))
            elif action == "link_up":
                ordered_s = self.record.last_time_s
                at_s = ordered_s + self._set_link(fault.host, up=True)
                self.record.faults_applied.append({"at_s": at_s, "kind": action, "host": fault.host,
                                                   "ordered_at_s": ordered_s})
                continue
            else:
                self._ops_partition.put(encode(OpsMsg(verb="partition", groups=[])))
            self.record.faults_applied.append({"at_s": self.record.last_time_s, "kind": action, "agent": fault.agent})

    async def _shutdown(self, graceful: bool) -> None:
        """Stop and reap every process; each step runs even when an earlier one raised (a full disk, a dead router),
        and a step that fails is noted as the run's failure (a write that failed is named)."""
        transport = getattr(self, "transport", None)
        self._stopping = True  # from here on, processes end because the run does
        router = self.procs.children.get("router")
        router_up = transport is not None and (router is None or router.alive)

        async def final_counters() -> None:  # a run cut short: what the agents counted so far, if they can answer
            if not graceful and self._started and router_up:
                await self._stop_agents(1.0)

        steps = [("collect the agents' final counters", final_counters),
                 ("send ops/stop", lambda: transport is not None and self._ops_stop.put(encode(OpsMsg(verb="stop")))),
                 ("resume frozen processes", self._resume_children),
                 ("stop the processes", lambda: self._end_children(graceful)),
                 ("stop the SITL instances", self._stop_sitl),
                 ("write log.mcap", self._close_recorder),
                 ("close the session", lambda: transport is not None and transport.close()),
                 ("stop the router", self.procs.close)]
        for name, step in steps:
            try:
                result = step()
                if asyncio.iscoroutine(result):
                    await result
            except RuntimeFailure as failure:
                self.record.fail(failure.what, failure.reason)
            except Exception as exc:  # noqa: BLE001 - the remaining steps must still run
                if isinstance(exc, OSError) and name.startswith("write"):
                    self.record.fail(name, f"could not {name}: {exc.strerror or exc}")
                else:
                    self.record.fail(f"shutdown: {name}", f"{name} failed: {exc!r}")

    async def _start_view(self, router: str) -> None:
        """The `view` process (deploy/view/feed.py): a Rerun viewer on 127.0.0.1 fed the run's traffic; its URL is
        printed once the web viewer listens."""
        from deploy.view.server import viewer_url
        grpc_port, web_port = free_tcp_port(other_than=(self.opts.view_port,)), self.opts.view_port
        child = self.procs.spawn("view", ["live-view", *_child_args(self.opts, router), "--out",
                                          str(self.opts.out_dir.resolve()), "--web-port", str(web_port),
                                          "--grpc-port", str(grpc_port)])
        for port in (grpc_port, web_port):
            if not await until_listening(f"tcp/127.0.0.1:{port}", child.popen):
                raise RunError(one_line(f"the view did not start: {self.procs.tail('view', lines=1).strip()} "
                                        f"(see {child.log_path})"))
        print(f"view: {viewer_url(web_port, grpc_port)}", flush=True)

    def _spawn_agents(self, group: list[int]) -> None:
        """The process of these agents, a client of its host's router (of the run's, without --hosts)."""
        ids, router, prefix = ",".join(map(str, group)), self._router, ()
        if self.opts.hosts:
            k = next(k for k, h in enumerate(self.opts.hosts) if group[0] in h.agents)
            router, prefix = self._host_endpoints[k], self._host_prefixes[k]
        router = self.opts.extra_agent_routers.get(group[0], router)
        self.procs.spawn(f"agents-{group[0]}", _agent_args(self.opts, ids, router), prefix=prefix)

    async def _start_host_routers(self, hosts: list) -> str:
        """Host k's router listens on its own address (and its loopback under --netns); the others link to the
        first (the world's) host's. Returns the endpoint this supervisor connects to (the first host's)."""
        opts, scenario = self.opts, self.plan.scenario
        scheme = "tls" if scenario.security.enabled else "tcp"
        netns = hosts[0].netns is not None
        port = free_tcp_port()
        self._host_endpoints, self._host_prefixes = [], []
        first = None
        for k, host in enumerate(hosts):
            host_port = port if netns else (port if k == 0 else free_tcp_port())
            public = f"{scheme}/{host.address}:{host_port}"  # what other hosts (and the supervisor) reach
            local = f"{scheme}/127.0.0.1:{host_port}"        # what this host's own processes connect to
            listen = [public] + ([local] if netns else [])
            args = ["router", *[a for e in listen for a in ("--listen", e)]]
            if first is not None:
                args += ["--connect", first]
            if scenario.security.enabled:
                args += ["--keys", scenario.security.keys, "--name", host.name, *_scenario_args(opts)]
            prefix = ("ip", "netns", "exec", host.netns) if netns else ()
            child = self.procs.spawn("router" if k == 0 else f"router-{host.name}", args, prefix=prefix)
            if not await until_listening(public, child.popen):
                raise RunError(f"host {host.name}'s router did not listen on {public} (logs in {opts.out_dir})")
            first = first or public
            self._host_endpoints.append(local)
            self._host_prefixes.append(prefix)
        return first

    def _resume_children(self) -> None:
        for child in self.procs.children.values():  # a frozen process cannot shut down
            if child.alive:
                child.popen.send_signal(signal.SIGCONT)

    async def _end_children(self, graceful: bool) -> None:
        """Everything but the router: a completed run's processes get 5 s to end after ops/stop, a failed or
        interrupted run's are sent SIGTERM at once; SIGKILL after the grace period."""
        names = [n for n in self.procs.children if not n.startswith("router")]  # routers go last
        if graceful:
            await asyncio.to_thread(self.procs.wait_all, names, 5.0)
        await asyncio.to_thread(self.procs.terminate, names, 3.0 if graceful else 2.0)

    def _stop_sitl(self) -> None:
        if self.opts.sitl is not None:
            self.opts.sitl.stop(self.opts.out_dir / "logs")

    def _close_recorder(self) -> None:
        if self.recorder is None:
            return
        try:
            if getattr(self, "transport", None) is not None:
                self._pump()  # what arrived since the last pass
        finally:
            self.recorder.close()


def run_scenario(plan: RunPlan, opts: RunOptions) -> dict:
    """Blocking entry point: run the scenario, return the summary dict of a completed run. RunFailed when the runtime
    failed; SIGTERM/SIGINT reap the children and raise RunInterrupted (both after writing summary.json)."""
    async def main() -> dict:
        task, supervisor = asyncio.current_task(), Supervisor(plan, opts)
        loop = asyncio.get_running_loop()

        def interrupt(sig: signal.Signals) -> None:  # once: a second Ctrl-C must not cut the shutdown short
            if supervisor.interrupted_by is None:
                supervisor.interrupted_by = sig.name
                task.cancel()

        for sig in STOP_SIGNALS:
            try:
                loop.add_signal_handler(sig, interrupt, sig)
            except (NotImplementedError, RuntimeError, ValueError):  # not the main thread: the caller stops us
                pass
        return await supervisor.run()

    return asyncio.run(main())


__all__ = ["RunError", "RunFailed", "RunInterrupted", "RunOptions", "Supervisor", "run_scenario"]
