"""One simulated vehicle's autopilot (ArduPilot GUIDED or PX4 OFFBOARD behaviour) on MAVLink 2, as the firmware does it.

URL convention: like a real autopilot the endpoint pushes to the ground side, `udpout:127.0.0.1:PORT`; the adapter
(or MAVProxy's --master) listens on `udpin:127.0.0.1:PORT`. Any other peer that sends to it is answered too, and
`tcpin:HOST:PORT` serves TCP clients as SITL's SERIAL0 does (sim/mavlink_peers.py). Like ArduPilot it streams
only what is asked (PX4: its default set unasked; sim/mavlink_telemetry.py), boots (the EKF has a position `estimate_delay_s` after start; GUIDED
is reset to STABILIZE at "ArduPilot Ready", `ready_delay_s`; arming is refused before the estimate) and serves a few
parameters (sim/autopilot_params.py). Frames: the physics is ENU world / FLU body; MAVLink is NED / FRD; the local
NED origin is the world origin (ground level), so a take-off altitude "above home" is the world z to climb to.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: MAVLink 2 framing

import math  # noqa: E402
from collections import Counter  # noqa: E402

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from sim.autopilot_params import (MAV_PARAM_TYPE_REAL32, autopilot_params, ground_disarm_delay_s,  # noqa: E402
                                  setpoint_timeout_s)
from sim.autopilot_modes import (ARDU_GUIDED, ARDU_LAND, ARDU_LOITER, ARDU_MODES, ARDU_STABILIZE,  # noqa: E402
                                 AUTOPILOTS, PX4_AUTO_LAND, PX4_AUTO_LOITER, PX4_MODES, PX4_OFFBOARD, px4_custom_mode)
from sim.mavlink_peers import Peers  # noqa: E402
from sim.mavlink_signing import EndpointSigning  # noqa: E402
from sim.mavlink_telemetry import (ENU_TO_NED, ID, GeodeticOrigin, MessageSchedule, TelemetrySenders,  # noqa: E402
                                   euler_ned_frd_rad)  # noqa: F401 - re-exported: the frames' conversion lives there
from sim.physics import PhysicsWorld  # noqa: E402

mavlink = mavutil.mavlink

READY_DELAY_S = 1.0  # "ArduPilot Ready" this long after start (SITL: 1-2 s after its first HEARTBEAT)
ESTIMATE_DELAY_S = 2.0  # the EKF has an origin and a position this long after start (SITL: ~24 s; short for tests)
FORCE_DISARM_MAGIC = 21196.0  # MAV_CMD_COMPONENT_ARM_DISARM param2 that disarms in flight
POSITION_GAIN_PER_S = 1.5  # position targets: v = gain * error, then speed limits
MAX_HORIZONTAL_SPEED_MPS = 2.0
MAX_VERTICAL_SPEED_MPS = 1.0
CLIMB_THRESHOLD_MPS = 0.1  # a landed PX4 leaves the ground only for a setpoint that climbs
# SET_POSITION_TARGET_LOCAL_NED type_mask bits (1 = ignore).
_IGNORE_POSITION = 0x7
_IGNORE_VELOCITY = 0x38
_IGNORE_YAW_RATE = 0x800

class MavlinkEndpoint(TelemetrySenders):
    """Vehicle `index` of a PhysicsWorld behind a MAVLink autopilot; call `poll(now_s)` every control step."""

    def __init__(self, physics: PhysicsWorld, index: int, url: str, autopilot: str,
                 system_id: int | None = None, *, streams_on_request: bool | None = None,
                 ready_delay_s: float = READY_DELAY_S, estimate_delay_s: float = ESTIMATE_DELAY_S,
                 origin: GeodeticOrigin = GeodeticOrigin(),
                 home_shift_in_flight: tuple[float, float] | None = None) -> None:
        """`home_shift_in_flight` (s after arming, m up): PX4 moves its home's altitude in flight (measured on SIH:
        -0.84 to +0.49 m within 20 s of take-off), HOME_POSITION's local z and altitude together."""
        if autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot must be one of {AUTOPILOTS}: got {autopilot!r}")
        if not 0 <= index < physics.count:
            raise ValueError(f"index must be in 0..{physics.count - 1}: got {index}")
        self.physics = physics
        self.index = index
        self.url = url
        self.autopilot = autopilot
        self.system_id = index + 1 if system_id is None else int(system_id)
        if not 1 <= self.system_id <= 255:
            raise ValueError(f"system_id must be in 1..255: got {self.system_id}")
        self.component_id = mavlink.MAV_COMP_ID_AUTOPILOT1
        self.counters: Counter[str] = Counter()
        self._px4 = autopilot == "px4"
        self._peers = Peers(url)
        self._mav = mavlink.MAVLink(self._peers, srcSystem=self.system_id, srcComponent=self.component_id)
        self._parsers: dict = {}  # peer -> its own parser (a TCP stream may split a frame)
        self.signing = EndpointSigning()  # ArduPilot: the key a SETUP_SIGNING gave, on every peer
        self.params = autopilot_params(autopilot, self.system_id)
        # ArduPilot streams only what is asked; PX4 streams its default set unasked (MAVSDK relies on it)
        self.schedule = MessageSchedule(not self._px4 if streams_on_request is None else streams_on_request,
                                        unknown=("EKF_STATUS_REPORT",) if self._px4 else ())  # ArduPilot's dialect
        self.origin = origin
        state = physics.vehicle_state(index)
        airborne = state.armed and not state.landed
        self._boot_s = physics.time_s
        # a vehicle that starts in the air has booted long ago
        self._ready_at_s = -math.inf if airborne else self._boot_s + ready_delay_s
        self._estimate_at_s = -math.inf if airborne else self._boot_s + estimate_delay_s
        self._announced_ready = airborne
        self._home_ned: np.ndarray | None = None
        if self._px4:
            self.mode = PX4_AUTO_LOITER
        else:
            self.mode = ARDU_LOITER if airborne else ARDU_STABILIZE
        self._now_s = physics.time_s
        self._target: str | None = None  # None | "velocity" | "position"
        self._target_velocity_enu = np.zeros(3)
        self._target_yaw_rate_enu = 0.0
        self._target_position_enu = np.zeros(3)
        self._last_setpoint_s = -math.inf
        self._armed_on_ground_s: float | None = None
        self._home_shift_in_flight = home_shift_in_flight
        self._armed_at_s: float | None = None
        self._closed = False
        self.link_up = True  # False simulates a dead radio: the autopilot flies on, nothing in or out

    def clock_s(self, now_s: float) -> float:
        """The autopilot's clock (s since its boot: time_boot_ms / 1000 before rounding) at the world's `now_s`."""
        return now_s - self._boot_s

    # ------------------------------------------------------------------ loop
    def poll(self, now_s: float) -> None:
        """Take in every pending packet, apply timeouts and targets, send what is due. Never blocks."""
        if self._closed:
            return
        self._now_s = now_s
        for peer, data in self._peers.receive():
            if not self.link_up:
                self.counters["dropped_link_down"] += 1
                continue
            parser = self._parsers.get(peer)
            if parser is None:
                parser = self._parsers[peer] = mavlink.MAVLink(None)
                parser.robust_parsing = True
                self.signing.apply(parser)
            for msg in parser.parse_buffer(data) or ():
                self._handle(msg)
        self._boot_steps()
        self._apply_timeouts()
        self._track_position_target()
        if self.link_up:
            self._send_due()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._peers.close()

    @property
    def local_address(self) -> tuple[str, int]:
        """The (host, port) the endpoint's socket is bound to (a TCP server's listening address)."""
        return self._peers.local_address

    @property
    def estimate_ok(self) -> bool:
        """The EKF has an origin and an absolute position (ArduPilot arms in GUIDED only then)."""
        return self._now_s >= self._estimate_at_s

    # ------------------------------------------------------------------ state helpers
    def _state(self):
        return self.physics.vehicle_state(self.index)

    def _airborne(self) -> bool:
        state = self._state()
        return bool(state.armed and not state.landed)

    def _guided_mode(self) -> int:
        return PX4_OFFBOARD if self._px4 else ARDU_GUIDED

    def _hold_mode(self) -> int:
        return PX4_AUTO_LOITER if self._px4 else ARDU_LOITER

    def _set_mode(self, mode: int) -> None:
        """Enter `mode` and start what it does to the vehicle."""
        self.mode = mode
        self._target = None
        if mode in (ARDU_LAND, PX4_AUTO_LAND):
            self.physics.land(self.index)
        else:
            self.physics.hold(self.index)  # GUIDED/OFFBOARD start by holding until a setpoint arrives

    # ------------------------------------------------------------------ input
    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if getattr(msg, "reason", "") == "Invalid signature":
                self.counters["unsigned_refused"] += 1  # signing on: dropped without an answer, as ArduPilot does
            else:
                self.counters["bad_data"] += 1
            return
        if kind.startswith("UNKNOWN_"):
            self.counters["unknown"] += 1
            return
        self.counters["received"] += 1
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.system_id):
            self.counters["other_system"] += 1
            return
        handler = self._handlers.get(kind)
        if handler is None:
            self.counters["ignored"] += 1
            return
        handler(self, msg)

    def _on_heartbeat(self, msg) -> None:
        self.counters["heartbeats"] += 1

    def _on_command_ack(self, msg) -> None:
        self.counters["acks_received"] += 1  # a ground station answering something we sent: nothing to do

    def _on_request_data_stream(self, msg) -> None:
        self.counters["stream_requests"] += 1
        self.schedule.request_data_stream(int(msg.req_stream_id), int(msg.req_message_rate), bool(msg.start_stop))

    def _on_param_request_list(self, msg) -> None:
        for index, name in enumerate(self.params):
            self._send_param(name, index)

    def _on_param_request_read(self, msg) -> None:
        names = list(self.params)
        index = int(msg.param_index)
        name = names[index] if 0 <= index < len(names) else _param_name(msg.param_id)
        if name in self.params:
            self._send_param(name, names.index(name))

    def _on_param_set(self, msg) -> None:
        name = _param_name(msg.param_id)
        if name in self.params and math.isfinite(msg.param_value):  # unknown names are ignored, as ArduPilot does
            self.params[name] = float(msg.param_value)
            self._send_param(name, list(self.params).index(name))

    def _on_setup_signing(self, msg) -> None:
        if self._px4:
            self.counters["ignored"] += 1  # PX4 has no MAVLink 2 signing
            return
        if self._state().armed:
            self._statustext(mavlink.MAV_SEVERITY_WARNING, "ERROR: Won't setup signing when armed")
            return
        self.counters["signing_keys"] += 1
        self.signing.take(msg.secret_key, int(msg.initial_timestamp))
        self.signing.apply(self._mav, outgoing=True)
        for parser in self._parsers.values():
            self.signing.apply(parser)

    def _on_set_mode(self, msg) -> None:
        result = self._request_mode(int(msg.custom_mode))
        self._ack(msg, mavlink.MAVLINK_MSG_ID_SET_MODE, result)

    def _on_command_long(self, msg) -> None:
        self.counters["commands"] += 1
        command = int(msg.command)
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm_disarm(msg.param1, msg.param2)
        elif command == mavlink.MAV_CMD_NAV_TAKEOFF:
            result = self._takeoff(msg.param7)
        elif command == mavlink.MAV_CMD_NAV_LAND:
            result = self._land()
        elif command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self.schedule.set_interval(int(msg.param1), float(msg.param2))
        elif command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            result = self.schedule.request_once(int(msg.param1))
        elif command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = self.schedule.request_once(ID["AUTOPILOT_VERSION"])
        elif command == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result = mavlink.MAV_RESULT_UNSUPPORTED
            elif self._px4:
                result = self._request_mode(px4_custom_mode(int(msg.param2), int(msg.param3)))
            else:
                result = self._request_mode(int(msg.param2))
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self._ack(msg, command, result)

    def _on_position_target(self, msg) -> None:
        self.counters["setpoints"] += 1
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            self.counters["rejected"] += 1
            return
        mask = int(msg.type_mask)
        use_velocity = not mask & _IGNORE_VELOCITY
        use_position = not mask & _IGNORE_POSITION
        values = (msg.x, msg.y, msg.z) if use_position else (msg.vx, msg.vy, msg.vz)
        if use_velocity == use_position or not all(math.isfinite(v) for v in values + (msg.yaw_rate,)):
            self.counters["rejected"] += 1  # only velocity-only or position-only targets, finite
            return
        self._last_setpoint_s = self._now_s  # PX4's OFFBOARD rule counts any setpoint, in any mode
        if self.mode != self._guided_mode() or not self._state().armed:
            return
        enu = ENU_TO_NED @ np.array(values, dtype=float)
        yaw_rate_enu = 0.0 if mask & _IGNORE_YAW_RATE else -float(msg.yaw_rate)
        state = self._state()
        if state.landed:
            # ArduPilot needs NAV_TAKEOFF; PX4 leaves the ground for a setpoint that climbs.
            climbs = enu[2] > CLIMB_THRESHOLD_MPS if use_velocity else enu[2] > state.position_m[2] + 0.2
            if not (self._px4 and climbs):
                return
        if use_velocity:
            self._target = "velocity"
            self._target_velocity_enu, self._target_yaw_rate_enu = enu, yaw_rate_enu
            self.physics.set_velocity_command(self.index, enu, yaw_rate_enu)
        else:
            self._target = "position"
            self._target_position_enu, self._target_yaw_rate_enu = enu, yaw_rate_enu

    _handlers = {
        "HEARTBEAT": _on_heartbeat,
        "SET_MODE": _on_set_mode,
        "COMMAND_LONG": _on_command_long,
        "SET_POSITION_TARGET_LOCAL_NED": _on_position_target,
        "COMMAND_ACK": _on_command_ack,
        "REQUEST_DATA_STREAM": _on_request_data_stream,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "SETUP_SIGNING": _on_setup_signing,
    }

    # ------------------------------------------------------------------ commands
    def _request_mode(self, mode: int) -> int:
        if mode not in (PX4_MODES if self._px4 else ARDU_MODES):
            return mavlink.MAV_RESULT_UNSUPPORTED
        if mode == self.mode:
            return mavlink.MAV_RESULT_ACCEPTED
        if self._px4 and mode == PX4_OFFBOARD and self._now_s - self._last_setpoint_s > setpoint_timeout_s(self.params):
            self.counters["offboard_refused"] += 1  # PX4: a setpoint within COM_OF_LOSS_T, no more
            return mavlink.MAV_RESULT_DENIED
        if not self._px4 and mode == ARDU_STABILIZE and self._airborne():
            return mavlink.MAV_RESULT_DENIED  # no pilot sticks in the sim
        self._set_mode(mode)
        return mavlink.MAV_RESULT_ACCEPTED

    def _arm_disarm(self, arm: float, force: float) -> int:
        state = self._state()
        if arm == 1.0:
            if self.mode in (ARDU_LAND, PX4_AUTO_LAND):
                return mavlink.MAV_RESULT_DENIED
            if not state.armed and not self.estimate_ok:  # PX4: "not yet" (measured on PX4 SITL, issue 33)
                self.counters["arm_refused"] += 1
                self._statustext(mavlink.MAV_SEVERITY_CRITICAL, "Preflight Fail: No valid position estimate"
                                 if self._px4 else "Arm: Need Position Estimate")
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED if self._px4 else mavlink.MAV_RESULT_FAILED
            if not state.armed:
                self.physics.arm(self.index)
                self._armed_on_ground_s = self._now_s if state.landed else None
                self._armed_at_s = self._now_s
            return mavlink.MAV_RESULT_ACCEPTED
        if arm == 0.0:
            if state.armed and not state.landed and force != FORCE_DISARM_MAGIC:
                return mavlink.MAV_RESULT_DENIED
            self.physics.disarm(self.index)
            self._target = None
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_DENIED

    def _takeoff(self, altitude_m: float) -> int:
        state = self._state()
        if not state.armed or not state.landed or not (math.isfinite(altitude_m) and altitude_m > 0.0):
            return mavlink.MAV_RESULT_DENIED
        if self.mode != self._guided_mode() and not self._px4:
            return mavlink.MAV_RESULT_DENIED  # ArduPilot takes off in GUIDED only
        self._target = None
        self._armed_on_ground_s = None
        self.physics.takeoff(self.index, float(altitude_m))
        return mavlink.MAV_RESULT_ACCEPTED

    def _land(self) -> int:
        state = self._state()
        if not state.armed:
            return mavlink.MAV_RESULT_DENIED
        self._set_mode(PX4_AUTO_LAND if self._px4 else ARDU_LAND)
        return mavlink.MAV_RESULT_ACCEPTED

    def _ack(self, msg, command: int, result: int) -> None:
        if result == mavlink.MAV_RESULT_UNSUPPORTED:
            self.counters["unsupported"] += 1
        elif result != mavlink.MAV_RESULT_ACCEPTED:
            self.counters["denied"] += 1
        self._mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self.counters["sent"] += 1

    def _send_param(self, name: str, index: int) -> None:
        self._mav.param_value_send(name.encode(), self.params[name], MAV_PARAM_TYPE_REAL32, len(self.params), index)
        self.counters["sent"] += 1

    def _statustext(self, severity: int, text: str) -> None:
        self._mav.statustext_send(severity, text.encode()[:50])
        self.counters["sent"] += 1

    # ------------------------------------------------------------------ behaviour
    def _boot_steps(self) -> None:
        """ArduPilot's start: "ArduPilot Ready" puts a disarmed GUIDED back to STABILIZE; the estimate sets home."""
        if not self._announced_ready and self._now_s >= self._ready_at_s and self.link_up:
            self._announced_ready = True
            if not self._px4:
                self._statustext(mavlink.MAV_SEVERITY_INFO, "ArduPilot Ready")
                if self.mode == ARDU_GUIDED and not self._state().armed:
                    self.counters["boot_mode_resets"] += 1
                    self._set_mode(ARDU_STABILIZE)
        if self._home_ned is None and self.estimate_ok:
            x, y, _ = ENU_TO_NED @ self._state().position_m
            self._home_ned = np.array([x, y, 0.0])  # home on the ground below where the estimate began
        if (self._home_shift_in_flight is not None and self._armed_at_s is not None and self._home_ned is not None
                and self._now_s - self._armed_at_s >= self._home_shift_in_flight[0]):
            self._home_ned = self._home_ned - np.array([0.0, 0.0, self._home_shift_in_flight[1]])  # NED: up is -z
            self._home_shift_in_flight = None

    def _apply_timeouts(self) -> None:
        now, state = self._now_s, self._state()
        silent_s = now - self._last_setpoint_s
        if self._px4 and self.mode == PX4_OFFBOARD and silent_s > setpoint_timeout_s(self.params):
            self.counters["setpoint_timeouts"] += 1
            self._set_mode(PX4_AUTO_LOITER)
        elif not self._px4 and self._target == "velocity" and silent_s > setpoint_timeout_s(self.params):
            self.counters["setpoint_timeouts"] += 1
            self._target = None
            self.physics.hold(self.index)
        if state.armed and state.landed:
            if self._armed_on_ground_s is None:
                self._armed_on_ground_s = now
            elif now - self._armed_on_ground_s > ground_disarm_delay_s(self.params):
                self.physics.disarm(self.index)
                self._armed_on_ground_s = None
        else:
            self._armed_on_ground_s = None

    def _track_position_target(self) -> None:
        """Fly to a position target with a saturated P law on top of the vehicle's velocity loop."""
        if self._target != "position" or self.mode != self._guided_mode():
            return
        state = self._state()
        if not state.armed:
            self._target = None
            return
        velocity = POSITION_GAIN_PER_S * (self._target_position_enu - state.position_m)
        horizontal = math.hypot(velocity[0], velocity[1])
        if horizontal > MAX_HORIZONTAL_SPEED_MPS:
            velocity[:2] *= MAX_HORIZONTAL_SPEED_MPS / horizontal
        velocity[2] = max(-MAX_VERTICAL_SPEED_MPS, min(MAX_VERTICAL_SPEED_MPS, velocity[2]))
        self.physics.set_velocity_command(self.index, velocity, self._target_yaw_rate_enu)


def _param_name(raw) -> str:
    """PARAM_* param_id: up to 16 chars, NUL-padded; pymavlink gives str or bytes."""
    text = raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)
    return text.split("\x00", 1)[0]
