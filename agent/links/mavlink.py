"""The MAVLink link: a robot's Vehicle on a real (or simulated) autopilot over MAVLink 2, ArduPilot GUIDED or PX4 OFFBOARD.

pymavlink is imported only here and in agent/links/mavlink_commands.py (command plans, mode profiles), mavlink_signing.py,
mavlink_input.py (what comes in) and mavlink_streams.py (what it asks for) on the robot's side, and in
sim/mavlink_endpoint.py and sim/mavlink_telemetry.py for the world's simulated autopilots. `swarm_origin` places the
autopilot's local frame in one swarm ENU frame (agent/links/swarm_frame.py) from its HOME_POSITION.
ENU world / FLU body outside, NED / FRD on the wire. URL convention: the autopilot pushes to us and
we listen, `udpin:127.0.0.1:14550` (the sim's MavlinkEndpoint sends `udpout:` to that port; MAVProxy
can sit between with `--master=udpin:... --out=udpout:...`); any other pymavlink URL (tcp:, serial) works too.
Every Vehicle call is non-blocking: commands queue a plan that `poll()` advances (sending,
waiting for COMMAND_ACK, retrying); the async helpers poll until their plan and flight finish.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: MAVLink 2 framing

import asyncio  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from collections import Counter, deque  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Callable  # noqa: E402

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from agent.links.attitude_history import AttitudeHistory  # noqa: E402
from agent.links.mavlink_commands import (OFFBOARD_PRESTREAM_S, PROFILES, AutopilotProfile, CallStep,  # noqa: E402
                                     CommandPlans, CommandStep, ConfirmModeStep, MavlinkCommandError, UntilStep,
                                     px4_custom_mode)
from agent.links.mavlink_input import (ENU_TO_NED, FLU_TO_FRD, SOURCE_SYSTEM, TelemetryInput,  # noqa: E402,F401
                                      rotation_enu_flu)  # (FLU_TO_FRD, rotation_enu_flu: re-exported)
from agent.links.mavlink_signing import LinkSigning, read_signing_key  # noqa: E402
from agent.links.mavlink_streams import PositionEstimate, StreamRequests  # noqa: E402
from agent.links.readings import VehicleReading  # noqa: E402
from transport.messages import CommandMsg, Counters, encode  # noqa: E402

__all__ = ["PROFILES", "AutopilotProfile", "MavlinkCommandError", "MavlinkVehicle", "px4_custom_mode",
           "rotation_enu_flu"]

mavlink = mavutil.mavlink
log = logging.getLogger(__name__)

SOURCE_COMPONENT = mavlink.MAV_COMP_ID_MISSIONPLANNER  # with SOURCE_SYSTEM (mavlink_input.py): a GCS id, as MAVSDK uses
LINK_TIMEOUT_S = 2.0  # no autopilot HEARTBEAT for this long = link lost
HEARTBEAT_PERIOD_S = 1.0
STREAM_PERIOD_S = 0.04  # the last setpoint is re-sent at 25 Hz (at most the poll rate)
TAKEOFF_TOLERANCE_M = 0.1
SETTLED_SPEED_MPS = 0.2
HELPER_POLL_S = 0.01
MAX_PACKETS_PER_POLL = 256

VELOCITY_ONLY_MASK = 0x0DC7  # ignore position, acceleration, yaw, yaw rate
VELOCITY_YAW_RATE_MASK = 0x05C7  # the same, but use yaw rate
POSITION_ONLY_MASK = 0x0DF8

class MavlinkVehicle(TelemetryInput, CommandPlans):
    """Vehicle over MAVLink: state from LOCAL_POSITION_NED/ATTITUDE, setpoints by SET_POSITION_TARGET_LOCAL_NED.

    `copy_commands`, if given, is called with a CommandMsg (ENU, stamped with the agent's last step and time) for
    each setpoint and command the vehicle is given: velocity, hold (altitude_m = the target's height), takeoff,
    land, arm, disarm. The 25 Hz re-sends of the same setpoint are not copied.
    """

    def __init__(self, url: str, autopilot: str, counters: Counters, *, system_id: int | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 offboard_prestream_s: float = OFFBOARD_PRESTREAM_S, agent_id: int = 0,
                 copy_commands: Callable[[CommandMsg], None] | None = None,
                 swarm_origin: tuple[float, float, float] | None = None, local_frame: bool = False,
                 signing_key: bytes | None = None) -> None:
        if autopilot not in PROFILES:
            raise ValueError(f"autopilot must be one of {tuple(PROFILES)}: got {autopilot!r}")
        if signing_key is not None and not PROFILES[autopilot].signing:
            raise ValueError(f"MAVLink 2 signing: the {autopilot} firmware does not check signatures (it ignores "
                             "SETUP_SIGNING); a signed link needs autopilot = ardupilot")
        if system_id is not None and not 1 <= system_id <= 255:
            raise ValueError(f"system_id must be in 1..255: got {system_id}")
        if not offboard_prestream_s >= 0.0:
            raise ValueError(f"offboard_prestream_s must be >= 0: got {offboard_prestream_s}")
        self.url = url
        self.profile = PROFILES[autopilot]
        self.system_id = system_id  # the autopilot's; None = the first autopilot heard
        self.component_id = mavlink.MAV_COMP_ID_AUTOPILOT1
        self.counters = counters
        self.stats: Counter[str] = Counter()  # per-kind detail behind counters
        self.errors: list[MavlinkCommandError] = []
        self.mode: int | None = None  # the autopilot's custom_mode from its HEARTBEAT
        self.armed = False
        self._clock = clock
        self._prestream_s = offboard_prestream_s
        self._conn = mavutil.mavlink_connection(url, source_system=SOURCE_SYSTEM, source_component=SOURCE_COMPONENT)
        self._mav = self._conn.mav
        self._mav.robust_parsing = True
        # MAVLink 2 signing (agents.mavlink_signing): the swarm's key, handed to the autopilot by SETUP_SIGNING
        self.signing = None if signing_key is None else LinkSigning(self._mav, signing_key, self._send_setup_signing)
        self._last_heartbeat_rx = -math.inf
        self._next_heartbeat_tx = -math.inf
        self._position_ned: np.ndarray | None = None
        self._velocity_ned = np.zeros(3)
        self._rotation: np.ndarray | None = None
        self.attitudes = AttitudeHistory()  # ATTITUDE reports on the autopilot's clock, for attitude_at()
        self._boot_s = 0.0
        self._landed_state: int | None = None
        self._reading: VehicleReading | None = None
        self._stream: tuple[str, np.ndarray, float] | None = None  # (kind, NED vector, NED yaw rate)
        self._stream_since: float | None = None
        self._last_stream_tx = -math.inf
        self._plan: deque = deque()
        self._plan_name = ""
        self._engage = False  # we want the autopilot in the profile's guided mode
        self._next_engage_s = -math.inf
        self._closed = False
        self.agent_id = agent_id
        self._copy_commands = copy_commands
        self._stamp = (0, 0.0)  # (step, time_s) of the agent's last setpoint: copies of later commands carry it
        self.streams = StreamRequests(self._send_stream_command, self._send_data_stream)
        self.estimate = PositionEstimate(needs_prearm_check=self.profile.prearm_from_sys_status)
        self._last_boot_ms: int | None = None
        self.global_position: tuple[float, float, float] | None = None  # GLOBAL_POSITION_INT: lat, lon (deg), alt (m)
        self.home: tuple[float, float, float] | None = None  # HOME_POSITION: lat, lon (deg), alt (m AMSL)
        self._home_local_enu: np.ndarray | None = None  # HOME_POSITION's x, y, z: home in the local frame (ENU)
        # the home's height that a take-off climbs from, kept from the first armed look on: PX4 moves its home's
        # altitude in flight (measured on SIH: -0.84 to +0.49 m in 20 s), so a live one would move the target
        self._takeoff_home_up: float | None = None
        # positions in one swarm ENU frame around `swarm_origin` (lat, lon deg, alt m AMSL) once HOME_POSITION places
        # this autopilot's local origin in it; None: the local frame is the swarm's (the simulated endpoints)
        self.swarm_origin = swarm_origin
        # local_frame (with a swarm origin): positions in the autopilot's own frame around its home instead, the
        # home's place in the swarm frame beside them (VehicleReading.frame_origin_m)
        self.local_frame = local_frame and swarm_origin is not None
        self._frame_origin = (0.0, 0.0, 0.0)
        self._origin_enu: np.ndarray | None = None if swarm_origin is not None else np.zeros(3)

    # ------------------------------------------------------------------ Vehicle
    def poll(self) -> None:
        """Take in every pending packet, advance the command plan, send heartbeat and setpoint when due."""
        if self._closed:
            return
        now = self._clock()
        for _ in range(MAX_PACKETS_PER_POLL):
            try:
                data = self._conn.recv()
            except OSError:
                self.stats["socket_errors"] += 1
                break
            if not data:
                break
            for msg in self._mav.parse_buffer(data) or ():
                self._handle(msg, now)
        if now >= self._next_heartbeat_tx:
            self._next_heartbeat_tx = now + HEARTBEAT_PERIOD_S
            self._mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                     mavlink.MAV_STATE_ACTIVE)
            self.counters.sent += 1
        if self.system_id is None:
            return
        if self.signing is not None:
            self.signing.poll(now, self.armed)
        self.streams.poll(now, self.link_ok(now))
        self._auto_engage(now)
        self._advance_plan(now)
        if self._stream is not None and now - self._last_stream_tx >= STREAM_PERIOD_S - 1e-6:
            self._send_setpoint(now)

    def attitude_at(self, vehicle_time_s: float) -> np.ndarray | None:
        return self.attitudes.at(vehicle_time_s)

    def latest_state(self) -> VehicleReading | None:
        return self._reading

    def link_ok(self, now_monotonic_s: float) -> bool:
        """A HEARTBEAT from the autopilot within 2 s (`now` from the same clock, time.monotonic by default)."""
        return now_monotonic_s - self._last_heartbeat_rx < LINK_TIMEOUT_S

    def send_velocity(self, velocity_world_mps: np.ndarray, yaw_rate_rps: float, *, step: int, time_s: float) -> None:
        """Stream an ENU velocity (m/s) and yaw rate (rad/s, about up); engages GUIDED/OFFBOARD if needed."""
        velocity = np.asarray(velocity_world_mps, dtype=float)
        if velocity.shape != (3,) or not np.all(np.isfinite(velocity)) or not math.isfinite(yaw_rate_rps):
            raise ValueError(f"velocity_world_mps must be 3 finite numbers and yaw_rate_rps finite: "
                             f"got {velocity_world_mps}, {yaw_rate_rps}")
        self._stamp = (step, time_s)
        if self._plan_name not in ("takeoff", "land"):
            self._engage = True
        self._set_stream("velocity", ENU_TO_NED @ velocity, -float(yaw_rate_rps))

    def hold(self, *, step: int, time_s: float) -> None:
        """Hold where the vehicle is now: a position target, kept while hold() is called again."""
        self._stamp = (step, time_s)
        if self._stream is not None and self._stream[0] == "hold":
            return
        if self._reading is None:
            self._set_stream("velocity", np.zeros(3), 0.0)
        else:
            self._hold_at(self._reading.position_m)

    def arm(self) -> None:
        self._copy("arm")
        self._engage = True
        self._start_plan("arm", [*self._engage_steps(), self._await_estimate(), self._arm_command(True)])

    def takeoff(self, altitude_m: float) -> None:
        """Arm if needed and climb to `altitude_m` above home (the local origin) over the current position."""
        if not (math.isfinite(altitude_m) and altitude_m > 0.0):
            raise ValueError(f"altitude_m must be a finite height above home (> 0): got {altitude_m}")
        self._copy("takeoff", altitude_m=float(altitude_m))
        self._engage = True
        self._takeoff_home_up = None
        reading = self._reading
        if reading is not None and reading.armed and not reading.landed:  # airborne: fly to the altitude
            self._hold_at(np.array([reading.position_m[0], reading.position_m[1], self._above_home(altitude_m)]))
            return
        if self.profile.prestream:  # PX4: armable, stream, OFFBOARD, armable there, arm, a position target climbs
            steps = [self._await_estimate(), *self._engage_steps(), self._await_estimate(), self._arm_command(True),
                     CallStep(lambda: self._climb_to(altitude_m))]
        else:  # ArduPilot: GUIDED, arm, no setpoints (they would cancel it), NAV_TAKEOFF
            self._clear_stream()
            steps = [*self._engage_steps(), self._await_estimate(), self._arm_command(True), CallStep(self._clear_stream),
                     ConfirmModeStep(),  # still GUIDED (a boot-time reset to STABILIZE would refuse NAV_TAKEOFF)
                     CommandStep(mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, 0, 0, float(altitude_m)))]
        self._start_plan("takeoff", steps)

    def _await_estimate(self) -> UntilStep:
        """ArduPilot refuses to arm ("Arm: Need Position Estimate") before the EKF has a position, PX4 before its
        arming checks pass (SYS_STATUS PREARM_CHECK): wait for it (status_reason says what is missing)."""
        return UntilStep(lambda: self.estimate.ready and (self.signing is None or self.signing.confirmed),
                         "position estimate")

    def land(self) -> None:
        """Land where the vehicle is (MAV_CMD_NAV_LAND); stops the setpoint stream and any pending plan."""
        self._copy("land")
        self._engage = False
        self._clear_stream()
        land = CommandStep(mavlink.MAV_CMD_NAV_LAND, (0, 0, 0, math.nan, math.nan, math.nan, 0))
        self._start_plan("land", [land])

    def disarm(self, *, force: bool = False) -> None:
        self._copy("disarm")
        self._engage = False
        self._clear_stream()
        self._start_plan("disarm", [self._arm_command(False, force)])

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._conn.close()

    # ------------------------------------------------------------------ async helpers
    @property
    def busy(self) -> bool:
        """A command plan is still running."""
        return bool(self._plan)

    @property
    def status_reason(self) -> str:
        """Why the vehicle cannot be flown yet ("" once it can): what connect() waits for, and the autopilot's last
        prearm refusal (STATUSTEXT), e.g. "waiting for a position estimate (EKF flags 0x0003, need 0x10)"."""
        if self.system_id is None or not self.link_ok(self._clock()):
            reason = f"waiting for the autopilot's HEARTBEAT on {self.url}"
        elif not self.streams.done:
            reason = "requesting telemetry (SET_MESSAGE_INTERVAL" + (", REQUEST_DATA_STREAM)" if self.streams.fallback
                                                                      else ")")
        elif self._rotation is None:
            reason = "waiting for ATTITUDE"
        elif self._origin_enu is None:
            reason = "waiting for HOME_POSITION (to place the vehicle in the swarm frame)"
        elif self.signing is not None and not self.signing.confirmed:
            reason = self.signing.waiting_reason()
        else:
            reason = self.estimate.waiting_reason()
        text = self.estimate.prearm_text
        return f"{reason}; {text}" if reason and text else reason or text

    def ready(self) -> bool:
        """Link up, a full state, a position estimate the autopilot will arm on, and (signing on) a signed link."""
        return (self.link_ok(self._clock()) and self._reading is not None and self.estimate.ready
                and (self.signing is None or self.signing.confirmed))

    async def connect(self, timeout_s: float = 10.0) -> VehicleReading:
        """Poll until the autopilot's HEARTBEAT, a full state and a position estimate have arrived (telemetry is
        requested on the way); TimeoutError otherwise, naming what was still missing."""
        deadline = self._clock() + timeout_s
        while not self.ready():
            if self._clock() > deadline:
                raise TimeoutError(f"no MAVLink heartbeat and state on {self.url} within {timeout_s} s: "
                                   f"{self.status_reason}")
            self.poll()
            await asyncio.sleep(HELPER_POLL_S)
        return self._reading

    async def arm_and_takeoff(self, altitude_m: float, timeout_s: float = 30.0) -> VehicleReading:
        """Take off to `altitude_m` and hold there; MavlinkCommandError if refused, TimeoutError if not reached."""
        errors = len(self.errors)
        self.takeoff(altitude_m)

        def reached() -> bool:
            r = self._reading
            return (r is not None and r.armed and not r.landed
                    and abs(r.position_m[2] - self._above_home(altitude_m)) < TAKEOFF_TOLERANCE_M
                    and abs(r.velocity_world_mps[2]) < SETTLED_SPEED_MPS)

        await self._until(lambda: not self._plan and reached(), errors, timeout_s, f"take-off to {altitude_m} m")
        position = self._reading.position_m
        self._hold_at(np.array([position[0], position[1], self._above_home(altitude_m)]))
        return self._reading

    async def land_and_disarm(self, timeout_s: float = 60.0) -> VehicleReading:
        """Land, wait for touchdown and disarm (commanded if the autopilot does not within 2 s)."""
        errors = len(self.errors)
        self.land()
        await self._until(lambda: not self._plan and self._reading is not None and self._reading.landed,
                          errors, timeout_s, "landing")
        touchdown = self._clock()
        await self._until(lambda: not self.armed or self._clock() - touchdown > 2.0, errors, timeout_s,
                          "disarm after landing")
        if self.armed:
            self.disarm()
            await self._until(lambda: not self._plan and not self.armed, errors, timeout_s, "disarm")
        return self._reading

    async def _until(self, done: Callable[[], bool], errors_before: int, timeout_s: float, what: str) -> None:
        deadline = self._clock() + timeout_s
        while True:
            self.poll()
            if len(self.errors) > errors_before:
                raise self.errors[-1]
            if done():
                return
            if self._clock() > deadline:
                raise TimeoutError(f"{what} did not finish within {timeout_s} s on {self.url}")
            await asyncio.sleep(HELPER_POLL_S)

    # ------------------------------------------------------------------ setpoints
    def _copy(self, mode: str, velocity_world_mps=(0.0, 0.0, 0.0), yaw_rate_rps: float = 0.0,
              altitude_m: float = 0.0) -> None:
        if self._copy_commands is not None:
            step, time_s = self._stamp
            self._copy_commands(CommandMsg(agent=self.agent_id, step=max(0, step), time_s=time_s, mode=mode,
                                           velocity_world_mps=velocity_world_mps, yaw_rate_rps=yaw_rate_rps,
                                           altitude_m=altitude_m))

    def _set_stream(self, kind: str, vector_ned: np.ndarray, yaw_rate_ned: float) -> None:
        vector_enu = ENU_TO_NED @ vector_ned
        if kind == "velocity":
            self._copy("velocity", tuple(float(x) for x in vector_enu), -float(yaw_rate_ned))
        else:
            self._copy("hold", altitude_m=float(vector_enu[2] + self._local_origin()[2]))  # the swarm frame's
        if self._stream is None:
            self._stream_since = self._clock()
        self._stream = (kind, vector_ned, yaw_rate_ned)
        if self.system_id is not None:
            self._send_setpoint(self._clock())

    def _clear_stream(self) -> None:
        self._stream, self._stream_since = None, None

    def _hold_at(self, position_enu: np.ndarray) -> None:
        """Hold at a position of the swarm frame (the autopilot's local frame on the wire)."""
        self._set_stream("hold", ENU_TO_NED @ (np.asarray(position_enu, dtype=float) - self._local_origin()), 0.0)

    def _local_origin(self) -> np.ndarray:
        return self._origin_enu if self._origin_enu is not None else np.zeros(3)

    def _above_home(self, altitude_m: float) -> float:
        """The swarm-frame height of `altitude_m` above this autopilot's home: HOME_POSITION's point in the local
        frame once it has come (PX4's local origin is where its EKF started, not home), else the local origin. From
        the first look while armed after a take-off command, the home's height then (PX4 sets its home when it arms,
        then moves its altitude in flight)."""
        if self._takeoff_home_up is not None:
            home_up = self._takeoff_home_up
        else:
            home_up = float(self._home_local_enu[2]) if self._home_local_enu is not None else 0.0
            if self._home_local_enu is not None and self._reading is not None and self._reading.armed:
                self._takeoff_home_up = home_up
        return altitude_m + home_up + float(self._local_origin()[2])

    def _climb_to(self, altitude_m: float) -> None:
        r = self._reading
        xy = r.position_m[:2] if r is not None else self._local_origin()[:2]
        self._hold_at(np.array([xy[0], xy[1], self._above_home(altitude_m)]))

    def _send_stream_command(self, command: int, params: tuple[float, ...]) -> None:
        self._mav.command_long_send(self.system_id, self.component_id, command, 0, *(list(params) + [0.0] * 7)[:7])
        self.counters.sent += 1

    def _send_setup_signing(self, key: bytes, timestamp: int) -> None:
        self._mav.setup_signing_send(self.system_id, self.component_id, list(key), timestamp)
        self.counters.sent += 1

    def _send_data_stream(self, stream: int, rate_hz: int) -> None:
        self._mav.request_data_stream_send(self.system_id, self.component_id, stream, rate_hz, 1)
        self.counters.sent += 1

    def _send_setpoint(self, now: float) -> None:
        kind, vector, yaw_rate = self._stream
        zero3 = (0.0, 0.0, 0.0)
        if kind == "velocity":
            mask = VELOCITY_ONLY_MASK if yaw_rate == 0.0 else VELOCITY_YAW_RATE_MASK
            position, velocity = zero3, tuple(vector)
        else:
            mask, position, velocity = POSITION_ONLY_MASK, tuple(vector), zero3
        self._mav.set_position_target_local_ned_send(
            int(now * 1000.0) & 0xFFFFFFFF, self.system_id, self.component_id, mavlink.MAV_FRAME_LOCAL_NED,
            mask, *position, *velocity, 0.0, 0.0, 0.0, 0.0, yaw_rate)
        self._last_stream_tx = now
        self.counters.sent += 1


def open_vehicle(ctx) -> MavlinkVehicle:
    """The link registry's entry (agent/links/__init__.py): this robot's autopilot at the config's MAVLink URL, a copy
    of each command on `vehicle/<i>/mavlink_cmd` for the run's record; placed in the swarm frame around the config's
    swarm origin when it has one (external vehicles)."""
    copies = ctx.transport.publisher(ctx.keys.vehicle_mavlink_cmd(ctx.config.agent_id))
    key_file = ctx.config.mavlink_signing_key
    return MavlinkVehicle(ctx.config.mavlink_url, ctx.config.autopilot, ctx.counters, agent_id=ctx.config.agent_id,
                          copy_commands=lambda command: copies.put(encode(command)),
                          swarm_origin=ctx.config.swarm_origin, local_frame=ctx.config.local_frame,
                          signing_key=read_signing_key(Path(key_file)) if key_file else None)
