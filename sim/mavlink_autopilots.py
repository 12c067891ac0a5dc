"""Simulated autopilots as a process: MuJoCo quadrotors on the ground, each behind a MAVLink endpoint, in real time.

A stand-in for a SITL swarm (`world.vehicles = "external"` with `agents.mavlink_urls`) where no firmware is built:
`python -m sim.mavlink_autopilots --url tcpin:127.0.0.1:5760 --at 0,0 --url tcpin:127.0.0.1:5770 --at 5,1`. Each
vehicle starts landed at its ground point (x, y in the swarm frame, ENU m); its HOME_POSITION is that point on the
default geodetic origin (ArduPilot SITL's CMAC, as `world.origin`). Prints one line "ready" once every endpoint serves.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from typing import Sequence

import numpy as np

from sim.mavlink_endpoint import MavlinkEndpoint
from sim.physics import PhysicsWorld
from sim.world_config import marker_colour
from sim.world_spec import VehicleSpec, WorldSpec

POLL_S = 0.005  # every endpoint polled this often (wall s); physics advanced to the wall clock before each poll
TRACE_EVERY_S = 0.1
# the least rate a scenario allows (world.physics_hz): 3 landed quadrotors cost 0.07 CPU s per s here, 0.2 at 500 Hz
# (measured), and a stand-in for firmware must keep wall time on a busy machine
PHYSICS_HZ = 200.0
MAX_BEHIND_S = 0.25  # a stall (a busy machine) moves the schedule on instead of bursting through the lost time


def serve_autopilots(urls: Sequence[str], ground_xy_m: Sequence[tuple[float, float]], autopilot: str = "ardupilot",
                     *, duration_s: float = 600.0, stop: threading.Event | None = None, on_ready=None,
                     trace: list | None = None) -> None:
    """Step the quadrotors in real time and serve each over its URL until duration_s (wall) or `stop` is set; with
    `trace`, append (sim time s, positions (n, 3) m) to it every TRACE_EVERY_S."""
    if len(urls) != len(ground_xy_m) or not urls:
        raise ValueError(f"one ground point per URL: got {len(urls)} URLs, {len(ground_xy_m)} points")
    n = len(urls)
    spec = WorldSpec(vehicles=tuple(VehicleSpec(i, "quadrotor", (float(x), float(y), 0.0), marker_colour(i, n))
                                    for i, (x, y) in enumerate(ground_xy_m)), physics_hz=PHYSICS_HZ)
    world = PhysicsWorld(spec)
    endpoints = []
    try:
        endpoints = [MavlinkEndpoint(world, i, url, autopilot) for i, url in enumerate(urls)]
        if on_ready is not None:
            on_ready()
        stop = stop or threading.Event()
        wall0 = time.monotonic()  # sim time follows wall time since wall0, as an autopilot's clock does
        next_trace_s = 0.0
        while not stop.is_set() and time.monotonic() - wall0 < duration_s:
            behind_s = (time.monotonic() - wall0) - world.time_s
            if behind_s > MAX_BEHIND_S:  # starved of CPU: the schedule moves on instead of bursting through
                wall0 += behind_s - MAX_BEHIND_S
                behind_s = MAX_BEHIND_S
            steps = int(behind_s / world.timestep_s)
            if steps > 0:  # physics is cheap: a slow poll is caught up in one call, so heartbeats keep wall time
                world.step(steps * world.timestep_s)
            for endpoint in endpoints:
                endpoint.poll(world.time_s)
            if trace is not None and world.time_s >= next_trace_s:
                trace.append((world.time_s, world.positions_m().copy()))
                next_trace_s = world.time_s + TRACE_EVERY_S
            stop.wait(POLL_S)
    finally:
        for endpoint in endpoints:
            endpoint.close()
        world.close()


def _ground_point(text: str) -> tuple[float, float]:
    x, y = (float(v) for v in text.split(","))
    return x, y


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m sim.mavlink_autopilots", description=__doc__.splitlines()[0])
    parser.add_argument("--url", action="append", required=True, help="an endpoint URL (tcpin:..., udpout:...)")
    parser.add_argument("--at", action="append", required=True, type=_ground_point, help="its ground point x,y (m)")
    parser.add_argument("--autopilot", default="ardupilot", choices=("ardupilot", "px4"))
    parser.add_argument("--duration", type=float, default=600.0, help="serve this long at most (wall s)")
    parser.add_argument("--trace", help="on exit, write the vehicles' true positions here (.npz: time_s, "
                                        "positions_m, every 0.1 s)")
    args = parser.parse_args(argv)
    trace: list | None = [] if args.trace else None
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    try:
        serve_autopilots(args.url, args.at, args.autopilot, duration_s=args.duration, stop=stop,
                         on_ready=lambda: print("ready", flush=True), trace=trace)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    if trace:
        np.savez(args.trace, time_s=np.array([t for t, _ in trace]), positions_m=np.array([p for _, p in trace]))


if __name__ == "__main__":
    main()
