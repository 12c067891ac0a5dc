"""What a simulated autopilot streams and how often: only what ground stations asked for, as ArduPilot does.

SET_MESSAGE_INTERVAL (per message), REQUEST_DATA_STREAM (ArduPilot's stream groups) and REQUEST_MESSAGE (once) set
the schedule; HEARTBEAT goes out at 1 Hz whatever was asked. One schedule for all peers (ArduPilot keeps one per
channel). Frames: NED on the wire; GLOBAL_POSITION_INT/HOME_POSITION place the local NED origin at `origin`.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: MAVLink 2 framing

import math  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from sim.autopilot_modes import ARDU_GUIDED, ARDU_LAND, PX4_AUTO_LAND, PX4_OFFBOARD  # noqa: E402

mavlink = mavutil.mavlink

EARTH_RADIUS_M = 6378137.0
ID = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in (
    "HEARTBEAT", "SYS_STATUS", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "EXTENDED_SYS_STATE",
    "EKF_STATUS_REPORT", "HOME_POSITION", "AUTOPILOT_VERSION")}
NAMES = {v: k for k, v in ID.items()}
# What an endpoint that does not wait to be asked streams (PX4's mavlink module does, ArduPilot does not unless its
# SRn_ parameters say so), and SET_MESSAGE_INTERVAL's "0 = default rate" (Hz).
DEFAULT_RATES_HZ = {ID["LOCAL_POSITION_NED"]: 25.0, ID["ATTITUDE"]: 25.0, ID["EXTENDED_SYS_STATE"]: 5.0,
                    ID["SYS_STATUS"]: 1.0, ID["GLOBAL_POSITION_INT"]: 5.0, ID["HOME_POSITION"]: 0.5}
DEFAULT_RATE_HZ = 4.0  # SET_MESSAGE_INTERVAL with 0 for a message not in DEFAULT_RATES_HZ
# REQUEST_DATA_STREAM groups as ArduCopter fills them (GCS_MAVLink's STREAM_*).
DATA_STREAMS = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS",),
    mavlink.MAV_DATA_STREAM_POSITION: ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    mavlink.MAV_DATA_STREAM_EXTRA3: ("EKF_STATUS_REPORT", "EXTENDED_SYS_STATE"),
}
ONCE_ONLY = ("AUTOPILOT_VERSION",)  # answered to REQUEST_MESSAGE; never streamed
MAX_RATE_HZ = 50.0
FIRMWARE_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 255  # 4.7.0 (official), AUTOPILOT_VERSION.flight_sw_version
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_AHRS)
EKF_ATTITUDE_ONLY = mavlink.EKF_ATTITUDE
EKF_HEALTHY = (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_VELOCITY_VERT | mavlink.EKF_POS_HORIZ_REL
               | mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_POS_VERT_ABS | mavlink.EKF_PRED_POS_HORIZ_REL
               | mavlink.EKF_PRED_POS_HORIZ_ABS)

# ENU <-> NED swaps x and y and flips z; FLU <-> FRD flips y and z. Both are their own inverses.
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


def euler_ned_frd_rad(rotation_world_body_enu_flu: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of the FRD body in NED (ZYX Euler) from an ENU/FLU body -> world rotation."""
    r = ENU_TO_NED @ rotation_world_body_enu_flu @ FLU_TO_FRD
    roll = math.atan2(r[2, 1], r[2, 2])
    pitch = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    yaw = math.atan2(r[1, 0], r[0, 0])
    return roll, pitch, yaw


@dataclass(frozen=True)
class GeodeticOrigin:
    """The local NED origin on the Earth: latitude, longitude (deg), altitude (m above mean sea level)."""

    latitude_deg: float = -35.363262  # ArduPilot SITL's default home (CMAC)
    longitude_deg: float = 149.165237
    altitude_m: float = 584.0

    def to_global(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        """Flat-earth offset (fine over a field): (lat, lon) in degrees and altitude in metres AMSL."""
        lat = self.latitude_deg + math.degrees(north_m / EARTH_RADIUS_M)
        lon = self.longitude_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(self.latitude_deg))))
        return lat, lon, self.altitude_m - down_m


class MessageSchedule:
    """Per-message send periods; `due(now_s)` says which messages to send now (each once per period)."""

    def __init__(self, streams_on_request: bool, unknown: tuple[str, ...] = ()) -> None:
        self.unknown = unknown  # messages this firmware has no stream for (PX4: EKF_STATUS_REPORT)
        self.period_s: dict[int, float] = {ID["HEARTBEAT"]: 1.0}
        if not streams_on_request:
            self.period_s.update({m: 1.0 / hz for m, hz in DEFAULT_RATES_HZ.items()})
        self._next_s: dict[int, float] = {}
        self._once: list[int] = []

    def set_interval(self, message_id: int, interval_us: float) -> int:
        """SET_MESSAGE_INTERVAL: -1 stops it, 0 the default rate, > 0 that period (µs). A MAV_RESULT."""
        name = NAMES.get(message_id)
        if name is None or name in ONCE_ONLY or name == "HEARTBEAT" or name in self.unknown:
            return mavlink.MAV_RESULT_FAILED  # what ArduPilot and PX4 answer for a message they cannot stream
        self._set_period(message_id, interval_us)
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_period(self, message_id: int, interval_us: float) -> None:
        if interval_us < 0:
            self.period_s.pop(message_id, None)
        else:
            hz = DEFAULT_RATES_HZ.get(message_id, DEFAULT_RATE_HZ) if interval_us == 0 else 1.0e6 / interval_us
            self.period_s[message_id] = 1.0 / min(hz, MAX_RATE_HZ)
        self._next_s.pop(message_id, None)

    def request_data_stream(self, stream_id: int, rate_hz: int, start: bool) -> None:
        groups = DATA_STREAMS if stream_id == mavlink.MAV_DATA_STREAM_ALL else {stream_id: DATA_STREAMS.get(stream_id, ())}
        for names in groups.values():
            for name in names:
                self._set_period(ID[name], 1.0e6 / rate_hz if start and rate_hz > 0 else -1)

    def request_once(self, message_id: int) -> int:
        """REQUEST_MESSAGE: sent at the next `due`. A MAV_RESULT."""
        if message_id not in NAMES:
            return mavlink.MAV_RESULT_FAILED
        self._once.append(message_id)
        return mavlink.MAV_RESULT_ACCEPTED

    def due(self, now_s: float) -> list[int]:
        out, self._once = self._once, []
        for message_id, period in self.period_s.items():
            if now_s >= self._next_s.get(message_id, -math.inf):
                self._next_s[message_id] = now_s + period - 1e-9
                out.append(message_id)
        return out


class TelemetrySenders:
    """The sending half of MavlinkEndpoint: one method per message, sent when its schedule says.

    A mixin: it uses the endpoint's schedule, _mav, counters, mode, _px4, _state(), estimate_ok, origin, _home_ned,
    _now_s, _boot_s and system_id.
    """

    def _send_due(self) -> None:
        for message_id in self.schedule.due(self._now_s):
            self._senders[message_id](self)

    def _boot_ms(self) -> int:
        """time_boot_ms: since this autopilot started (a new endpoint on the same world is a rebooted one)."""
        return int((self._now_s - self._boot_s) * 1000.0) & 0xFFFFFFFF

    def _send_heartbeat(self) -> None:
        armed = self._state().armed
        base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode in (ARDU_GUIDED, PX4_OFFBOARD):
            base_mode |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if armed:
            base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        autopilot = mavlink.MAV_AUTOPILOT_PX4 if self._px4 else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        status = mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY
        self._mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, autopilot, base_mode, self.mode, status)
        self.counters["sent"] += 1

    def _send_local_position(self) -> None:
        if not self.estimate_ok and not self._px4:
            return  # ArduPilot sends LOCAL_POSITION_NED only once the EKF has an origin; PX4 from boot, valid or not
        state = self._state()
        x, y, z = ENU_TO_NED @ state.position_m
        vx, vy, vz = ENU_TO_NED @ state.velocity_world_mps
        self._mav.local_position_ned_send(self._boot_ms(), x, y, z, vx, vy, vz)
        self.counters["sent"] += 1

    def _send_attitude(self) -> None:
        state = self._state()
        roll, pitch, yaw = euler_ned_frd_rad(state.rotation_world_body)
        p, q, r = FLU_TO_FRD @ state.angular_velocity_body_rps
        self._mav.attitude_send(self._boot_ms(), roll, pitch, yaw, p, q, r)
        self.counters["sent"] += 1

    def _send_extended_sys_state(self) -> None:
        state = self._state()
        if state.landed or not state.armed:
            landed = mavlink.MAV_LANDED_STATE_ON_GROUND
        elif self.mode in (ARDU_LAND, PX4_AUTO_LAND):
            landed = mavlink.MAV_LANDED_STATE_LANDING
        else:
            landed = mavlink.MAV_LANDED_STATE_IN_AIR
        self._mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)
        self.counters["sent"] += 1

    def _send_sys_status(self) -> None:
        """PREARM_CHECK healthy once the vehicle can arm; PX4 never marks it present, and reports the position
        estimate (XY_POSITION_CONTROL) and GPS unhealthy until it has one, as PX4 SITL does."""
        prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        sensors = SENSORS | (mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL if self._px4 else 0)
        health = sensors | (prearm if self.estimate_ok else 0)
        if self._px4 and not self.estimate_ok:
            health &= ~(mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_GPS)
        present = sensors if self._px4 else sensors | prearm
        self._mav.sys_status_send(present, present | prearm, health,
                                  100, 12600, 1000, 100, 0, 0, 0, 0, 0, 0)  # 0.1 % load, 12.6 V, 10 A, 100 %
        self.counters["sent"] += 1

    def _send_global_position(self) -> None:
        if not self.estimate_ok:
            return
        state = self._state()
        north, east, down = ENU_TO_NED @ state.position_m
        lat, lon, alt = self.origin.to_global(north, east, down)
        vn, ve, vd = ENU_TO_NED @ state.velocity_world_mps
        _, _, yaw = euler_ned_frd_rad(state.rotation_world_body)
        relative = -down - (-self._home_ned[2] if self._home_ned is not None else 0.0)
        self._mav.global_position_int_send(self._boot_ms(), round(lat * 1e7), round(lon * 1e7), round(alt * 1e3),
                                           round(relative * 1e3), round(vn * 100), round(ve * 100), round(vd * 100),
                                           round(math.degrees(yaw) % 360.0 * 100) % 36000)
        self.counters["sent"] += 1

    def _send_home_position(self) -> None:
        if self._home_ned is None:
            return  # no home before the EKF has a position
        lat, lon, alt = self.origin.to_global(*self._home_ned)
        self._mav.home_position_send(round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), *self._home_ned,
                                     (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
        self.counters["sent"] += 1

    def _send_autopilot_version(self) -> None:
        self._mav.autopilot_version_send(CAPABILITIES, FIRMWARE_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                         self.system_id)
        self.counters["sent"] += 1

    def _send_ekf_status(self) -> None:
        flags = EKF_HEALTHY if self.estimate_ok else EKF_ATTITUDE_ONLY
        self._mav.ekf_status_report_send(flags, 0.05, 0.05, 0.05, 0.05, 0.0)
        self.counters["sent"] += 1

    _senders = {
        ID["HEARTBEAT"]: _send_heartbeat, ID["LOCAL_POSITION_NED"]: _send_local_position,
        ID["ATTITUDE"]: _send_attitude, ID["EXTENDED_SYS_STATE"]: _send_extended_sys_state,
        ID["SYS_STATUS"]: _send_sys_status, ID["GLOBAL_POSITION_INT"]: _send_global_position,
        ID["HOME_POSITION"]: _send_home_position, ID["AUTOPILOT_VERSION"]: _send_autopilot_version,
        ID["EKF_STATUS_REPORT"]: _send_ekf_status,
    }
