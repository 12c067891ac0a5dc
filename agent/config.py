"""What one agent needs to know, built by deploy/ from a scenario (agent/ never reads TOML)."""

from __future__ import annotations

from dataclasses import dataclass, field

from transport.faults import Impairment
from transport.session import SessionConfig


@dataclass(frozen=True)
class AgentConfig:
    """One robot's configuration. Positions in ENU metres; desired_positions_m is the whole formation."""

    agent_id: int
    swarm: str
    count: int
    neighbours: tuple[int, ...]
    desired_positions_m: tuple[tuple[float, float, float], ...]
    range_neighbours: tuple[int, ...] = ()
    law: str = "bearing"                 # bearing | bearing_distance
    gain: float = 1.0
    distance_gain: float = 1.0
    rate_hz: float = 20.0
    max_speed_mps: float = 1.0
    dimension: int = 2
    lockstep: bool = True
    staleness_s: float = 1.0
    land_after_link_loss_s: float = 10.0  # link-loss failsafe: hold, then land after this long
    leader_velocity_mps: tuple[float, float, float] | None = None
    impairment: Impairment = field(default_factory=Impairment)
    link_impairments: dict[tuple[int, int], Impairment] = field(default_factory=dict)
    seed: int = 0
    status_hz: float = 2.0
    lockstep_wait_s: float = 0.5         # wall-time bound on waiting for a step's inputs (< the world's deadline)
    session: SessionConfig = field(default_factory=SessionConfig)
    shared_subscriptions: bool = False   # many agents per process: one wildcard subscriber per kind of key
    vehicle_link: str = "zenoh"          # zenoh (the sim's vehicle keys) | mavlink (an autopilot)
    mavlink_url: str = ""                # e.g. udpin:127.0.0.1:14550 (we listen, the autopilot sends)
    autopilot: str = "ardupilot"         # ardupilot | px4

    def __post_init__(self) -> None:
        if not 0 <= self.agent_id < self.count:
            raise ValueError(f"agent_id must be in [0, {self.count}): got {self.agent_id}")
        if self.law not in ("bearing", "bearing_distance"):
            raise ValueError(f"law must be bearing or bearing_distance: got {self.law!r}")
        for name in ("gain", "rate_hz", "max_speed_mps", "staleness_s", "status_hz", "lockstep_wait_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0: got {getattr(self, name)}")
        if self.dimension not in (2, 3):
            raise ValueError(f"dimension must be 2 or 3: got {self.dimension}")
        if self.agent_id in self.neighbours:
            raise ValueError(f"agent {self.agent_id} lists itself as a neighbour")
        if len(self.desired_positions_m) != self.count:
            raise ValueError(f"desired_positions_m has {len(self.desired_positions_m)} rows, expected {self.count}")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def is_leader(self) -> bool:
        return self.leader_velocity_mps is not None
