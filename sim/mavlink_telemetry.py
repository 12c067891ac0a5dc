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

from pymavlink import mavutil  # noqa: E402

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

    def __init__(self, streams_on_request: bool) -> None:
        self.period_s: dict[int, float] = {ID["HEARTBEAT"]: 1.0}
        if not streams_on_request:
            self.period_s.update({m: 1.0 / hz for m, hz in DEFAULT_RATES_HZ.items()})
        self._next_s: dict[int, float] = {}
        self._once: list[int] = []

    def set_interval(self, message_id: int, interval_us: float) -> int:
        """SET_MESSAGE_INTERVAL: -1 stops it, 0 the default rate, > 0 that period (µs). A MAV_RESULT."""
        name = NAMES.get(message_id)
        if name is None or name in ONCE_ONLY or name == "HEARTBEAT":
            return mavlink.MAV_RESULT_FAILED  # what ArduPilot answers for a message it cannot stream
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
