"""An autopilot's recent attitudes on its own clock, and the attitude at an instant among them.

A measurement in the body frame (a bearing) is rotated to the world with the attitude of its own instant. Over
MAVLink the attitude comes as ATTITUDE messages stamped with the autopilot's time_boot_ms, at a rate and phase of
their own: the newest one when a tick runs is up to a period away from the measurement's instant. Measured on the
family's N=7 MAVLink member (main at 9858feb, recorded run): near the formation the quadrotors' tilt rates reach
100-300 deg/s, so the newest attitude was off by up to 13 deg; the wrong world bearings drove a tilt that made them
wronger (bursts of every edge to 1.5-3 deg). With the measurement stamped on the autopilot's clock
(SenseMsg.vehicle_time_s), `at()` gives the attitude of that instant: between two reports by interpolation on the
rotation between them (slerp), after the newest by integrating its body rates for at most MAX_EXTRAPOLATION_S.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy.spatial.transform import Rotation

KEPT = 16  # reports: 0.3 s at 50 Hz
MAX_EXTRAPOLATION_S = 0.05  # past the newest report, integrate its rates this far at most (then: None)
MAX_EARLIER_S = 0.02  # before the oldest report kept: take the oldest this close (then: None)
SAME_INSTANT_S = 0.0015  # time_boot_ms has 1 ms steps: a report this close is the instant's own


class AttitudeHistory:
    """`add(time_s, R_world_body, body_rates_rps)` in the order of the autopilot's clock; `at(time_s)`."""

    def __init__(self, kept: int = KEPT) -> None:
        self._reports: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=kept)

    def clear(self) -> None:
        self._reports.clear()

    @property
    def newest_s(self) -> float:
        """The newest report's instant (-1.0: none yet)."""
        return self._reports[-1][0] if self._reports else -1.0

    def add(self, time_s: float, rotation_world_body: np.ndarray, body_rates_rps: np.ndarray) -> None:
        if self._reports and time_s <= self._reports[-1][0]:
            if time_s == self._reports[-1][0]:
                self._reports[-1] = (time_s, rotation_world_body, body_rates_rps)
            return  # older than the newest: the link drops reordered reports before they come here
        self._reports.append((time_s, rotation_world_body, body_rates_rps))

    def at(self, time_s: float) -> np.ndarray | None:
        """R_world_body at `time_s` on the autopilot's clock, or None when no report kept is near enough."""
        reports = self._reports
        if not reports:
            return None
        newest_s, newest, rates = reports[-1]
        if time_s >= newest_s - SAME_INSTANT_S:
            ahead_s = time_s - newest_s
            if ahead_s <= SAME_INSTANT_S:
                return newest
            if ahead_s > MAX_EXTRAPOLATION_S:
                return None
            # body rates: R(t + dt) = R(t) exp([w]x dt)
            return newest @ Rotation.from_rotvec(np.asarray(rates, dtype=float) * ahead_s).as_matrix()
        later_s, later = newest_s, newest
        for earlier_s, earlier, _ in reversed(reports):
            if earlier_s <= time_s:
                if time_s - earlier_s <= SAME_INSTANT_S:
                    return earlier
                if later_s - time_s <= SAME_INSTANT_S:
                    return later
                fraction = (time_s - earlier_s) / (later_s - earlier_s)
                between = Rotation.from_matrix(earlier.T @ later).as_rotvec()
                return earlier @ Rotation.from_rotvec(fraction * between).as_matrix()
            later_s, later = earlier_s, earlier
        oldest_s, oldest, _ = reports[0]
        return oldest if oldest_s - time_s <= MAX_EARLIER_S else None
