"""The world of external vehicles (`[world] vehicles = "external"`): no physics; the vehicles are autopilots (ArduCopter
SITL, or real drones under motion capture) that each agent flies over MAVLink. Each agent reports its vehicle's state in
the swarm frame on `vehicle/<i>/reported`; from the latest reports this world measures bearings and ranges as a
motion-capture or UWB system would, and publishes `vehicle/<i>/sense`, `world/truth`, the clock and its status, on the
wall clock. It imports no MuJoCo (a lab machine flying real drones needs none) unless its robots see with cameras:
then sim/external_scene.py poses the vehicles in a MuJoCo scene and renders each robot's cameras from there.

A vehicle that has not reported yet (or whose report is older than STALE_S) is neither measured nor a measurer: its
neighbours see fewer measurements and their failsafes judge that, as with a robot out of a mocap volume.
"""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np
from scipy.spatial.transform import Rotation

from sim.proximity import proximity_rows
from sim.sensing import relative_measurement_rows
from sim.world_config import WorldConfig
from transport.bridge import pump_until, wait_event
from transport.keys import Keys
from transport.messages import (ClockTick, OpsMsg, RejectedMessage, SenseMsg, TruthMsg, VehicleStateMsg,
                                WorldStatusMsg, decode_counted, encode)
from transport.process_start import process_started
from transport.session import Transport

STALE_S = 0.5          # a report older than this (wall) is not measured from: the vehicle is out of the volume


class ExternalWorld:
    """Sensing and truth from the agents' reported vehicle states. `run()` returns at duration_s or on stop."""

    def __init__(self, config: WorldConfig, transport: Transport) -> None:
        if config.vehicles != "external":
            raise ValueError(f"ExternalWorld serves vehicles = external: got {config.vehicles!r}")
        self.config = config
        self.keys = Keys(config.swarm)
        self.transport = transport
        self.rng = np.random.default_rng([config.seed, 0xB0D1])
        self._proximity_rng = np.random.default_rng([config.seed, 0xB0D1, 2])  # the graph sensing's draws unchanged
        self.edges = [(i, j) for i, nbrs in enumerate(config.neighbours) for j in nbrs]
        self.status = WorldStatusMsg(step=0, time_s=0.0, wall_s=0.0, realtime_factor=0.0)
        n = config.count
        self.positions_m = np.array(config.initial_positions_m, dtype=float)  # until each vehicle reports
        self.velocities_mps = np.zeros((n, 3))
        self.quaternions_wxyz = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self.holding = np.ones(n, dtype=bool)
        self.reported_wall_s = np.full(n, -math.inf)
        self.reported_clock_s = [-1.0] * n  # each report's attitude instant on its autopilot's clock
        self.reports = 0
        self._fresh_key: bytes | None = None
        self._measured_edges: list[tuple[int, int]] = []
        self.step_index = 0
        self._started = self._stop = False
        self._wakeup = asyncio.Event()
        self._stop_event = asyncio.Event()
        t, k = transport, self.keys
        self._reported_in = t.poll(f"{k.prefix}/vehicle/*/reported", maxlen=max(64, 8 * n))
        self._ops_in = t.subscribe(k.ops("**"), maxlen=64, wakeup=self._wakeup)
        self._sense_out = [t.publisher(k.vehicle_sense(i)) for i in range(n)]
        self._truth_out = t.publisher(k.world_truth())
        self._clock_out = t.publisher(k.world_clock())
        self._status_out = t.publisher(k.world_status())
        self._wall0 = time.monotonic()
        self.scene = None  # vision: the vehicles posed in a MuJoCo scene, each robot's cameras rendered there
        if config.sensing == "vision":
            from sim.external_scene import ExternalScene  # MuJoCo only for a world that renders
            self.scene = ExternalScene(config, transport, self.keys)

    # ------------------------------------------------------------------ inputs
    def _pump(self) -> None:
        for item in self._ops_in.drain():
            ops = decode_counted(item.payload, OpsMsg, self.status)
            if ops is not None and ops.verb in ("start", "stop"):
                self._started |= ops.verb == "start"
                self._stop |= ops.verb == "stop"
        for item in self._reported_in.drain():
            self._take_report(item.key, item.payload)

    def _take_report(self, key: str, payload: bytes) -> None:
        i = self.keys.index_in(key, "vehicle")

        def check(msg: VehicleStateMsg) -> None:
            if msg.agent != i:
                raise RejectedMessage(f"VehicleStateMsg.agent: {msg.agent} on vehicle {i}'s key")

        msg = decode_counted(payload, VehicleStateMsg, self.status, agent_count=self.config.count, check=check)
        if msg is None:
            return
        q = np.asarray(msg.quaternion_wxyz, dtype=float)
        if not abs(float(np.linalg.norm(q)) - 1.0) < 1e-3:  # decode_counted checks finiteness, not unit length
            self.status.rejected += 1
            return
        self.positions_m[i] = msg.position_m
        self.velocities_mps[i] = msg.velocity_world_mps
        self.quaternions_wxyz[i] = q
        self.holding[i] = msg.holding
        self.reported_wall_s[i] = time.monotonic()
        self.reported_clock_s[i] = msg.vehicle_time_s
        self.reports += 1

    # ------------------------------------------------------------------ outputs
    def fresh(self) -> np.ndarray:
        """Which vehicles reported within STALE_S."""
        return time.monotonic() - self.reported_wall_s <= STALE_S

    def _edges_between(self, fresh: np.ndarray) -> list[tuple[int, int]]:
        """The graph's edges between fresh vehicles: the same list object while the fresh set stays the same, so
        sim.sensing keeps its per-edge-list plan instead of making one every step."""
        key = fresh.tobytes()
        if key != self._fresh_key:
            self._fresh_key = key
            self._measured_edges = [(i, j) for i, j in self.edges if fresh[i] and fresh[j]]
        return self._measured_edges

    def _publish(self, clock: bool = True) -> None:
        cfg, k = self.config, self.step_index
        t = k * cfg.control_period_s
        fresh = self.fresh()
        if self.scene is not None:
            if self._started and clock:  # the cameras, each rendered from its robot's reported pose
                self.scene.pose(self.positions_m, self.quaternions_wxyz)
                self.status.published += self.scene.publish_due(k, t, self.reported_clock_s, fresh)
                self.status.camera_frames = self.scene.cameras.frames
                self.status.render_ms_per_frame = self.scene.cameras.render_ms_per_frame
        elif self._started:
            edges = self._edges_between(fresh)
            rotations = Rotation.from_quat(self.quaternions_wxyz, scalar_first=True).as_matrix()
            rows = relative_measurement_rows(self.positions_m, rotations, edges, cfg.range_pairs,
                                             cfg.bearing_noise_rad, cfg.range_noise_rel, self.rng)
            # proximity from every vehicle's latest report, fresh or not: a barrier errs towards keeping clear
            nearby = proximity_rows(self.positions_m, rotations, cfg.proximity_radius_m, cfg.bearing_noise_rad,
                                    cfg.range_noise_rel, self._proximity_rng)
            for i, out in enumerate(self._sense_out):
                # measured with the reported attitude: stamped with its instant, the agent rotates back with the same
                out.put(encode(SenseMsg(agent=i, step=k, time_s=t, measurements=rows[i], proximity=nearby[i],
                                        vehicle_time_s=self.reported_clock_s[i])))
            self.status.published += cfg.count
        self._truth_out.put(encode(TruthMsg(step=k, time_s=t, positions_m=self.positions_m.tolist(),
                                            velocities_world_mps=self.velocities_mps.tolist(),
                                            quaternions_wxyz=self.quaternions_wxyz.tolist(),
                                            holding=(self.holding | ~fresh).tolist())))
        if clock:
            self._clock_out.put(encode(ClockTick(step=k, time_s=t, dt_s=cfg.control_period_s, lockstep=False)))
        self.status.published += int(self._started) * (1 + clock)

    def _publish_status(self, final: bool = False) -> None:
        wall = time.monotonic() - self._wall0
        s = self.status
        s.step, s.time_s, s.wall_s, s.final = self.step_index, self.step_index * self.config.control_period_s, wall, final
        s.realtime_factor = s.time_s / wall if wall > 0 else 0.0
        self._status_out.put(encode(s))

    # ------------------------------------------------------------------ loop
    def _skip_to(self, wall_step: int, steps_total: int) -> None:
        """The vehicles fly on the wall clock whether the world keeps up or not: a world more than a step behind
        (rendering cameras on a busy machine) drops the steps it had no time for, as a camera drops frames, so its
        time stays the wall's; the steps and the exposures due in them are counted, not measured."""
        last = min(wall_step, steps_total) - 1  # the step before the one due now
        if last <= self.step_index:
            return
        skipped = range(self.step_index + 1, last + 1)
        self.status.steps_skipped += len(skipped)
        if self.scene is not None:
            self.status.camera_exposures_dropped += sum(self.config.exposes(i, k) for k in skipped
                                                        for i in range(self.config.count))
        self.step_index = last

    def request_stop(self) -> None:
        self._stop = True
        self._wakeup.set()
        self._stop_event.set()

    async def run(self) -> WorldStatusMsg:
        """Announce until ops/start (truth of the reports so far, for readiness), then measure every control period
        on the wall clock until duration_s."""
        cfg = self.config
        steps_total = int(round(cfg.duration_s / cfg.control_period_s))
        while not self._started and not self._stop:
            self._pump()
            self._publish(clock=False)
            self._publish_status()
            await pump_until(self._pump, lambda: self._started, 0.1, wakeup=self._wakeup, stopped=lambda: self._stop)
        self._wall0 = schedule0 = time.monotonic()
        next_status = 0.0
        while not self._stop and self.step_index < steps_total:
            self._pump()
            self._skip_to(int((time.monotonic() - schedule0) / cfg.control_period_s), steps_total)
            self.step_index += 1
            self._publish()
            delay = schedule0 + self.step_index * cfg.control_period_s - time.monotonic()
            if delay < -cfg.control_period_s:
                self.status.step_overruns += 1
            await wait_event(self._stop_event, max(delay, 0.0))
            if time.monotonic() >= next_status:
                next_status = time.monotonic() + 0.5
                self._publish_status()
        self._pump()
        self._publish(clock=False)
        self._publish_status(final=True)
        return self.status


async def run_external_world(config: WorldConfig) -> WorldStatusMsg:
    """The world process body for external vehicles: own session, stop on SIGTERM/SIGINT, always close."""
    loop = asyncio.get_running_loop()
    transport = Transport(config.session, loop)
    world = None
    try:
        world = ExternalWorld(config, transport)
        process_started(world.request_stop, loop)
        status = await world.run()
        await asyncio.sleep(0.1)  # let the final messages leave
        return status
    finally:
        if world is not None and world.scene is not None:
            world.scene.close()
        transport.close()
