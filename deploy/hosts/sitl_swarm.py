"""`zenflock run SCENARIO --sitl ARDUCOPTER --px4 PX4_BUILD`: one firmware SITL per agent (world.vehicles = external).

Each agent flies the firmware its autopilot names (agents.autopilots, else agents.autopilot): ArduCopter SITL
(deploy/hosts/sitl.py: a free `-I N`, SERIAL0 on TCP 5760 + 10 N, `--sysid i + 1`) or PX4 with its SIH quadrotor
(deploy/hosts/px4_sitl.py: a free instance N, offboard link on UDP 14540 + N, MAV_SYS_ID N + 1). Every instance's home
is its start position's ground point in the swarm frame around `world.origin` (so its HOME_POSITION places it where
the scenario starts it), each in its own temporary working folder. The agents connect, wait until their autopilot
can arm, take off to their start heights and fly; after the run they land, and every instance is reaped (SIGTERM,
then SIGKILL) with its console log kept in the run's logs folder as sitl-<i>.log and its own flight logs (PX4's
ULog, ArduPilot's DataFlash .BIN) in logs/sitl-<i>/.

A signed ArduCopter (agents.mavlink_signing) is flown on SERIAL1 (TCP 5762 + 10 N) with SERIAL0 switched off:
ArduPilot accepts unsigned packets on SERIAL0 whatever its key ("USB, assumed secure").
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agent.links.swarm_frame import geodetic_from_enu
from deploy.hosts import px4_sitl
from deploy.hosts.sitl import SitlInstance, free_instance, serial0_port


@dataclass
class SitlSwarm:
    """The instances of one run: (firmware, number) picked when the run is planned (their URLs go into the scenario),
    started by the supervisor before the agents, stopped after them."""

    arducopter: Path | None
    px4_build: Path | None
    instances: list[tuple[str, int]]  # ("ardupilot" | "px4", instance number) per agent
    signed: bool = False  # ArduCopter on SERIAL1, SERIAL0 off
    running: list = field(default_factory=list)
    _root: Path | None = None

    @classmethod
    def pick(cls, arducopter: Path | None, px4_build: Path | None, autopilots: list[str],
             signed: bool = False) -> "SitlSwarm":
        """Free instance numbers, one per agent, of the firmware its autopilot names."""
        numbers: list[tuple[str, int]] = []
        next_free = {"ardupilot": 0, "px4": 0}
        for autopilot in autopilots:
            if autopilot == "px4":
                n = px4_sitl.free_instance(next_free["px4"])
            else:
                n = free_instance(next_free["ardupilot"])
            next_free[autopilot] = n + 1
            numbers.append((autopilot, n))
        return cls(arducopter, px4_build, numbers, signed)

    @property
    def urls(self) -> list[str]:
        out = []
        for autopilot, n in self.instances:
            if autopilot == "px4":
                out.append(f"udpin:127.0.0.1:{px4_sitl.offboard_port(n)}")
            else:
                out.append(f"tcp:127.0.0.1:{serial0_port(n) + (2 if self.signed else 0)}")
        return out

    def start(self, initial_positions_m: np.ndarray, origin: tuple[float, float, float]) -> None:
        """Start every instance at its start position's ground point (ArduCopter: yaw 0, facing north)."""
        self._root = Path(tempfile.mkdtemp(prefix="zenflock-sitl-"))
        for i, ((autopilot, n), position) in enumerate(zip(self.instances, np.asarray(initial_positions_m, float))):
            lat, lon, alt = geodetic_from_enu((position[0], position[1], 0.0), origin)
            workdir = self._root / f"sitl{i}"
            if autopilot == "px4":
                self.running.append(px4_sitl.Px4Instance.start(self.px4_build, workdir, instance=n,
                                                               home=(lat, lon, alt)))
            else:
                serials = ("none", "tcp:2") if self.signed else ()
                self.running.append(SitlInstance.start(self.arducopter, workdir, instance=n, system_id=i + 1,
                                                       home=(lat, lon, alt, 0.0), serials=serials))

    def dead(self) -> list[tuple[int, str]]:
        """(agent, log tail) of every instance that has exited."""
        return [(i, s.log_tail(800)) for i, s in enumerate(self.running) if s.process.poll() is not None]

    def stop(self, logs_dir: Path | None = None) -> None:
        """Reap every instance and remove its working directory, keeping its console log as logs/sitl-<i>.log and
        its firmware's flight logs in logs/sitl-<i>/."""
        for i, instance in enumerate(self.running):
            instance.stop()
            if logs_dir is not None:
                for name in ("arducopter.log", "px4.log"):
                    log = instance.workdir / name
                    if log.is_file():
                        logs_dir.mkdir(parents=True, exist_ok=True)
                        shutil.copyfile(log, logs_dir / f"sitl-{i}.log")
                for flight_log in instance.flight_logs():
                    (logs_dir / f"sitl-{i}").mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(flight_log, logs_dir / f"sitl-{i}" / flight_log.name)
        self.running = []
        if self._root is not None:
            shutil.rmtree(self._root, ignore_errors=True)
            self._root = None


def sitl_swarm_for_run(arducopter: Path | None, scenario, px4_build: Path | None = None) -> SitlSwarm:
    """`--sitl ARDUCOPTER` and/or `--px4 PX4_BUILD`: instance numbers for one SITL per agent; refuses a scenario whose
    vehicles are simulated, an agent whose firmware was not given, and a path that is not that firmware, in one line."""
    import os
    from deploy.hosts.sitl import copter_defaults
    from deploy.user_errors import UsageError
    flags = " / ".join(f for f, v in (("--sitl", arducopter), ("--px4", px4_build)) if v is not None)
    if scenario.world.vehicles != "external":
        raise UsageError(f"{flags} flies SITL copters: the scenario needs world.vehicles = \"external\" "
                         "(and agents.link = \"mavlink\")")
    autopilots = [scenario.agents.autopilot_of(i) for i in range(scenario.agents.count)]
    for firmware, flag, given in (("ardupilot", "--sitl ARDUCOPTER", arducopter), ("px4", "--px4 PX4_BUILD", px4_build)):
        wanting = [i for i, a in enumerate(autopilots) if a == firmware]
        if wanting and given is None:
            raise UsageError(f"agents {wanting} fly {firmware} (agents.autopilot / agents.autopilots): give {flag}")
    if arducopter is not None:
        if not (arducopter.is_file() and os.access(arducopter, os.X_OK)):
            raise UsageError(f"--sitl: {arducopter} is not an executable ArduCopter SITL binary")
        try:
            copter_defaults(arducopter)
        except ValueError as exc:
            raise UsageError(f"--sitl: {exc}") from None
    if px4_build is not None:
        why = px4_sitl.build_dir_problem(px4_build)
        if why:
            raise UsageError(f"--px4: {px4_build} is not a PX4 SITL build folder (build/px4_sitl_default): {why}")
    return SitlSwarm.pick(arducopter, px4_build, autopilots, signed=scenario.agents.mavlink_signing)
