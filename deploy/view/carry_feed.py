"""The `view` process of a carrying run (`zenflock carry NAME --view`): the run's world states, the operator's pushes
and the data cuts into deploy/view/carry_live_view.py, served by deploy/view/server.py; it writes run.rrd (the carrying run
records no log.mcap: `zenflock view` replays that recording)."""

from __future__ import annotations

import asyncio
import os
from pathlib import Path

from deploy.view.feed import POLL_S, RRD_NAME, VIEW_NICE, start_viewer_server
from deploy.view.server import grpc_url
from transport.carry_messages import CarryStateMsg, CutMsg, PushMsg
from transport.messages import DecodeError, RejectedMessage, decode


class CarryFeed:
    """Hands a carrying run's traffic to a CarryView, decoded; a world clock that starts again is the next leg."""

    def __init__(self, view, keys, legs: list, reference_of) -> None:
        self.view, self.keys, self.legs, self.reference_of = view, keys, list(legs), reference_of
        self.leg_index = -1
        self._last_s = -1.0

    def take(self, key: str, payload: bytes) -> None:
        try:
            if key == self.keys.carry_state():
                state = decode(payload, CarryStateMsg)
                if self.leg_index < 0 or (state.time_s < self._last_s and self.leg_index + 1 < len(self.legs)):
                    self.leg_index += 1
                    leg = self.legs[self.leg_index]
                    self.view.leg(leg, self.reference_of(leg))
                self._last_s = state.time_s
                self.view.state(state)
            elif key == self.keys.ops("push"):
                self.view.push(decode(payload, PushMsg))
            elif key == self.keys.ops("cut"):
                self.view.cut(decode(payload, CutMsg))
        except (DecodeError, RejectedMessage):
            pass


def carry_view(recording, scenario):
    """A started CarryView of `scenario`'s world (object and base sizes, obstacle)."""
    from deploy.view.carry_live_view import CarryView
    from deploy.carry.scenario import world_params
    wp = world_params(scenario)
    obstacle = (scenario.obstacle.xy_m, scenario.obstacle.radius_m) if scenario.obstacle else None
    view = CarryView(recording, wp.object_radius_m, wp.object_half_height_m, wp.base.base_radius_m,
                     wp.base.base_height_m, obstacle=obstacle)
    view.start()
    return view


async def _feed_live(scenario, endpoint: str, swarm: str, run_dir: Path, grpc_port: int) -> None:
    from deploy.view.carry_live_view import open_carry_recording
    from deploy.carry.scenario import reference_fn, scenario_legs
    from deploy.view.live_view import close_recording
    from transport.keys import Keys
    from transport.process_start import process_started
    from transport.session import SessionConfig, Transport
    recording = open_carry_recording(scenario.name, [grpc_url(grpc_port), run_dir / RRD_NAME])
    keys = Keys(swarm)
    feed = CarryFeed(carry_view(recording, scenario), keys, scenario_legs(scenario),
                     lambda leg: reference_fn(scenario, leg))
    stopped = asyncio.Event()
    with Transport(SessionConfig(connect=(endpoint,))) as t:
        inbox = t.poll(keys.carry_state(), maxlen=10_000)
        inbox = t.poll(keys.ops("*"), maxlen=1_000, inbox=inbox)
        process_started(stopped.set)
        while not stopped.is_set():
            for item in inbox.drain():
                feed.take(item.key, item.payload)
            try:
                await asyncio.wait_for(stopped.wait(), POLL_S)
            except asyncio.TimeoutError:
                pass
        for item in inbox.drain():
            feed.take(item.key, item.payload)
    close_recording(recording)


def run_carry_view(scenario, endpoint: str, swarm: str, run_dir: Path, web_port: int, grpc_port: int) -> None:
    """`zenflock carry-view` (the carrying run starts it with --view): serve the viewer, feed it until SIGTERM."""
    os.nice(VIEW_NICE)  # before the server starts: it inherits it
    server = start_viewer_server(run_dir, web_port, grpc_port)
    try:
        asyncio.run(_feed_live(scenario, endpoint, swarm, run_dir, grpc_port))
    finally:
        server.close()
