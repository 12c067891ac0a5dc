"""The carrying run as real processes over Zenoh: each process's role, the supervising run, and `zenflock push`."""

from __future__ import annotations

import asyncio
import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from agent.carry_agent import run_carry_agent
from control.carry_velocity import Phase
from deploy.carry_brain import run_brain
from deploy.carry_metrics import add_leg, empty_metrics, leg_metrics
from deploy.carry_plots import write_carry_plots
from deploy.carry_scenario import (OBJECT_HEIGHT_M, SCENARIO_DIR, CarryScenario, load_carry_scenario,
                                   scenario_legs, world_params)
from deploy.processes import child_env, free_tcp_port
from deploy.reproduce import json_safe
from sim.carry_world import CarryWorld
from sim.carry_world_process import serve_carry_world
from transport.carry_messages import CarryStateMsg, CutMsg, PushMsg
from transport.keys import Keys
from transport.messages import Counters, decode_counted, encode
from transport.router import serve_router
from transport.session import SessionConfig, Transport

ROLES = ("brain", "agent0", "agent1", "agent2", "world")  # spawn order: the world last, after its listeners
SUPERVISOR = "supervisor"  # this process: it reads world states to time the push and the cut
WIRE_COUNTERS = ("decode_errors", "rejected")  # malformed payloads each process counted and dropped


async def run_role(role: str, s: CarryScenario, endpoint: str, keys: Keys, out: Path, orientation: str | None,
                   duration_s: float) -> None:
    """One process of a multi-process leg: 'world', 'brain' or 'agent<i>'."""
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


async def _inject_faults(scenario: CarryScenario, endpoint: str, keys: Keys, children: list,
                         counters: Counters | None = None) -> None:
    """While every child lives: the scenario's push (ops/push) and data cut (ops/cut) at their carrying times.

    Malformed world states are counted in counters (decode_errors, rejected) and dropped.
    """
    counters = Counters() if counters is None else counters
    with Transport(SessionConfig(connect=(endpoint,))) as t:
        state_in = t.subscribe(keys.carry_state(), maxlen=4)
        pushed = cut = False
        while any(c.poll() is None for c in children) and not any(c.returncode for c in children):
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


def _spawn_leg(source: str, out_dir: Path, endpoint: str, keys: Keys, orientation: str | None,
               duration: float) -> list[subprocess.Popen]:
    """The leg's processes (`python -m deploy.carry_run ... --role R`), each logging to out_dir/R_<leg>.log."""
    children = []
    for role in ROLES:
        log = open(out_dir / f"{role}_{orientation}.log", "wb")
        children.append(subprocess.Popen(
            [sys.executable, "-m", "deploy.carry_run", source, "--out", str(out_dir), "--role", role,
             "--endpoint", endpoint, "--swarm", keys.swarm, "--orientation", str(orientation),
             "--duration", str(duration)], stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            env=child_env(), cwd=os.getcwd()))
        log.close()
    return children


def _stop(children: list[subprocess.Popen]) -> None:
    for c in children:
        if c.poll() is None:
            c.terminate()
            try:
                c.wait(10)
            except subprocess.TimeoutExpired:
                c.kill()
                c.wait()


def run_carry_processes(name: str, out_dir: Path, duration_s: float | None = None, timeout_s: float = 900.0,
                            swarm: str = "carry", endpoint: str | None = None) -> dict:
    """As run_carry, but every robot, the world and the brain are processes talking over a Zenoh router.

    The supervisor (this process) hosts the router (on endpoint, default a free loopback port), spawns world, brain
    and agent0..2 per leg, injects the scenario's push (ops/push) and data cut (ops/cut) at their carrying times,
    then merges the logs. Raises RuntimeError naming the processes that failed (their logs are in out_dir).
    """
    scenario = load_carry_scenario(name)
    keys = Keys(swarm)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    endpoint = endpoint or f"tcp/127.0.0.1:{free_tcp_port()}"  # a fixed one lets `zenflock push` reach the run
    ready, stop = threading.Event(), threading.Event()
    router = threading.Thread(target=serve_router, args=([endpoint],), kwargs={"ready": ready, "stop": stop},
                              daemon=True)
    router.start()
    ready.wait(10.0)
    duration = scenario.duration_s if duration_s is None else duration_s
    metrics = empty_metrics()
    source = name if Path(name).suffix else str(SCENARIO_DIR / f"{name}.toml")
    supervisor = Counters()
    legs = scenario_legs(scenario)
    try:
        for orientation in legs:
            wall0 = time.perf_counter()
            for role in ROLES:  # a role that dies before writing its counts must not report an earlier run's
                _wire_path(out_dir, role, orientation).unlink(missing_ok=True)
            children = _spawn_leg(source, out_dir, endpoint, keys, orientation, duration)
            try:
                asyncio.run(asyncio.wait_for(_inject_faults(scenario, endpoint, keys, children, supervisor),
                                             timeout_s))
            finally:
                _stop(children)
            failed = [c.args[c.args.index("--role") + 1] for c in children if c.returncode not in (0, None)]
            if failed:
                raise RuntimeError(f"carry processes failed: {failed} (logs in {out_dir})")
            arrays = merge_logs(dict(np.load(out_dir / f"world_{orientation}.npz")),
                                dict(np.load(out_dir / f"brain_{orientation}.npz")), OBJECT_HEIGHT_M)
            arrays["wall_s"] = time.perf_counter() - wall0
            arrays["sim_s"] = float(arrays["t"][-1]) + (arrays["setup_s"] or 0.0)
            suffix = add_leg(metrics, leg_metrics(scenario, arrays), orientation)
            write_carry_plots(out_dir, scenario, arrays, suffix)
    finally:
        stop.set()
        router.join(10.0)  # the router closes its session before the interpreter exits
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
                 swarm: str = "carry") -> None:
    """`zenflock push --dx 0.05 --dy 0`: one PushMsg on zf/<swarm>/ops/push through the router at endpoint."""
    keys = Keys(swarm)
    if not (math.isfinite(dx_m) and math.isfinite(dy_m) and hold_s > 0):
        raise ValueError(f"push needs finite dx, dy and hold_s > 0: got {dx_m}, {dy_m}, {hold_s}")

    async def send() -> None:
        with Transport(SessionConfig(connect=(endpoint,))) as t:
            await asyncio.sleep(0.3)  # let the session reach the router
            t.put(keys.ops("push"), encode(PushMsg(dx_m=dx_m, dy_m=dy_m, hold_s=hold_s)))
            await asyncio.sleep(0.2)

    asyncio.run(send())
