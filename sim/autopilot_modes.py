"""The flight modes the simulated autopilots know: ArduCopter and PX4 custom_mode numbers (HEARTBEAT, SET_MODE)."""

from __future__ import annotations

AUTOPILOTS = ("ardupilot", "px4")
# ArduCopter custom modes the endpoint simulates.
ARDU_STABILIZE, ARDU_GUIDED, ARDU_LOITER, ARDU_LAND, ARDU_BRAKE = 0, 4, 5, 9, 17
ARDU_MODES = (ARDU_STABILIZE, ARDU_GUIDED, ARDU_LOITER, ARDU_LAND, ARDU_BRAKE)


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4 packs its modes into custom_mode as main << 16 | sub << 24."""
    return (main_mode << 16) | (sub_mode << 24)


PX4_POSCTL = px4_custom_mode(3)
PX4_AUTO_LOITER = px4_custom_mode(4, 3)
PX4_AUTO_LAND = px4_custom_mode(4, 6)
PX4_OFFBOARD = px4_custom_mode(6)
PX4_MODES = (PX4_POSCTL, PX4_AUTO_LOITER, PX4_AUTO_LAND, PX4_OFFBOARD)
