"""The world process: steps MuJoCo in lockstep or realtime, publishes state, sensing, truth and clock, applies setpoints."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np

from sim.batch_publishing import BatchPublishing
from sim.local_frames import LocalFrames
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec
from sim.proximity import proximity_rows
from sim.sensing import relative_measurement_arrays, relative_measurement_rows
from sim.target import Target
from sim.world_config import WorldConfig, marker_colour
from transport.bridge import pump_until, wait_event
from transport.keys import Keys
from transport.process_start import process_started
from transport.messages import (SCHEMA_VERSION, ClockTick, CommandBatchMsg, CommandMsg, OpsMsg, RejectedMessage, SenseMsg,
                                TruthMsg, VehicleBatchMsg, VehicleStateMsg, WorldStatusMsg, decode_counted, encode,
                                validate)
from transport.session import Transport

MAX_CATCH_UP_S = 0.25  # realtime: a world this far behind its schedule moves the schedule on instead of catching up
STALL_MARGIN_S = 0.5   # a gap between steps this much longer than a step may take is a stall


def build_physics(config: WorldConfig) -> PhysicsWorld:
    yaws = config.initial_yaws_rad or (0.0,) * config.count
    vehicles = tuple(
        VehicleSpec(index=i, kind=config.vehicle, initial_position_m=tuple(map(float, p)),
                    marker_rgba=marker_colour(i, config.count), marker_radius_m=config.marker_radius_m,
                    initial_yaw_rad=float(yaws[i]))
        for i, p in enumerate(config.initial_positions_m))
    rendered_target = config.target is not None and config.sensing == "vision"
    return PhysicsWorld(WorldSpec(vehicles=vehicles, physics_hz=config.physics_hz,
                                  cameras_per_vehicle=config.cameras, camera_fov_deg=config.camera_fovy_deg,
                                  camera_width=config.camera_width_px, camera_height=config.camera_height_px,
                                  target_marker_radius_m=config.target.marker_radius_m if rendered_target else 0.0,
                                  target_marker_height_m=target_height_m(config) if rendered_target else 0.0),
                        ground_limits=config.ground_limits)


def target_height_m(config: WorldConfig) -> float:
    """The planar target's height (ENU z): the vehicles' mean start height, where their cameras look."""
    heights = [p[2] for p in config.initial_positions_m]
    return sum(heights) / len(heights)


class World:
    """The running world: one PhysicsWorld, one Transport. `run()` returns when the duration is reached or on stop."""

    def __init__(self, config: WorldConfig, transport: Transport) -> None:
        self.config = config
        self.keys = Keys(config.swarm)
        self.transport = transport
        self.physics = build_physics(config)
        self.physics.track_closest_pair = config.track_closest_pair
        self.rng = np.random.default_rng([config.seed, 0xB0D1])
        # the announcements before the start (as many as wall time allows) draw their noise apart, so a seeded
        # lockstep run's measurement noise is the same every time
        self._announce_rng = np.random.default_rng([config.seed, 0xB0D1, 1])
        # proximity draws from generators of its own: the graph measurements' noise is what it was without it
        self._proximity_rng = np.random.default_rng([config.seed, 0xB0D1, 2])
        self._announce_proximity_rng = np.random.default_rng([config.seed, 0xB0D1, 3])
        self.edges = [(i, j) for i, nbrs in enumerate(config.neighbours) for j in nbrs]
        # frame = local: each vehicle reports, and takes setpoints, in its own odometry frame; truth stays world
        self.local_frames = (LocalFrames.seeded(config.count, config.local_offset_m, config.seed, config.dimension)
                             if config.frame == "local" else None)
        self.target = (Target(config.target, config.control_period_s, config.seed)
                       if config.target is not None else None)
        self.target_height_m = target_height_m(config)
        self.step_index = 0
        self.status = WorldStatusMsg(step=0, time_s=0.0, wall_s=0.0, realtime_factor=0.0)
        self._wakeup = asyncio.Event()
        self._stop_event = asyncio.Event()
        t, k = transport, self.keys
        # lockstep waits for each step's commands (woken on arrival); realtime takes them in once per step, so
        # they wait in a Zenoh ring instead of costing a Python callback (and a GIL hand-off) per command
        commands = [f"{k.prefix}/vehicle/*/cmd"]
        self.batches = tuple(config.vehicle_batches)
        batched = {i for first, last in self.batches for i in range(first, last + 1)}
        self._unbatched = [i for i in range(config.count) if i not in batched]
        if self.batches:  # a process of many agents: one message per step each way instead of two per vehicle
            commands.append(f"{k.prefix}/batch/*/cmd")
        self._cmd_in = None
        for key in commands:
            if config.lockstep:
                self._cmd_in = t.subscribe(key, maxlen=max(256, 8 * config.count), wakeup=self._wakeup,
                                           inbox=self._cmd_in)
            else:
                self._cmd_in = t.poll(key, maxlen=max(256, 8 * config.count), inbox=self._cmd_in)
        self._batch_out = [t.publisher(k.batch_state(first, last)) for first, last in self.batches]
        # senses of graph measurements alone (no proximity, target or autopilot stamps): the batches and the truth
        # are written from arrays (sim/batch_publishing.py), the same bytes as the structs without them
        self._arrays = (BatchPublishing(self.batches, config.count, None if config.sensing == "vision" else self.edges,
                                        last_step=int(round(config.duration_s / config.control_period_s)))
                        if not (config.mavlink_endpoints or config.ros_namespaces or config.target is not None
                                or config.proximity_radius_m > 0) else None)
        self._alive_in = t.watch_liveliness(f"{k.prefix}/agent/*", maxlen=1024, wakeup=self._wakeup)
        self._ops_in = t.subscribe(k.ops("**"), maxlen=64, wakeup=self._wakeup)
        self._state_out = {i: t.publisher(k.vehicle_state(i)) for i in self._unbatched}
        self._sense_out = {i: t.publisher(k.vehicle_sense(i)) for i in self._unbatched}
        self._truth_out = t.publisher(k.world_truth())
        self._clock_out = t.publisher(k.world_clock())
        self._status_out = t.publisher(k.world_status())
        self._alive_index: np.ndarray | None = None  # self.alive as an index array, made again when it changes
        self.alive = set()
        self._commanded_step = np.full(config.count, -1)
        self._last_cmd_s = np.zeros(config.count)
        self._holding = np.zeros(config.count, dtype=bool)
        self._velocities: dict[int, tuple[tuple[float, float, float], float]] = {}  # vehicle -> setpoint not yet applied
        self._started = False
        self._stop = False
        self._wall0 = time.monotonic()
        self._prestart_s = 0.0
        self._next_step_due = 0.0  # realtime: when the next step is due (monotonic s); a busy render thread has till then
        self.endpoints = []  # simulated autopilots: these vehicles take setpoints over MAVLink, not Zenoh
        if config.mavlink_endpoints:
            from sim.mavlink_endpoint import MavlinkEndpoint
            self.endpoints = [MavlinkEndpoint(self.physics, i, url, config.autopilot)
                              for i, url in enumerate(config.mavlink_endpoints)]
            self._holding[:] = True  # the autopilot's own timeouts replace the world's watchdog
        self.ros = None  # serve = ros: these vehicles take cmd_vel and give odom over ROS, not Zenoh
        if config.ros_namespaces:
            from sim.ros_robots import RosRobots
            self.ros = RosRobots(self.physics, config.ros_namespaces, config.ros_master_uri, self.local_frames,
                                 camera=config.sensing == "vision")
            self._holding[:] = True  # each robot's cmd_vel timeout replaces the world's watchdog
        self.cameras = None
        if config.sensing == "vision":
            from sim.camera_publisher import CameraPublisher
            self.cameras = CameraPublisher(self.physics, config, transport, self.keys, self.local_frames)
            if self.ros is not None:  # each robot's camera also as usb_cam publishes it, its camera_info up at once
                self.cameras.ros_images = self.ros.publish_image
                for i in range(config.count):
                    self.ros.publish_camera_info(i, self.cameras.forward_intrinsics(i), config.camera_width_px,
                                                 config.camera_height_px, 0.0)
            if self.target is not None:
                self.physics.move_target(*self.target.position_m[:2])

    @property
    def alive(self) -> set[int]:
        """The agents whose liveliness token is up (lockstep waits for each one's command)."""
        return self._alive

    @alive.setter
    def alive(self, agents: set[int]) -> None:
        self._alive, self._alive_index = agents, None

    # ------------------------------------------------------------------ inputs
    def _pump(self) -> None:
        for item in self._alive_in.drain():
            i = self.keys.index_in(item.key, "agent")
            if i is not None and 0 <= i < self.config.count:
                (self.alive.add if item.kind == "put" else self.alive.discard)(i)
                self._alive_index = None
        for item in self._ops_in.drain():
            ops = decode_counted(item.payload, OpsMsg, self.status)
            if ops is None:
                continue
            if ops.verb == "start":
                self._started = True
            elif ops.verb == "stop":
                self._stop = True
            elif ops.verb in ("hide", "show") and self.cameras is not None:
                hidden = set(self.status.hidden)
                for i in ops.agents:
                    if i < self.config.count:
                        self.cameras.hide(i, ops.verb == "hide")
                        (hidden.add if ops.verb == "hide" else hidden.discard)(i)
                self.status.hidden = sorted(hidden)
                self._publish_status()  # the log shows the step from which the marker is (not) seen
        for item in self._cmd_in.drain():
            self._take_command(item.key, item.payload)
        self._apply_velocities()

    def _take_command(self, key: str, payload: bytes) -> None:
        if "/batch/" in key:
            self._take_command_batch(key, payload)
            return
        i = self.keys.index_in(key, "vehicle")

        def check(cmd: CommandMsg) -> None:
            if cmd.agent != i:
                raise RejectedMessage(f"CommandMsg.agent: {cmd.agent} on vehicle {i}'s key")

        cmd = decode_counted(payload, CommandMsg, self.status, agent_count=self.config.count, check=check)
        if cmd is not None:
            self._take_one_command(i, cmd)

    def _take_command_batch(self, key: str, payload: bytes) -> None:
        span = self.keys.batch_span(key)

        def check(batch: CommandBatchMsg) -> None:
            if span is None or (batch.first, batch.last) != span:
                raise RejectedMessage(f"CommandBatchMsg.first/last: {batch.first}-{batch.last} on key {key}")

        batch = decode_counted(payload, CommandBatchMsg, self.status, agent_count=self.config.count, check=check)
        if batch is not None:
            self._take_batch(batch)

    def _take_batch(self, batch: CommandBatchMsg) -> None:
        """Velocity setpoints in world frame (a batch process's every step) as arrays, anything else one by one."""
        if self.local_frames is None and all(cmd.mode == "velocity" for cmd in batch.commands):
            self._take_velocity_batch(batch)
        else:
            self._take_commands_one_by_one(batch)

    def _take_commands_one_by_one(self, batch: CommandBatchMsg) -> None:
        for cmd in batch.commands:  # one bad setpoint is counted and dropped; the others still apply
            try:
                validate(cmd, agent_count=self.config.count)
                if not batch.first <= cmd.agent <= batch.last:
                    raise RejectedMessage(f"CommandBatchMsg.commands.agent: {cmd.agent} outside the batch")
            except RejectedMessage:
                self.status.rejected += 1
                continue
            self._take_one_command(cmd.agent, cmd)

    def _take_velocity_batch(self, batch: CommandBatchMsg) -> None:
        """A batch of velocity setpoints in world frame taken in as arrays: what validate(), _take_one_command and
        _apply do command by command (a process of 100 agents sends 100 a step), counted and applied alike."""
        commands = batch.commands
        if not commands:
            return
        agents = np.fromiter((cmd.agent for cmd in commands), dtype=np.int64, count=len(commands))
        # validate() of a CommandMsg: its schema version and its agent below the swarm size (it has no rows)
        valid = ((np.fromiter((cmd.v for cmd in commands), dtype=np.int64, count=len(commands)) == SCHEMA_VERSION)
                 & (agents < self.config.count) & (batch.first <= agents) & (agents <= batch.last))
        self.status.rejected += int(len(commands) - np.count_nonzero(valid))
        self.status.commands += int(self._started) * int(np.count_nonzero(valid))
        steps = np.fromiter((cmd.step for cmd in commands), dtype=np.int64, count=len(commands))
        if self.config.lockstep and self._started:  # a late command is a lost one
            late = valid & (steps < self.step_index)
            self.status.late_commands += int(np.count_nonzero(late))
            valid &= ~late
        taken = np.flatnonzero(valid)
        if len(taken) == 0:
            return
        velocities = self._velocities
        for k in taken.tolist():  # in order: a vehicle's last setpoint wins, as one by one
            cmd = commands[k]
            velocities[cmd.agent] = (cmd.velocity_world_mps, cmd.yaw_rate_rps)
        agents = agents[taken]
        self._holding[agents] = False
        np.maximum.at(self._commanded_step, agents, steps[taken])
        self._last_cmd_s[agents] = self.physics.time_s

    def _take_one_command(self, i: int, cmd: CommandMsg) -> None:
        self.status.commands += int(self._started)
        if self.config.lockstep and self._started and cmd.mode in ("velocity", "hold") and cmd.step < self.step_index:
            self.status.late_commands += 1  # a late command is a lost one
            return
        self._apply(i, cmd)

    def _apply(self, i: int, cmd: CommandMsg) -> None:
        p = self.physics
        if cmd.mode == "velocity":  # applied with every other velocity setpoint of this drain, in one call
            velocity = cmd.velocity_world_mps
            if self.local_frames is not None:
                velocity = self.local_frames.velocity_to_world(i, velocity)
            self._velocities[i] = (velocity, cmd.yaw_rate_rps)
            self._holding[i] = False
            self._commanded_step[i] = max(self._commanded_step[i], cmd.step)
            self._last_cmd_s[i] = p.time_s
            return
        pending = self._velocities.pop(i, None)
        if pending is not None:  # a velocity before this command still acts first, as it would one by one
            p.set_velocity_command(i, np.array(pending[0]), pending[1])
        if cmd.mode == "hold":
            if not self._holding[i]:
                p.hold(i)
            self._holding[i] = True
        elif cmd.mode == "takeoff":
            p.takeoff(i, cmd.altitude_m)
        elif cmd.mode == "land":
            p.land(i)
        elif cmd.mode == "arm":
            p.arm(i)
        elif cmd.mode == "disarm":
            p.disarm(i)
        else:
            self.status.rejected += 1
            return
        self._commanded_step[i] = max(self._commanded_step[i], cmd.step)
        self._last_cmd_s[i] = p.time_s

    def _apply_velocities(self) -> None:
        """The velocity setpoints taken in since the last call, in one vectorised physics call."""
        if not self._velocities:
            return
        pending, self._velocities = self._velocities, {}
        self.physics.set_velocity_commands(np.fromiter(pending, dtype=np.int64, count=len(pending)),
                                           np.array([v for v, _ in pending.values()], dtype=float),
                                           np.array([w for _, w in pending.values()], dtype=float))

    def _watchdog(self) -> None:
        """Hold every vehicle whose command stream has been silent for watchdog_s of sim time."""
        if self.endpoints or self.ros is not None:
            return
        now = self.physics.time_s
        for i in np.nonzero((now - self._last_cmd_s > self.config.watchdog_s) & ~self._holding)[0]:
            self.physics.hold(int(i))
            self._holding[i] = True
            self.status.watchdog_holds += 1

    # ------------------------------------------------------------------ outputs
    def _publish(self, clock: bool = True) -> None:
        cfg, p, k, t = self.config, self.physics, self.step_index, self.physics.time_s
        positions = p.positions_m()
        rotations = p.rotations_world_body()
        measured, nearby = None, []
        measured_target = self._advance_target(k) if clock else None  # before the exposures: they see it there
        if self.cameras is None and self._arrays is not None:
            measured = relative_measurement_arrays(positions, rotations, self.edges, cfg.range_pairs,
                                                   cfg.bearing_noise_rad, cfg.range_noise_rel,
                                                   self.rng if self._started else self._announce_rng)
        elif self.cameras is None:
            measured = relative_measurement_rows(positions, rotations, self.edges, cfg.range_pairs,
                                                 cfg.bearing_noise_rad, cfg.range_noise_rel,
                                                 self.rng if self._started else self._announce_rng)
            nearby = proximity_rows(positions, rotations, cfg.proximity_radius_m, cfg.bearing_noise_rad,
                                    cfg.range_noise_rel,
                                    self._proximity_rng if self._started else self._announce_proximity_rng)
        elif clock:  # exposures belong to the run: none before the start
            exposed = self.cameras.publish_due(k, t, self._camera_clocks_s(),
                                               self.target.iteration if self.target is not None else -1,
                                               wait_s=max(0.0, self._next_step_due - time.monotonic()))
            if self._started:
                self.status.published += exposed
        if self._arrays is not None:
            self._publish_arrays(positions, measured)
        else:
            self._publish_structs(positions, rotations, measured, nearby, measured_target, clock)
        if clock:
            self._clock_out.put(encode(ClockTick(step=k, time_s=t, dt_s=cfg.control_period_s, lockstep=cfg.lockstep)))
        if self._started:  # announcements before the start are not part of the run's traffic
            per_vehicle = 2 if self.cameras is None else 1
            self.status.published += per_vehicle * len(self._unbatched) + len(self.batches) + 1 + clock

    def _publish_arrays(self, positions: np.ndarray, measured: tuple[np.ndarray, np.ndarray] | None) -> None:
        """The step's states, senses and truth from arrays (sim/batch_publishing.py); the few vehicles outside a
        batch as structs."""
        cfg, p, k, t = self.config, self.physics, self.step_index, self.physics.time_s
        states = p.vehicle_states()
        reported = (states.positions_m, states.velocities_world_mps, states.quaternions_wxyz)
        if self.local_frames is not None:  # what each vehicle's own odometry reports; truth below stays world
            reported = self.local_frames.states_in_odometry(*reported)
        holding = self._holding.copy()
        for i in self._unbatched:
            state, sense = self._arrays.single_payloads(i, k, t, states, reported, holding, measured)
            self._state_out[i].put(state)
            if sense is not None:
                self._sense_out[i].put(sense)
        for payload, out in zip(self._arrays.batch_payloads(k, t, states, reported, holding,
                                                            *(measured or (None, None))), self._batch_out):
            out.put(payload)
        closest = p.take_closest_pair_m() if cfg.track_closest_pair else math.inf
        self._truth_out.put(self._arrays.truth_payload(k, t, positions, states, holding,
                                                       closest if math.isfinite(closest) else -1.0))

    def _publish_structs(self, positions, rotations, measured, nearby, measured_target, clock: bool) -> None:
        """The step's messages as structs, one per vehicle (or per batch), with proximity, target and stamps."""
        cfg, p, k, t = self.config, self.physics, self.step_index, self.physics.time_s
        # one conversion of every vehicle's state to Python floats, then one message per vehicle (or per batch): a
        # hundred vehicles at 20 Hz must not cost the world (which keeps sim time for everyone) a numpy call per field
        states = p.vehicle_states()
        quats, vels = states.quaternions_wxyz.tolist(), states.velocities_world_mps.tolist()
        reported = (states.positions_m.tolist(), vels, quats)
        if self.local_frames is not None:  # what each vehicle's own odometry reports; truth below stays world
            reported = tuple(a.tolist() for a in self.local_frames.states_in_odometry(
                states.positions_m, states.velocities_world_mps, states.quaternions_wxyz))
        rows = zip(*reported, states.angular_velocities_body_rps.tolist(),
                   states.specific_forces_body_mps2.tolist(), states.armed.tolist(), states.landed.tolist(),
                   self._holding.tolist())
        state_msgs = [VehicleStateMsg(agent=i, step=k, time_s=t, position_m=position, velocity_world_mps=velocity,
                                      quaternion_wxyz=quat, angular_velocity_body_rps=angular,
                                      specific_force_body_mps2=force, armed=armed, landed=landed, holding=holding)
                      for i, (position, velocity, quat, angular, force, armed, landed, holding) in enumerate(rows)]
        # rows (j, [bx, by, bz], range) are RelativeMeasurement's wire form (an array_like struct): no struct per edge
        sense_msgs = ([SenseMsg(agent=i, step=k, time_s=t, measurements=measured[i], proximity=nearby[i])
                       for i in range(cfg.count)] if self.cameras is None else None)
        if sense_msgs is not None:  # a simulated autopilot stamps the exposure on its clock, as its camera trigger would
            autopilots_now_s = self._autopilots_now_s()
            for msg, endpoint in zip(sense_msgs, self.endpoints):
                msg.vehicle_time_s = endpoint.clock_s(autopilots_now_s)
        if self.ros is not None:  # a ROS robot's odometry of this instant, and its stamp on the measurements of it
            stamp_s = self.ros.publish_odometry(self._autopilots_now_s())
            for msg in sense_msgs or ():
                msg.vehicle_time_s = stamp_s
        if measured_target is not None and sense_msgs is not None:
            for msg, (bearing, range_m) in zip(sense_msgs, self.target.measure_relative(positions, rotations,
                                                                                         self.target_height_m)):
                msg.target_k, msg.target_bearing_body, msg.target_range_m = measured_target, bearing, range_m
        target_truth = ({"target_m": self.target.position_m.tolist(), "target_k": self.target.iteration}
                        if clock and self.target is not None else {})
        if cfg.track_closest_pair:
            closest = p.take_closest_pair_m()
            if math.isfinite(closest):
                target_truth["closest_pair_m"] = closest
        for i in self._unbatched:
            self._state_out[i].put(encode(state_msgs[i]))
            if sense_msgs is not None:
                self._sense_out[i].put(encode(sense_msgs[i]))
        for (first, last), out in zip(self.batches, self._batch_out):
            out.put(encode(VehicleBatchMsg(first=first, last=last, step=k, time_s=t,
                                           states=state_msgs[first:last + 1],
                                           senses=sense_msgs[first:last + 1] if sense_msgs is not None else [])))
        self._truth_out.put(encode(TruthMsg(step=k, time_s=t, positions_m=positions.tolist(),
                                            velocities_world_mps=vels, quaternions_wxyz=quats,
                                            holding=self._holding.tolist(), **target_truth)))

    def _advance_target(self, k: int) -> int | None:
        """[target]: at a measurement step of the run, move the target there (vision: the cameras see it where it now
        is); the iteration measured at this step, else None. Only the recording and the supervisor see where the
        target really is (the truth's target fields)."""
        if self.target is None or not self._started:
            return None
        iteration = self.target.iteration_at(k)
        if iteration is None or iteration <= self.target.iteration:
            return None
        self.target.advance_to(iteration)
        if self.cameras is not None:
            self.physics.move_target(*self.target.position_m[:2])
        return iteration

    def _camera_clocks_s(self) -> list[float] | None:
        """Vision over MAVLink: each vehicle's autopilot clock now, to stamp its exposures with (None: no autopilots)."""
        if not self.endpoints:
            return None
        now_s = self._autopilots_now_s()
        return [endpoint.clock_s(now_s) for endpoint in self.endpoints]

    def _publish_status(self, final: bool = False) -> None:
        wall = time.monotonic() - self._wall0
        self.status.step, self.status.time_s, self.status.wall_s = self.step_index, self.physics.time_s, wall
        self.status.realtime_factor = self.physics.time_s / wall if wall > 0 else 0.0
        self.status.final = final
        if self.cameras is not None:
            if final:  # realtime: the last step's exposures, still being drawn, are in the final counts
                self.cameras.wait_rendered()
            self.status.camera_frames = self.cameras.frames
            self.status.render_ms_per_frame = self.cameras.render_ms_per_frame
            self.status.camera_exposures_dropped = self.cameras.exposures_dropped
        self._status_out.put(encode(self.status))

    # ------------------------------------------------------------------ loops
    async def _wait(self, predicate, timeout_s: float | None) -> bool:
        return await pump_until(self._pump, predicate, timeout_s, wakeup=self._wakeup, stopped=lambda: self._stop)

    def _autopilots_now_s(self) -> float:
        """The simulated autopilots' time: sim time, plus the wall time waited before the start (they kept booting)."""
        return self.physics.time_s + self._prestart_s

    def _step_physics(self, duration_s: float) -> None:
        """Advance physics; MAVLink autopilots are served every 20 ms of sim time (telemetry at 25 Hz)."""
        if self.ros is not None:  # each robot's newest cmd_vel drives it through the step
            self.status.commands += self.ros.apply(time.monotonic())
            self._holding[:] = self.ros.holding
        if not self.endpoints:
            self.physics.step(duration_s)
            return
        # whole physics steps per slice: a step of duration_s / slices rounds each slice (0.025 s at 500 Hz made
        # 12 steps, not 12.5) and MAVLink runs lost 4 % of their sim time
        hz = self.physics.spec.physics_hz
        steps = round(duration_s * hz)
        slices = max(1, int(round(duration_s / 0.02)))
        for k in range(slices):
            self.physics.step((steps // slices + (1 if k < steps % slices else 0)) / hz)
            now_s = self._autopilots_now_s()
            for endpoint in self.endpoints:
                endpoint.poll(now_s)

    def _note_step_gap(self) -> None:
        """Longest wall time between two steps, and the time of gaps longer than a step may take (stalls)."""
        now = time.monotonic()
        gap, self._last_step_wall = now - self._last_step_wall, now
        cfg = self.config
        allowed_s = cfg.control_period_s + (cfg.lockstep_deadline_s if cfg.lockstep else 0.0) + STALL_MARGIN_S
        self.status.longest_step_gap_s = max(self.status.longest_step_gap_s, gap)
        if gap > allowed_s:
            self.status.stall_s += gap

    def _uncommanded(self, step: int) -> int:
        """How many live agents have not commanded step `step` yet (lockstep)."""
        if self._alive_index is None:
            self._alive_index = np.fromiter(self.alive, dtype=np.int64, count=len(self.alive))
        return int(np.count_nonzero(self._commanded_step[self._alive_index] < step))

    def request_stop(self) -> None:
        self._stop = True
        self._wakeup.set()
        self._stop_event.set()

    async def run(self) -> WorldStatusMsg:
        """Announce the initial state until ops/start, then step until duration_s."""
        cfg = self.config
        steps_total = int(round(cfg.duration_s / cfg.control_period_s))
        if self.cameras is not None and not cfg.lockstep:  # physics steps on while a thread draws the exposures
            self.cameras.render_on_thread()
        while not self._started and not self._stop:
            self._publish(clock=False)  # state for readiness; no clock: nobody acts before the start
            # autopilots keep their heartbeat before the start; their clock = sim time + time waited
            self._prestart_s = time.monotonic() - self._wall0
            now_s = self._autopilots_now_s()
            for endpoint in self.endpoints:
                endpoint.poll(now_s)
            self._publish_status()
            await self._wait(lambda: self._started, 0.1)
        self._wall0 = time.monotonic()
        schedule0 = self._wall0  # realtime: step k is due at schedule0 + k * period (moved on after a stall)
        self._last_step_wall = self._wall0
        self._last_cmd_s[:] = self.physics.time_s
        next_status = 0.0
        while not self._stop and self.step_index < steps_total:
            if cfg.lockstep:
                self._publish()
                k = self.step_index
                if not await self._wait(lambda: self._uncommanded(k) == 0,
                                        cfg.lockstep_deadline_s) and not self._stop:  # deadline passed: step without them
                    self.status.commands_missed += self._uncommanded(k)
                self._watchdog()
                self.physics.step(cfg.control_period_s)
                self.step_index += 1
                self._note_step_gap()
            else:
                self._pump()
                self._watchdog()
                self._step_physics(cfg.control_period_s)
                self.step_index += 1
                self._note_step_gap()
                self._next_step_due = schedule0 + self.step_index * cfg.control_period_s
                self._publish()
                target = self._next_step_due
                delay = target - time.monotonic()
                if delay < -cfg.control_period_s:
                    self.status.step_overruns += 1
                if delay < -MAX_CATCH_UP_S:  # a stall (process stopped, machine overloaded): go on from now rather
                    schedule0 -= delay       # than burst through the lost steps; sim time falls behind wall time
                    delay = 0.0              # and the realtime factor says so
                # commands are taken in once per step (the latest per vehicle wins), not on each arrival
                await wait_event(self._stop_event, delay)
            if time.monotonic() >= next_status:
                next_status = time.monotonic() + 0.5
                self._publish_status()
        self._pump()
        if not cfg.lockstep or self.step_index >= steps_total:
            self._publish(clock=False)  # the final state, so the last truth sample is at duration_s
        self._publish_status(final=True)
        return self.status

    def close(self) -> None:
        if self.cameras is not None:
            self.cameras.close()
        for endpoint in self.endpoints:
            endpoint.close()
        if self.ros is not None:
            self.ros.close()
        self.physics.close()


async def run_world(config: WorldConfig) -> WorldStatusMsg:
    """The world process body: own session, stop on SIGTERM/SIGINT, always close."""
    loop = asyncio.get_running_loop()
    transport = Transport(config.session, loop, separate_liveliness=True)
    world = None
    try:
        world = World(config, transport)
        process_started(world.request_stop, loop, lockstep=config.lockstep)
        status = await world.run()
        await asyncio.sleep(0.1)  # let the final messages leave
        return status
    finally:
        if world is not None:
            world.close()
        transport.close()
