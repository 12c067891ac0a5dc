"""MAVLink 2 signing in a simulated ArduPilot: the key SETUP_SIGNING gives (disarmed only), then unsigned packets dropped.

As ArduPilot does (GCS_Signing.cpp): the key applies to every peer at once, packets without a valid signature are
dropped without an answer (RADIO_STATUS excepted), what the endpoint sends is signed, and an all-zero key with a zero
timestamp turns signing off. The simulated PX4 ignores SETUP_SIGNING, as PX4's mavlink module (main, 2026-03) does.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: MAVLink 2 framing

from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink

ACCEPTED_UNSIGNED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})  # ArduPilot's accept_list


def _refuse_unsigned(mav, message_id: int) -> bool:
    return message_id in ACCEPTED_UNSIGNED


class EndpointSigning:
    """The endpoint's signing key (None: off); `apply(mav)` configures one pymavlink MAVLink object with it."""

    def __init__(self) -> None:
        self.key: bytes | None = None
        self.timestamp = 0

    def take(self, secret_key, initial_timestamp: int) -> None:
        key = bytes(int(b) & 0xFF for b in secret_key)
        if not any(key) and initial_timestamp == 0:
            self.key, self.timestamp = None, 0
        else:
            self.key, self.timestamp = key, int(initial_timestamp)

    def apply(self, mav, outgoing: bool = False) -> None:
        signing = mav.signing
        if self.key is None:
            signing.secret_key, signing.sign_outgoing, signing.allow_unsigned_callback = None, False, None
            return
        signing.secret_key = self.key
        signing.allow_unsigned_callback = _refuse_unsigned
        if outgoing:
            signing.sign_outgoing, signing.link_id = True, 0
            signing.timestamp = max(signing.timestamp, self.timestamp)
