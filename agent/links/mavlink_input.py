"""The input half of the MAVLink adapter: each message from the autopilot taken into the vehicle's state and health.

What is counted `rejected`: only a message from our own autopilot with a value we cannot use (non-finite). Telemetry
that beats the first HEARTBEAT, other systems on the link (a router, a second ground station) and dialects we do not
know are normal traffic, kept apart in `stats`.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: MAVLink 2 framing

import logging  # noqa: E402
import math  # noqa: E402

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from agent.links.mavlink_streams import REBOOT_BACKSTEP_S, is_prearm_text  # noqa: E402
from agent.links.readings import VehicleReading  # noqa: E402
from agent.links.swarm_frame import local_origin_in_swarm_enu  # noqa: E402

mavlink = mavutil.mavlink
log = logging.getLogger("agent.links.mavlink")
SOURCE_SYSTEM = 245  # the adapter's system id, as MAVSDK's ground station uses

ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # its own inverse
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])  # its own inverse


def rotation_enu_flu(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Body (FLU) -> world (ENU) rotation from ATTITUDE's NED/FRD ZYX Euler angles."""
    r_ned_frd = Rotation.from_euler("ZYX", [yaw_rad, pitch_rad, roll_rad]).as_matrix()
    return ENU_TO_NED @ r_ned_frd @ FLU_TO_FRD


_TEXT = frozenset(range(0x20, 0x7F)) | {0x09, 0x0A, 0x0D}


def _console_text(msg) -> bool:
    """Bytes that were never MAVLink: printable text before any frame start (pymavlink's "Bad prefix"), as the
    firmware's console prints on a port it shares with MAVLink. A frame that fails its CRC is not this."""
    data = bytes(getattr(msg, "data", b""))
    return getattr(msg, "reason", "") == "Bad prefix" and bool(data) and all(b in _TEXT for b in data)


class TelemetryInput:
    """A mixin of MavlinkVehicle: `_handle(msg, now)` for each message; it sets up everything it uses."""

    def _frame_follows_home(self) -> bool:
        """In its own frame (local_frame), whether the frame's origin moves to a new HOME_POSITION: until armed with
        a home known. PX4 sets its home when it arms, then moves its altitude in flight (issue 33), which would move
        every reported height with it."""
        return not (self.armed and self._frame_origin is not None)

    def _handle(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if getattr(msg, "reason", "") == "Invalid signature":
                self.stats["signature_refused"] += 1  # signing on: unsigned or wrongly signed, dropped (not ours)
                return
            if _console_text(msg):  # ArduPilot's SERIAL0 is its console too: boot text ("Init ArduCopter ...")
                self.stats["console_text"] += 1
                return
            self.counters.decode_errors += 1
            self.stats["bad_data"] += 1
            return
        if kind.startswith("UNKNOWN_"):
            self.stats["unknown"] += 1  # valid MAVLink of a dialect we do not speak: not ours to refuse
            return
        source = msg.get_srcSystem()
        if self.system_id is None and kind == "HEARTBEAT" and self._is_autopilot(msg):
            self.system_id, self.component_id = source, msg.get_srcComponent()
            self.streams.start(now)
        if self.system_id is None:
            self.stats["before_heartbeat"] += 1  # telemetry that beat the first HEARTBEAT here: not a rejection
            return
        if source != self.system_id:
            self.stats["other_system"] += 1  # a ground station, a router, another vehicle sharing the link
            return
        if self.signing is not None:
            self.signing.on_message(msg, True)
        if kind in ("LOCAL_POSITION_NED", "ATTITUDE") and not self._fresh_boot_time(msg, now):
            return
        if kind == "HEARTBEAT":
            self._on_heartbeat(msg, now)
        elif kind == "LOCAL_POSITION_NED":
            values = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
            if not all(math.isfinite(v) for v in values):
                self.counters.rejected += 1
                self.stats["non_finite"] += 1
                return
            self._position_ned = np.array(values[:3])
            self._velocity_ned = np.array(values[3:])
            self._boot_s = msg.time_boot_ms / 1000.0
            self.estimate.local_position = True
        elif kind == "ATTITUDE":
            if not all(math.isfinite(v) for v in (msg.roll, msg.pitch, msg.yaw)):
                self.counters.rejected += 1
                self.stats["non_finite"] += 1
                return
            self._rotation = rotation_enu_flu(msg.roll, msg.pitch, msg.yaw)
            p, q, r = (v if math.isfinite(v) else 0.0 for v in (msg.rollspeed, msg.pitchspeed, msg.yawspeed))
            self.attitudes.add(msg.time_boot_ms / 1000.0, self._rotation, np.array((p, -q, -r)))  # FRD -> FLU rates
        elif kind == "EXTENDED_SYS_STATE":
            self._landed_state = int(msg.landed_state)
        elif kind == "EKF_STATUS_REPORT":
            self.estimate.ekf_flags = int(msg.flags)
        elif kind == "GLOBAL_POSITION_INT":
            self.global_position = (msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
        elif kind == "HOME_POSITION":
            self.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
            home_local_enu = ENU_TO_NED @ np.array([msg.x, msg.y, msg.z])
            if not np.all(np.isfinite(home_local_enu)):
                self.counters.rejected += 1
                self.stats["non_finite"] += 1
                return
            self._home_local_enu = home_local_enu  # PX4: not its local origin (that is where its EKF began)
            if self.swarm_origin is not None:
                in_swarm = local_origin_in_swarm_enu(self.home, home_local_enu, self.swarm_origin)
                if self.local_frame:  # the reading in the autopilot's own frame, its home the origin
                    if self._frame_follows_home():
                        self._origin_enu = -home_local_enu
                        self._frame_origin = tuple((in_swarm + home_local_enu).tolist())
                else:
                    self._origin_enu = in_swarm
        elif kind == "SYS_STATUS":
            self.estimate.on_sys_status(int(msg.onboard_control_sensors_enabled),
                                        int(msg.onboard_control_sensors_health))
        elif kind == "COMMAND_ACK":
            if getattr(msg, "target_system", 0) in (0, SOURCE_SYSTEM):
                if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                    self.streams.on_ack(int(msg.result), now)
                else:
                    self._on_ack(msg, now)
        elif kind == "STATUSTEXT":
            self._on_statustext(msg.text)
        else:
            self.stats["ignored"] += 1
            return
        self.stats[kind] += 1
        self.streams.on_message(kind, now)
        self._update_reading()

    @staticmethod
    def _is_autopilot(msg) -> bool:
        return msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID and msg.type != mavlink.MAV_TYPE_GCS

    def _on_statustext(self, text: str) -> None:
        if is_prearm_text(text):
            self.estimate.prearm_text = text
            self.stats["prearm_refusals"] += 1
            log.warning("%s: %s", self.url, text)
        else:
            log.info("%s: %s", self.url, text)

    def _fresh_boot_time(self, msg, now: float) -> bool:
        """False for a message stamped before the last one (reordered); a big step back is a reboot: ask again."""
        boot_ms = int(msg.time_boot_ms)
        last, self._last_boot_ms = self._last_boot_ms, boot_ms
        if last is None or boot_ms >= last:
            return True
        if last - boot_ms < REBOOT_BACKSTEP_S * 1000.0:
            self._last_boot_ms = last
            self.stats["reordered"] += 1
            return False
        self.stats["reboots"] += 1
        log.warning("%s: the autopilot restarted (time_boot_ms %d -> %d): requesting telemetry again",
                    self.url, last, boot_ms)
        self.estimate.reset()
        self._position_ned, self._rotation, self._reading = None, None, None
        self.attitudes.clear()
        if self.streams.done:  # (not when its silence already had us asking again)
            self.streams.start(now)
        return True

    def _on_heartbeat(self, msg, now: float) -> None:
        if not self._is_autopilot(msg):
            return
        was_linked = self.link_ok(now)
        if not was_linked and self._last_heartbeat_rx > -math.inf:
            self.stats["link_restored"] += 1
            log.warning("%s: heartbeat back after a link loss", self.url)
            self.streams.start(now)  # it may have restarted while we could not hear it
        guided, mode = self.profile.guided_mode, int(msg.custom_mode)
        armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        # armed only: on the ground ArduPilot resets GUIDED to STABILIZE itself at "ArduPilot Ready", re-assert it
        if self._engage and was_linked and armed and self.mode == guided and mode != guided and not self._plan:
            self._engage = False  # someone else (a pilot, a failsafe) took the vehicle: do not fight it
            self.stats["mode_overridden"] += 1
            log.warning("%s: the autopilot left the %s guided mode (custom_mode %d); not re-engaging",
                        self.url, self.profile.name, mode)
        self._last_heartbeat_rx = now
        self.mode = mode
        self.armed = armed
        if armed:
            self.estimate.prearm_text = ""

    def _update_reading(self) -> None:
        if self._position_ned is None or self._rotation is None or self._origin_enu is None:
            return
        if self._landed_state is not None:
            landed = self._landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        else:
            landed = not self.armed
        holding = self.mode in self.profile.hold_modes or (self._stream is not None and self._stream[0] == "hold")
        self._reading = VehicleReading(-1, self._boot_s, ENU_TO_NED @ self._position_ned + self._origin_enu,
                                       ENU_TO_NED @ self._velocity_ned, self._rotation, self.armed, landed, holding,
                                       self.attitudes.newest_s, self._frame_origin)
