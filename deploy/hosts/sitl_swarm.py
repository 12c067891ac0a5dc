"""`zenflock run SCENARIO --sitl ARDUCOPTER`: one ArduCopter SITL per agent for a run with `world.vehicles = external`.

Instance i of the run gets a free SITL instance number N (`-I N`: its SERIAL0 on TCP 5760 + 10 N, reached on 127.0.0.1
only), `--sysid i + 1`, `--home` at its start position's ground point in the swarm frame around `world.origin` (so each
autopilot's HOME_POSITION places it where the scenario starts it), and its own temporary working directory. The agents
connect, wait for a position estimate, take off to their start heights and fly; after the run they land, and every
instance is reaped (SIGTERM, then SIGKILL) with its log kept in the run's logs folder.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agent.links.swarm_frame import geodetic_from_enu
from deploy.hosts.sitl import SitlInstance, free_instance, serial0_port


@dataclass
class SitlSwarm:
    """The instances of one run: numbers picked when the run is planned (their URLs go into the scenario), started
    by the supervisor before the agents, stopped after them."""

    binary: Path
    instances: list[int]
    running: list[SitlInstance] = field(default_factory=list)
    _root: Path | None = None

    @classmethod
    def pick(cls, binary: Path, count: int) -> "SitlSwarm":
        """`count` free instance numbers (their SERIAL0 ports not held by anyone)."""
        numbers: list[int] = []
        for _ in range(count):
            numbers.append(free_instance(numbers[-1] + 1 if numbers else 0))
        return cls(Path(binary), numbers)

    @property
    def urls(self) -> list[str]:
        return [f"tcp:127.0.0.1:{serial0_port(n)}" for n in self.instances]

    def start(self, initial_positions_m: np.ndarray, origin: tuple[float, float, float]) -> None:
        """Start every instance at its start position's ground point (yaw 0: facing north)."""
        self._root = Path(tempfile.mkdtemp(prefix="zenflock-sitl-"))
        for i, (n, position) in enumerate(zip(self.instances, np.asarray(initial_positions_m, dtype=float))):
            lat, lon, alt = geodetic_from_enu((position[0], position[1], 0.0), origin)
            self.running.append(SitlInstance.start(self.binary, self._root / f"sitl{i}", instance=n,
                                                   system_id=i + 1, home=(lat, lon, alt, 0.0)))

    def dead(self) -> list[tuple[int, str]]:
        """(agent, log tail) of every instance that has exited."""
        return [(i, s.log_tail(800)) for i, s in enumerate(self.running) if s.process.poll() is not None]

    def stop(self, logs_dir: Path | None = None) -> None:
        """Reap every instance and remove its working directory, keeping its log as logs/sitl-<i>.log."""
        for i, instance in enumerate(self.running):
            instance.stop()
            if logs_dir is not None:
                log = instance.workdir / "arducopter.log"
                if log.is_file():
                    logs_dir.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(log, logs_dir / f"sitl-{i}.log")
        self.running = []
        if self._root is not None:
            shutil.rmtree(self._root, ignore_errors=True)
            self._root = None


def sitl_swarm_for_run(binary: Path, scenario) -> SitlSwarm:
    """`--sitl ARDUCOPTER`: instance numbers for one SITL per agent; refuses a scenario whose vehicles are simulated
    and a binary that is not ArduCopter SITL, with one line."""
    import os
    from deploy.hosts.sitl import copter_defaults
    from deploy.user_errors import UsageError
    if scenario.world.vehicles != "external":
        raise UsageError("--sitl flies ArduCopter SITL copters: the scenario needs world.vehicles = \"external\" "
                         "(and agents.link = \"mavlink\")")
    if not (binary.is_file() and os.access(binary, os.X_OK)):
        raise UsageError(f"--sitl: {binary} is not an executable ArduCopter SITL binary")
    try:
        copter_defaults(binary)
    except ValueError as exc:
        raise UsageError(f"--sitl: {exc}") from None
    return SitlSwarm.pick(binary, scenario.agents.count)
