"""Key expressions of a swarm: the one place that spells `zf/<swarm>/...`."""

from __future__ import annotations

import re

_SWARM_RE = re.compile(r"^[A-Za-z0-9_\-]+$")


class Keys:
    """Key expressions under `zf/<swarm>/` (DESIGN.md, "Processes and data flow")."""

    def __init__(self, swarm: str) -> None:
        if not _SWARM_RE.match(swarm):
            raise ValueError(f"swarm name must match [A-Za-z0-9_-]+: got {swarm!r}")
        self.swarm = swarm
        self.prefix = f"zf/{swarm}"

    # world
    def world_clock(self) -> str:
        return f"{self.prefix}/world/clock"

    def world_truth(self) -> str:
        return f"{self.prefix}/world/truth"

    def world_status(self) -> str:
        return f"{self.prefix}/world/status"

    # vehicles
    def vehicle_state(self, i: int | str) -> str:
        return f"{self.prefix}/vehicle/{i}/state"

    def vehicle_camera(self, i: int | str) -> str:
        return f"{self.prefix}/vehicle/{i}/camera"

    def vehicle_camera_jpeg(self, i: int | str) -> str:
        return f"{self.prefix}/vehicle/{i}/camera_jpeg"

    def vehicle_detections(self, i: int | str) -> str:
        """Agent i -> the record and the view (vision): the markers its perception used in each frame
        (DetectionsMsg)."""
        return f"{self.prefix}/vehicle/{i}/detections"

    def vehicle_sense(self, i: int | str) -> str:
        return f"{self.prefix}/vehicle/{i}/sense"

    def vehicle_cmd(self, i: int | str) -> str:
        return f"{self.prefix}/vehicle/{i}/cmd"

    def vehicle_mavlink_cmd(self, i: int | str) -> str:
        """Agent i -> the record: a copy of each setpoint its MAVLink link sends its autopilot (CommandMsg)."""
        return f"{self.prefix}/vehicle/{i}/mavlink_cmd"

    def vehicle_reported(self, i: int | str) -> str:
        """Agent i -> the world (world.vehicles = external): the state its own autopilot reports, in the swarm frame
        (VehicleStateMsg), which the world measures from as a motion-capture system would."""
        return f"{self.prefix}/vehicle/{i}/reported"

    # batches: the vehicles first..last (one agent process's) in one message per step each way
    def batch_state(self, first: int, last: int) -> str:
        """World -> agents: every state and sense of vehicles first..last (VehicleBatchMsg)."""
        return f"{self.prefix}/batch/{first}-{last}/state"

    def batch_cmd(self, first: int, last: int) -> str:
        """Agents -> world: the setpoints of vehicles first..last since the last batch (CommandBatchMsg)."""
        return f"{self.prefix}/batch/{first}-{last}/cmd"

    def batch_share(self, first: int, last: int) -> str:
        """Agents first..last of one process -> their neighbours: every share of one tick (ShareBatchMsg)."""
        return f"{self.prefix}/batch/{first}-{last}/share"

    def batch_span(self, key: str) -> tuple[int, int] | None:
        """(first, last) of a batch key ('zf/s/batch/0-49/cmd' -> (0, 49)), or None."""
        parts = key.split("/")
        try:
            first, last = parts[parts.index("batch", 2) + 1].split("-")
            return int(first), int(last)
        except (ValueError, IndexError):
            return None

    # agents
    def agent_share(self, i: int | str) -> str:
        return f"{self.prefix}/agent/{i}/share"

    def agent_status(self, i: int | str) -> str:
        return f"{self.prefix}/agent/{i}/status"

    def agent_alive(self, i: int | str) -> str:
        """Liveliness token key of agent i."""
        return f"{self.prefix}/agent/{i}"

    # the carrying run: three manipulators, their formation brain and the world, in lockstep
    def carry_state(self) -> str:
        """World -> brain, robots and supervisor, every step: motion capture and the arms' state (CarryStateMsg)."""
        return f"{self.prefix}/world/carry_state"

    def carry_brain_cmd(self, i: int | str) -> str:
        """Brain -> robot i: its command for the current step (ManipulatorCmdMsg)."""
        return f"{self.prefix}/agent/{i}/carry_cmd"

    def carry_cmd(self, i: int | str) -> str:
        """Robot i -> world: the command it relays, stopped when stale ('*': every robot's) (ManipulatorCmdMsg)."""
        return f"{self.prefix}/vehicle/{i}/carry_cmd"

    # operator
    def ops(self, name: str) -> str:
        return f"{self.prefix}/ops/{name}"

    def everything(self) -> str:
        return f"{self.prefix}/**"

    def recorded(self, cameras: bool = False) -> list[str]:
        """Non-overlapping key expressions covering every key, without vehicle/*/camera unless `cameras`."""
        p = self.prefix
        # camera_jpeg: a camera link's frames, published only when its agent records them (--record-camera)
        vehicle = [f"{p}/vehicle/*/{kind}" for kind in ("state", "sense", "cmd", "mavlink_cmd", "reported",
                                                        "camera_jpeg", "detections")]
        if cameras:
            vehicle = [f"{p}/vehicle/**"]
        return [f"{p}/world/**", *vehicle, f"{p}/batch/**", f"{p}/agent/**", f"{p}/ops/**"]

    def index_in(self, key: str, kind: str) -> int | None:
        """The integer after `kind/` in `key` (e.g. kind='agent' in 'zf/s/agent/3/share' -> 3), or None."""
        parts = key.split("/")
        try:
            pos = parts.index(kind, 2)
            return int(parts[pos + 1])
        except (ValueError, IndexError):
            return None
