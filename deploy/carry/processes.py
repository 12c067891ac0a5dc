"""The carrying run as real processes over Zenoh: each process's role, the supervising run, and `zenflock push`."""

from __future__ import annotations

import asyncio
import json
import math
import time
from pathlib import Path

import numpy as np

from agent.carry_agent import run_carry_agent
from control.carry_velocity import Phase
from deploy.carry.brain import run_brain
from deploy.carry.metrics import add_leg, empty_metrics, leg_metrics
from deploy.carry.plots import write_carry_plots
from deploy.carry.scenario import (OBJECT_HEIGHT_M, SCENARIO_DIR, CarryScenario, load_carry_scenario,
                                   scenario_legs, world_params)
from deploy.run.processes import Child, ProcessGroup, free_tcp_port, until_listening
from deploy.reproductions.result_json import json_safe
from deploy.user_errors import RunError
from sim.carry_world import CarryWorld
from sim.carry_world_process import serve_carry_world
from transport.carry_messages import CarryStateMsg, CutMsg, PushMsg
from transport.keys import Keys
from transport.messages import Counters, decode_counted, encode
from transport.process_start import on_stop_signals
from transport.session import SessionConfig, Transport

ROUTER = "router"
ROLES = ("brain", "agent0", "agent1", "agent2", "world")  # spawn order: the world last, after its listeners
VIEW = "view"  # --view: fed every leg, it ends after the last one
SUPERVISOR = "supervisor"  # this process: it reads world states to time the push and the cut
WIRE_COUNTERS = ("decode_errors", "rejected")  # malformed payloads each process counted and dropped


async def run_role(role: str, s: CarryScenario, endpoint: str, keys: Keys, out: Path, orientation: str | None,
                   duration_s: float) -> None:
    """One process of a multi-process leg: 'world', 'brain' or 'agent<i>' (`zenflock carry-role`)."""
    with Transport(SessionConfig(connect=(endpoint,))) as t:
        t.liveliness_token(keys.agent_alive(role))
        if role == "world":
            await asyncio.sleep(1.0)  # let the brain and agents subscribe before step 0
            log = await serve_carry_world(t, keys, CarryWorld(world_params(s)))
            counts = {k: int(log.pop(k)) for k in WIRE_COUNTERS}
            np.savez_compressed(out / f"world_{orientation}.npz", **log)
        else:
            if role == "brain":
                counters = await run_brain(t, s, keys, out, orientation, duration_s)
            else:
                counters = await run_carry_agent(t, int(role.removeprefix("agent")), keys)
            counts = {k: getattr(counters, k) for k in WIRE_COUNTERS}
        _wire_path(out, role, orientation).write_text(json.dumps(counts) + "\n")


def _wire_path(out: Path, role: str, orientation: str | None) -> Path:
    """Where a role writes how many payloads it dropped as malformed in one leg."""
    return Path(out) / f"wire_{role}_{orientation}.json"


def wire_counts(out: Path, orientations, roles=ROLES) -> dict:
    """{role: {decode_errors, rejected}} summed over the legs, from the roles' wire_*.json; None for a role that
    did not report every leg (it was stopped before it could)."""
    totals: dict = {role: dict.fromkeys(WIRE_COUNTERS, 0) for role in roles}
    for orientation in orientations:
        for role in roles:
            path = _wire_path(out, role, orientation)
            if not path.exists():
                totals[role] = None
            elif totals[role] is not None:
                counts = json.loads(path.read_text())
                for k in WIRE_COUNTERS:
                    totals[role][k] += int(counts[k])
    return totals


def merge_logs(world: dict, brain: dict, object_height_m: float) -> dict:
    """Per-step world truth and brain log -> the arrays run_leg returns (10 Hz rows plus per-step fine_*)."""
    steps = np.intersect1d(world["step"], brain["step"])
    w = {k: v[np.searchsorted(world["step"], steps)] for k, v in world.items()}
    b = {k: v[np.searchsorted(brain["step"], steps)] for k, v in brain.items()}
    tr = b["phase"] == Phase.CARRY.value
    arrays = {k: b[k][::10] for k in ("t", "phase", "pose_f", "ref", "delta", "delta_d", "stopped")}
    arrays.update({k: w[k][::10] for k in ("obj", "rpy", "bases", "speed")})
    arrays["grip"] = w["dropped"][::10]
    arrays.update(fine_t=b["t"][tr], fine_stopped=b["stopped"][tr], fine_speed=w["speed"][tr])
    arrays.update(dropped=bool(w["dropped"].any()), object_height_m=object_height_m, sim_s=0.0, wall_s=1.0,
                  setup_s=float(steps[np.argmax(tr)] * 0.01) if tr.any() else None)
    return arrays


def _leg_running(roles: list[Child], router: Child) -> bool:
    """True while the router lives and some role runs, none of them having failed."""
    return router.alive and any(c.alive for c in roles) and not any(c.popen.returncode for c in roles)


async def _inject_faults(scenario: CarryScenario, endpoint: str, keys: Keys, roles: list[Child], router: Child,
                         counters: Counters | None = None) -> None:
    """While the leg runs: the scenario's push (ops/push) and data cut (ops/cut) at their carrying times.

    Malformed world states are counted in counters (decode_errors, rejected) and dropped.
    """
    counters = Counters() if counters is None else counters
    with Transport(SessionConfig(connect=(endpoint,))) as t:
        state_in = t.subscribe(keys.carry_state(), maxlen=4)
        pushed = cut = False
        while _leg_running(roles, router):
            for item in await state_in.wait(0.5):
                state = decode_counted(item.payload, CarryStateMsg, counters)
                tt = None if state is None else state.carry_time_s
                if tt is None:
                    continue
                if scenario.push and not pushed and tt >= scenario.push.at_s:
                    p = scenario.push
                    t.put(keys.ops("push"), encode(PushMsg(dx_m=p.dx_m, dy_m=p.dy_m, hold_s=p.hold_s)))
                    pushed = True
                if scenario.data_cut and not cut and tt >= scenario.data_cut.at_s:
                    c = scenario.data_cut
                    t.put(keys.ops("cut"), encode(CutMsg(base=c.base, duration_s=c.duration_s)))
                    cut = True


def _role_args(role: str, source: str, out_dir: Path, endpoint: str, keys: Keys, orientation: str | None,
               duration_s: float) -> list[str]:
    """`zenflock carry-role ...`: the command line of one role of one leg."""
    leg = [] if orientation is None else ["--orientation", orientation]
    return ["carry-role", role, source, "--out", str(out_dir), "--router", endpoint, "--swarm", keys.swarm, *leg,
            "--duration", str(duration_s)]


async def _run_leg(group: ProcessGroup, scenario: CarryScenario, source: str, out_dir: Path, endpoint: str,
                   keys: Keys, orientation: str | None, duration_s: float, timeout_s: float,
                   counters: Counters) -> None:
    """Spawn the leg's roles (each logging to out_dir/<role>_<leg>.log), time its faults, reap them; RunError
    naming the processes that failed or the bound that passed."""
    names = {role: f"{role}_{orientation}" for role in ROLES}
    for role in ROLES:  # a role that dies before writing its counts must not report an earlier run's
        _wire_path(out_dir, role, orientation).unlink(missing_ok=True)
        group.spawn(names[role], _role_args(role, source, out_dir, endpoint, keys, orientation, duration_s))
    roles = [group.children[name] for name in names.values()]
    router = group.children[ROUTER]
    try:
        await asyncio.wait_for(_inject_faults(scenario, endpoint, keys, roles, router, counters), timeout_s)
    except TimeoutError:
        raise RunError(f"carry leg {orientation} did not finish within {timeout_s:.0f} s (logs in {out_dir})") \
            from None
    finally:
        failed = [role for role, name in names.items() if group.children[name].popen.returncode not in (0, None)]
        failed += [] if router.alive else [ROUTER]
        group.terminate(list(names.values()), grace_s=10.0)
    if failed:
        raise RunError(f"carry processes failed: {failed} (logs in {out_dir})")


async def _start_view(group: ProcessGroup, source: str, out_dir: Path, endpoint: str, keys: Keys,
                      web_port: int) -> None:
    """--view: the `view` process (deploy/view/carry_feed.py) serving a Rerun viewer on 127.0.0.1; its URL is printed
    once the viewer listens."""
    from deploy.view.server import viewer_url
    grpc_port = free_tcp_port(other_than=(web_port,))
    child = group.spawn(VIEW, ["carry-view", source, "--out", str(out_dir.resolve()), "--router", endpoint,
                               "--swarm", keys.swarm, "--web-port", str(web_port), "--grpc-port", str(grpc_port)])
    for port in (grpc_port, web_port):
        if not await until_listening(f"tcp/127.0.0.1:{port}", child.popen):
            raise RunError(f"the view did not start: {group.tail(VIEW, lines=1).strip()} (see {child.log_path})")
    print(f"view: {viewer_url(web_port, grpc_port)}", flush=True)


def run_carry_processes(name: str, out_dir: Path, duration_s: float | None = None, timeout_s: float = 900.0,
                        swarm: str = "carry", endpoint: str | None = None, view_port: int | None = None) -> dict:
    """As run_carry, but every robot, the world and the brain are processes talking over a Zenoh router.

    This process (the supervisor) spawns the router (on endpoint, default a free loopback port), then world, brain
    and agent0..2 per leg through one deploy.run.processes.ProcessGroup (logs in out_dir), injects the scenario's push
    (ops/push) and data cut (ops/cut) at their carrying times, then merges the logs. Every child is reaped, also on
    failure, SIGTERM or SIGINT. With `view_port`, a `view` process serves a live 3-D view on 127.0.0.1:view_port
    over every leg and writes out_dir/run.rrd. Raises RunError naming the processes that failed, ValueError for a bad
    swarm name.
    """
    scenario = load_carry_scenario(name)
    keys = Keys(swarm)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    endpoint = endpoint or f"tcp/127.0.0.1:{free_tcp_port()}"  # a fixed one lets `zenflock push` reach the run
    duration = scenario.duration_s if duration_s is None else duration_s
    source = name if Path(name).suffix else str(SCENARIO_DIR / f"{name}.toml")
    metrics = empty_metrics()
    supervisor = Counters()
    legs = scenario_legs(scenario)

    async def supervise() -> None:
        on_stop_signals(asyncio.current_task().cancel)
        group = ProcessGroup(out_dir)
        try:
            router = group.spawn(ROUTER, ["router", "--listen", endpoint])
            if not await until_listening(endpoint, router.popen):
                raise RunError(f"the carry run's router did not listen on {endpoint} (logs in {out_dir})")
            if view_port is not None:
                await _start_view(group, source, out_dir, endpoint, keys, view_port)
            for orientation in legs:
                wall0 = time.perf_counter()
                await _run_leg(group, scenario, source, out_dir, endpoint, keys, orientation, duration, timeout_s,
                               supervisor)
                arrays = merge_logs(dict(np.load(out_dir / f"world_{orientation}.npz")),
                                    dict(np.load(out_dir / f"brain_{orientation}.npz")), OBJECT_HEIGHT_M)
                arrays["wall_s"] = time.perf_counter() - wall0
                arrays["sim_s"] = float(arrays["t"][-1]) + (arrays["setup_s"] or 0.0)
                suffix = add_leg(metrics, leg_metrics(scenario, arrays), orientation)
                write_carry_plots(out_dir, scenario, arrays, suffix)
            group.terminate([VIEW], grace_s=10.0)  # SIGTERM: it takes in what is left and closes run.rrd
        except asyncio.CancelledError:
            raise RunError(f"interrupted: every process of the carry run was stopped (logs in {out_dir})") from None
        finally:
            group.close()

    asyncio.run(supervise())
    wire = wire_counts(out_dir, legs)
    wire[SUPERVISOR] = {k: getattr(supervisor, k) for k in WIRE_COUNTERS}
    metrics.update({k: sum(counts[k] for counts in wire.values() if counts) for k in WIRE_COUNTERS})
    result = json_safe({"name": scenario.name, "description": scenario.description, "metrics": metrics,
                        "wire": wire,
                        "notes": "processes: Zenoh router, world (MuJoCo, lockstep), brain, agent0..2; metrics "
                                 "decode_errors and rejected: malformed payloads dropped (per process in wire)",
                        "plots": sorted(p.name for p in out_dir.glob("*.png"))})
    (out_dir / "result.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def publish_push(dx_m: float, dy_m: float = 0.0, hold_s: float = 10.0, *, endpoint: str = "tcp/127.0.0.1:7447",
                 swarm: str = "carry", tls=None) -> None:
    """`zenflock push --dx 0.05 --dy 0`: one PushMsg on zf/<swarm>/ops/push through the router at endpoint (with
    `tls`, the operator's transport.security.TlsIdentity, through a secure router)."""
    keys = Keys(swarm)
    if not (math.isfinite(dx_m) and math.isfinite(dy_m) and hold_s > 0):
        raise ValueError(f"push needs finite dx, dy and hold_s > 0: got {dx_m}, {dy_m}, {hold_s}")

    async def send() -> None:
        with Transport(SessionConfig(connect=(endpoint,), tls=tls)) as t:
            await asyncio.sleep(0.3)  # let the session reach the router
            t.put(keys.ops("push"), encode(PushMsg(dx_m=dx_m, dy_m=dy_m, hold_s=hold_s)))
            await asyncio.sleep(0.2)

    asyncio.run(send())
