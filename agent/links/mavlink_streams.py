"""The telemetry a MAVLink adapter asks its autopilot for, as a ground station does, and what it hears of its health.

ArduPilot streams nothing but HEARTBEAT until a ground station asks (measured on ArduCopter SITL, issue 16): the
adapter sends MAV_CMD_SET_MESSAGE_INTERVAL for each message it needs, one at a time (a COMMAND_ACK does not say
which message it answers), and falls back to REQUEST_DATA_STREAM when the autopilot refuses or never answers.
A FAILED answer means "no such stream here" (PX4 for EKF_STATUS_REPORT, measured on PX4 SITL): that message is
skipped, the others still asked. It asks again after a reboot (the autopilot forgets) and after a link loss. `PositionEstimate` reads
EKF_STATUS_REPORT (ArduPilot arms in GUIDED only with flag 0x10, an absolute horizontal position) and STATUSTEXT
prearm failures, for the adapter's status reason.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: MAVLink 2 framing

import math  # noqa: E402
from dataclasses import dataclass  # noqa: E402

from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink

# The messages the adapter flies on and places the vehicle with, at the rates it asks (Hz).
STREAM_RATES_HZ = {
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 25.0,
    # ATTITUDE at twice the control rate: an attitude of each measurement's instant, or one close on each side of it
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
}
# The fallback: ArduPilot's stream groups that carry the messages above (GCS_MAVLink's STREAM_*), at rates in Hz.
DATA_STREAM_RATES_HZ = {
    mavlink.MAV_DATA_STREAM_POSITION: 25,        # LOCAL_POSITION_NED, GLOBAL_POSITION_INT
    mavlink.MAV_DATA_STREAM_EXTRA1: 50,          # ATTITUDE
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: 2,  # SYS_STATUS
    mavlink.MAV_DATA_STREAM_EXTRA3: 2,           # EKF_STATUS_REPORT, EXTENDED_SYS_STATE
}
ACK_TIMEOUT_S = 1.0
MAX_ATTEMPTS = 3
DATA_STREAM_RESEND_S = 2.0  # REQUEST_DATA_STREAM has no ACK: sent again while ATTITUDE has not come
SILENT_RESTART_S = 2.0  # ATTITUDE asked for but silent this long while HEARTBEATs come: ask again (a quick reboot)
REBOOT_BACKSTEP_S = 1.0  # time_boot_ms that goes back this far means the autopilot restarted
EKF_POS_HORIZ_ABS = 0x10  # EKF_STATUS_FLAGS: ArduPilot's "Need Position Estimate" until set
PREARM_CHECK = mavlink.MAV_SYS_STATUS_PREARM_CHECK  # SYS_STATUS health: PX4 sets it when it can arm in its mode
SENSOR_NAMES = {bit: entry.name.removeprefix("MAV_SYS_STATUS_").removeprefix("SENSOR_").lower()
                for bit, entry in mavlink.enums["MAV_SYS_STATUS_SENSOR"].items()
                if bit != PREARM_CHECK and entry.name.startswith("MAV_SYS_STATUS_")}
PREARM_PREFIXES = ("PreArm:", "Arm:", "Preflight Fail", "Arming denied")  # ArduPilot's, then PX4's refusals


class StreamRequests:
    """Asks for STREAM_RATES_HZ with SET_MESSAGE_INTERVAL, one message at a time; REQUEST_DATA_STREAM if refused.

    `send_command(command, params)` sends one COMMAND_LONG to the autopilot, `send_data_stream(stream, rate_hz)` one
    REQUEST_DATA_STREAM. Call `start` on the autopilot's first HEARTBEAT (and after a reboot or link loss), `poll`
    often, `on_ack` with every COMMAND_ACK for MAV_CMD_SET_MESSAGE_INTERVAL and `on_message` with each message kind.
    """

    def __init__(self, send_command, send_data_stream) -> None:
        self._send_command = send_command
        self._send_data_stream = send_data_stream
        self._pending: list[int] = []
        self._attempts = 0
        self._ack_deadline_s = math.inf
        self.fallback = False  # the autopilot refused or ignored SET_MESSAGE_INTERVAL: data streams asked instead
        self._next_data_stream_s = math.inf
        self._attitude_seen = False
        self._last_attitude_s = -math.inf
        self._started_s = -math.inf
        self.requests = 0  # times start() ran: the first HEARTBEAT, then each reboot / link loss
        self.accepted = 0  # SET_MESSAGE_INTERVAL requests the autopilot accepted
        self.refused: list[int] = []  # message ids it answered FAILED for (it has no such stream)
        self.silent_restarts = 0

    @property
    def done(self) -> bool:
        return not self._pending and not (self.fallback and not self._attitude_seen)

    def start(self, now_s: float) -> None:
        self.requests += 1
        self._started_s = now_s
        self._pending = list(STREAM_RATES_HZ)
        self.refused = []
        self._attempts, self._ack_deadline_s = 0, -math.inf  # send the first at the next poll
        self._attitude_seen = False
        if self.fallback:
            self._pending = []
            self._next_data_stream_s = now_s

    def poll(self, now_s: float, link_up: bool = True) -> None:
        if (link_up and self.done and now_s - max(self._last_attitude_s, self._started_s) > SILENT_RESTART_S):
            self.silent_restarts += 1  # the autopilot restarted between two HEARTBEATs and forgot what we asked
            self.start(now_s)
        if self._pending and now_s > self._ack_deadline_s:
            if self._attempts >= MAX_ATTEMPTS:
                self._fall_back(now_s)  # never answered: an autopilot or router that does not know the command
            else:
                message_id = self._pending[0]
                interval_us = 1.0e6 / STREAM_RATES_HZ[message_id]
                self._send_command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (float(message_id), interval_us))
                self._attempts += 1
                self._ack_deadline_s = now_s + ACK_TIMEOUT_S
        if self.fallback and not self._attitude_seen and now_s >= self._next_data_stream_s:
            self._next_data_stream_s = now_s + DATA_STREAM_RESEND_S
            for stream, rate_hz in DATA_STREAM_RATES_HZ.items():
                self._send_data_stream(stream, rate_hz)

    def on_ack(self, result: int, now_s: float) -> None:
        if not self._pending or self._attempts == 0:
            return  # a late answer to a request already retried or given up
        if result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_FAILED):
            if result == mavlink.MAV_RESULT_ACCEPTED:
                self.accepted += 1
            else:  # "cannot stream that one": PX4 for EKF_STATUS_REPORT (ArduPilot's dialect); ask for the next
                self.refused.append(self._pending[0])
            self._pending.pop(0)
            self._attempts, self._ack_deadline_s = 0, -math.inf
        elif result != mavlink.MAV_RESULT_IN_PROGRESS:
            self._fall_back(now_s)  # UNSUPPORTED, DENIED: ask the old way, for every group at once

    def on_message(self, kind: str, now_s: float) -> None:
        if kind == "ATTITUDE":
            self._attitude_seen, self._last_attitude_s = True, now_s

    def _fall_back(self, now_s: float) -> None:
        self.fallback, self._pending = True, []
        self._next_data_stream_s = now_s


@dataclass
class PositionEstimate:
    """Whether the autopilot has a position to fly on (and, PX4, passes its arming checks), and the last prearm
    refusal it gave (STATUSTEXT).

    PX4 streams LOCAL_POSITION_NED from boot, valid or not, and sends no EKF_STATUS_REPORT: what says it can arm is
    SYS_STATUS's PREARM_CHECK health bit (PX4 sets it when its arming checks pass for the mode it is in; measured on
    PX4 SITL, issue 33: arming before it is refused TEMPORARILY_REJECTED). `needs_prearm_check` (the PX4 profile)
    makes `ready` wait for it; the sensors SYS_STATUS reports enabled but unhealthy say what PX4 still waits for.
    """

    ekf_flags: int | None = None  # EKF_STATUS_REPORT.flags; None before the first (PX4 and older endpoints send none)
    local_position: bool = False  # LOCAL_POSITION_NED has come (ArduPilot sends it once the EKF has an origin)
    prearm_text: str = ""  # the last "PreArm: ..." / "Arm: ..." / "Preflight Fail: ..." STATUSTEXT, until armed
    needs_prearm_check: bool = False
    prearm_check: bool | None = None  # SYS_STATUS PREARM_CHECK health; None before the first SYS_STATUS
    unhealthy: tuple[str, ...] = ()  # SYS_STATUS sensors enabled but not healthy, by name

    @property
    def ready(self) -> bool:
        if self.needs_prearm_check and not self.prearm_check:
            return False
        if self.ekf_flags is not None:
            return bool(self.ekf_flags & EKF_POS_HORIZ_ABS) and self.local_position
        return self.local_position

    def on_sys_status(self, enabled: int, health: int) -> None:
        self.prearm_check = bool(health & PREARM_CHECK)
        self.unhealthy = tuple(name for bit, name in SENSOR_NAMES.items() if enabled & bit and not health & bit)

    def reset(self) -> None:
        """The autopilot restarted: nothing it said before holds."""
        self.ekf_flags, self.local_position, self.prearm_text = None, False, ""
        self.prearm_check, self.unhealthy = None, ()

    def waiting_reason(self) -> str:
        if self.ready:
            return ""
        if not self.local_position:
            return "waiting for a position estimate (no LOCAL_POSITION_NED yet)"
        if self.needs_prearm_check and not self.prearm_check:
            if self.prearm_check is None:
                return "waiting for the autopilot's arming checks (no SYS_STATUS yet)"
            unhealthy = f"; unhealthy: {', '.join(self.unhealthy)}" if self.unhealthy else ""
            return f"waiting for the autopilot's arming checks (SYS_STATUS prearm check not passed{unhealthy})"
        return f"waiting for a position estimate (EKF flags 0x{self.ekf_flags:04x}, need 0x{EKF_POS_HORIZ_ABS:02x})"


def is_prearm_text(text: str) -> bool:
    return text.startswith(PREARM_PREFIXES)
