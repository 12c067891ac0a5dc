"""MAVLink 2 signing on the adapter's link: the swarm's key given to the autopilot (SETUP_SIGNING), every packet signed.

ArduPilot stores a key it gets by SETUP_SIGNING (only while disarmed), then signs what it sends and drops unsigned or
wrongly signed packets on every link but its first (SERIAL0, "USB, assumed secure"), answering nothing. So the
adapter sends SETUP_SIGNING (itself signed, as everything it sends) until a correctly signed message comes back from
its autopilot; from then on it refuses unsigned packets too. PX4 (main, 2026-03) has no signing: its profile
refuses the option (agent/links/mavlink_commands.py, AutopilotProfile.signing).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: MAVLink 2 framing

import math  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink

KEY_BYTES = 32
SETUP_PERIOD_S = 1.0  # SETUP_SIGNING has no answer: sent again this often until a signed message comes back
SIGNING_EPOCH_S = 1420070400  # MAVLink signing timestamps count 10 µs units from 2015-01-01 00:00 UTC


def signing_timestamp(now_unix_s: float | None = None) -> int:
    """The MAVLink 2 signing timestamp (10 µs units since 2015-01-01) of `now_unix_s` (default: now)."""
    now = time.time() if now_unix_s is None else now_unix_s
    return int(max(0.0, now - SIGNING_EPOCH_S) * 100_000)


def read_signing_key(path: Path) -> bytes:
    """A key file of `zenflock keys` (64 hex digits); ValueError naming the file otherwise."""
    try:
        text = Path(path).read_text().strip()
    except OSError as exc:
        raise ValueError(f"MAVLink signing key {path}: cannot read it: {exc.strerror or exc}") from None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise ValueError(f"MAVLink signing key {path}: must be {KEY_BYTES * 2} hex digits")
    return key


class LinkSigning:
    """Signs what one pymavlink MAVLink object sends and checks what it parses; hands the key to the autopilot.

    `send_setup(key, timestamp)` sends one SETUP_SIGNING to the autopilot. Call `poll(now, armed)` often and
    `on_message(msg, from_autopilot)` with each message parsed.
    """

    def __init__(self, mav, key: bytes, send_setup) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"signing key must be {KEY_BYTES} bytes: got {len(key)}")
        self.key = bytes(key)
        self._mav = mav
        self._send_setup = send_setup
        self.confirmed = False  # a correctly signed message came from the autopilot: it holds our key
        self.setups_sent = 0
        self._next_setup_s = -math.inf
        signing = mav.signing
        signing.secret_key = self.key
        signing.sign_outgoing = True
        signing.link_id = 0
        signing.timestamp = signing_timestamp()
        signing.allow_unsigned_callback = self._allow_unsigned

    @property
    def refused(self) -> int:
        """Packets dropped for a missing or wrong signature since the autopilot took the key."""
        return int(self._mav.signing.reject_count)

    def _allow_unsigned(self, mav, message_id: int) -> bool:
        """Before the autopilot has our key it sends unsigned: heard, to set it up; afterwards refused."""
        return not self.confirmed

    def poll(self, now_s: float, armed: bool) -> None:
        if self.confirmed or armed or now_s < self._next_setup_s:
            return  # ArduPilot refuses a key while armed
        self._next_setup_s = now_s + SETUP_PERIOD_S
        self._send_setup(self.key, signing_timestamp())
        self.setups_sent += 1

    def on_message(self, msg, from_autopilot: bool) -> None:
        if from_autopilot and not self.confirmed and msg.get_signed():
            self.confirmed = True
            self._mav.signing.reject_count = 0  # what came unsigned before the key is not a refusal

    def waiting_reason(self) -> str:
        if self.confirmed:
            return ""
        return (f"setting up MAVLink 2 signing ({self.setups_sent} SETUP_SIGNING sent, no signed message from the "
                "autopilot yet)")
