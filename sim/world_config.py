"""What the world process needs, built by deploy/ from a scenario (no MuJoCo import here)."""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, field

from transport.session import SessionConfig

WATCHDOG_S = 0.5  # a vehicle whose command stream is silent this long (sim time) holds position (thesis §4.4.1)


@dataclass(frozen=True)
class WorldConfig:
    """Everything the world needs, built by deploy/ from a scenario. Positions ENU metres."""

    swarm: str
    vehicle: str                                   # point | quadrotor
    initial_positions_m: tuple[tuple[float, float, float], ...]
    neighbours: tuple[tuple[int, ...], ...]        # per agent: whom it measures
    range_pairs: frozenset[tuple[int, int]] = frozenset()
    control_period_s: float = 0.05
    physics_hz: float = 500.0
    duration_s: float = 30.0
    lockstep: bool = True
    bearing_noise_rad: float = 0.0
    range_noise_rel: float = 0.0
    seed: int = 0
    lockstep_deadline_s: float = 1.0               # wall time to wait for a step's commands
    watchdog_s: float = WATCHDOG_S
    marker_radius_m: float = 0.1
    session: SessionConfig = field(default_factory=SessionConfig)
    mavlink_endpoints: tuple[str, ...] = ()        # per vehicle: the URL its simulated autopilot sends to
    autopilot: str = "ardupilot"

    @property
    def count(self) -> int:
        return len(self.initial_positions_m)


def marker_colour(i: int, count: int) -> tuple[float, float, float, float]:
    """A distinct hue per vehicle (HSV wheel), opaque."""
    r, g, b = colorsys.hsv_to_rgb((i / max(count, 1)) % 1.0, 0.9, 0.95)
    return (r, g, b, 1.0)
