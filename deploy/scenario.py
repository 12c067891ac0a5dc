"""Scenario files: the TOML schema (pydantic), loading with one-line errors that name the key path. The sections
are deploy/scenario_sections.py's; this module joins them, checks the combinations, and loads files."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Literal

from pydantic import Field, PrivateAttr, ValidationError, field_validator, model_validator

from deploy.scenario_sections import (MAX_DURATION_S, MAX_SEED, NAME_RE, SWARM_RE, AgentsSection, ControlSection,
                                      EstimationSection, FaultEntry, FormationSection, GraphSection, LeaderSection,
                                      NetworkSection, RosSection, ScenarioError, SecuritySection, SensingSection,
                                      TargetSection, WorldSection, _Section)

__all__ = ["Scenario", "ScenarioError", "load_scenario", "parse_scenario", "apply_overrides"]


class Scenario(_Section):
    name: str = Field("scenario", description="the run's folder runs/<name>: letters, digits, "
                      "'.', '_', '-', starting with a letter or digit, at most 64 characters")
    swarm: str | None = Field(None, pattern=SWARM_RE, description="the Zenoh key prefix zf/<swarm>/; default: "
                              "the name and a random suffix per run, so runs sharing a router never mix")
    seed: int = Field(0, ge=0, le=MAX_SEED, description="0 .. 2**32-1")
    duration_s: float = Field(30.0, gt=0, le=MAX_DURATION_S, description="s of sim time, (0, 86400]")
    dimension: Literal[2, 3] = 2
    mode: Literal["lockstep", "realtime"] = "lockstep"
    agents: AgentsSection = AgentsSection()
    graph: GraphSection = GraphSection()
    formation: FormationSection = FormationSection()
    sensing: SensingSection = SensingSection()
    control: ControlSection = ControlSection()
    estimation: EstimationSection = EstimationSection()
    network: NetworkSection = NetworkSection()
    leader: LeaderSection | None = None
    target: TargetSection | None = None
    security: SecuritySection = SecuritySection()
    ros: RosSection = RosSection()
    faults: list[FaultEntry] = []
    world: WorldSection = WorldSection()
    _folder: Path | None = PrivateAttr(None)  # where the file was read from: plug-ins import from there too

    @property
    def folder(self) -> Path | None:
        return self._folder

    @field_validator("name")
    @classmethod
    def _name(cls, v):
        if not re.match(NAME_RE, v):
            raise ValueError(f"must be one path component of letters, digits, '.', '_', '-', starting with a "
                             f"letter or digit, at most 64 characters: got {v!r}")
        return v

    @model_validator(mode="after")
    def _cross_checks(self):
        n = self.agents.count
        if isinstance(self.agents.initial, list) and len(self.agents.initial) != n:
            raise ValueError(f"agents.initial has {len(self.agents.initial)} points for agents.count = {n}")
        if self.formation.shape == "points" and len(self.formation.points) != n:
            raise ValueError(f"formation.points has {len(self.formation.points)} points for agents.count = {n}")
        if self.leader is not None and self.leader.agent >= n:
            raise ValueError(f"leader.agent = {self.leader.agent} but agents.count = {n}")
        for k, f in enumerate(self.faults):
            if f.agent >= n:
                raise ValueError(f"faults[{k}].agent = {f.agent} but agents.count = {n}")
            if any(not 0 <= i < n for g in f.groups for i in g):
                raise ValueError(f"faults[{k}].groups: agent id out of range for agents.count = {n}")
        if self.agents.link == "mavlink":
            if self.agents.vehicle != "quadrotor":
                raise ValueError("agents.link = mavlink needs agents.vehicle = quadrotor")
            if self.mode != "realtime":
                raise ValueError("agents.link = mavlink needs mode = realtime (autopilots keep wall time)")
            if self.agents.per_process != 1:
                raise ValueError("agents.link = mavlink needs agents.per_process = 1 (one autopilot link each)")
        self._ros_checks()
        if self.world.vehicles == "external":
            if self.agents.link != "mavlink":
                raise ValueError("world.vehicles = external needs agents.link = mavlink (autopilots fly them)")
            if self.agents.mavproxy:
                raise ValueError("agents.mavproxy: not with world.vehicles = external (the agents reach their "
                                 "autopilots at agents.mavlink_urls)")
        if self.agents.autopilots and len(self.agents.autopilots) != n:
            raise ValueError(f"agents.autopilots has {len(self.agents.autopilots)} entries for agents.count = {n}")
        if self.agents.mavlink_signing:
            if self.agents.link != "mavlink":
                raise ValueError("agents.mavlink_signing needs agents.link = mavlink")
            px4 = [i for i in range(n) if self.agents.autopilot_of(i) == "px4"]
            if px4:
                raise ValueError(f"agents.mavlink_signing: PX4 does not check MAVLink 2 signatures (it ignores "
                                 f"SETUP_SIGNING), agents {px4} fly PX4; sign ArduPilot swarms only")
        if self.agents.mavlink_urls and len(self.agents.mavlink_urls) != n:
            raise ValueError(f"agents.mavlink_urls has {len(self.agents.mavlink_urls)} URLs for agents.count = {n}")
        for i in self.agents.static:
            if not 0 <= i < n:
                raise ValueError(f"agents.static: agent {i} but agents.count = {n}")
        vision = self.sensing.mode == "vision"
        if self.control.law == "ibvr" and not vision:
            raise ValueError("control.law = ibvr needs sensing.mode = vision (it regulates apparent areas)")
        if vision and self.sensing.camera_hz > self.control.rate_hz:
            raise ValueError(f"sensing.camera_hz = {self.sensing.camera_hz} exceeds control.rate_hz = "
                             f"{self.control.rate_hz}")
        if self.target is not None and self.world.vehicles == "external":
            raise ValueError("[target] with world.vehicles = external: the external world simulates no target (a "
                             "real one would be a body of the motion-capture system, which it does not read)")
        if vision and self.agents.per_process != 1:
            raise ValueError("sensing.mode = vision needs agents.per_process = 1 (perception is per process)")
        if any(f.kind == "hide" for f in self.faults) and not vision:
            raise ValueError("faults: hide needs sensing.mode = vision")
        for i in self.agents.mavproxy:
            if not 0 <= i < n:
                raise ValueError(f"agents.mavproxy: agent {i} but agents.count = {n}")
        if self.estimation.position == "bearing_distance" and not self.sensing.range_edges:
            raise ValueError("estimation.position = bearing_distance needs sensing.range_edges")
        if self.estimation.target != "none" and self.target is None:
            raise ValueError(f"estimation.target = {self.estimation.target} needs a [target] section")
        if self.target is not None and self.target.rate_hz > self.control.rate_hz:
            raise ValueError(f"target.rate_hz = {self.target.rate_hz} exceeds control.rate_hz = {self.control.rate_hz}")
        if self.control.follow == "target" and self.estimation.target == "none":
            raise ValueError("control.follow = target needs estimation.target = kcf or local_kf (its own estimate)")
        if self.estimation.target != "none" and self.estimation.frame == "local":
            # the target is measured relative to each robot (body-frame bearing and range) and placed with its own
            # estimates: in local frames only a common frame, rotation and position, puts every robot's in one place
            if self.estimation.rotation != "consensus":
                raise ValueError("estimation.target with estimation.frame = local needs estimation.rotation = "
                                 "consensus: each robot's odometry yaw is its own, so their target measurements "
                                 "would not agree on a direction")
            if self.estimation.position == "none":
                raise ValueError("estimation.target with estimation.frame = local needs estimation.position = bearing "
                                 "or bearing_distance: each robot's odometry origin is its own, so their target "
                                 "measurements would not agree on a place")
        for k, link in enumerate(self.network.links):
            if link.src >= n or link.dst >= n:
                raise ValueError(f"network.links[{k}]: agent id out of range for agents.count = {n}")
        for key, pairs in (("graph.edges", self.graph.edges), ("sensing.range_edges", self.sensing.range_edges)):
            for e in pairs if isinstance(pairs, list) else ():
                if max(e) >= n:
                    raise ValueError(f"{key}: {e} names an agent outside 0..{n - 1} (agents.count = {n})")
        return self


    def _ros_checks(self) -> None:
        """agents.link = ros, world.serve = ros and the ground vehicles: what goes with what."""
        n, a = self.agents.count, self.agents
        ground = a.vehicle in ("omni", "unicycle")
        if ground and self.dimension != 2:
            raise ValueError(f"agents.vehicle = {a.vehicle} needs dimension = 2 (a ground base)")
        if a.link == "ros":
            if not ground:
                raise ValueError("agents.link = ros needs agents.vehicle = omni or unicycle (a ROS mobile base)")
            if self.mode != "realtime":
                raise ValueError("agents.link = ros needs mode = realtime (ROS keeps wall time)")
            if a.per_process != 1:
                raise ValueError("agents.link = ros needs agents.per_process = 1 (one ROS node per process)")
            if self.world.serve != "ros":
                raise ValueError("agents.link = ros needs world.serve = ros (the world serves the robots over ROS)")
        if self.world.serve == "ros" and self.sensing.mode == "vision" and self.sensing.cameras != 1:
            raise ValueError("world.serve = ros in vision mode serves one camera per robot: sensing.cameras = 1")
        if self.world.serve == "ros" and a.link != "ros":
            raise ValueError("world.serve = ros needs agents.link = ros (the agents drive the robots over ROS)")
        if self.world.serve == "ros" and self.world.vehicles == "external":
            raise ValueError("world.serve = ros serves simulated robots: not with world.vehicles = external")
        if a.ros_namespaces:
            if len(a.ros_namespaces) != n:
                raise ValueError(f"agents.ros_namespaces has {len(a.ros_namespaces)} names for agents.count = {n}")
            if len(set(a.ros_namespaces)) != n:
                raise ValueError("agents.ros_namespaces: every robot needs its own namespace")


def _is_union_tag(part) -> bool:
    """pydantic's names of a union's branches in an error's location (`literal['random']`, `list[...]`, `str`)."""
    return isinstance(part, str) and ("[" in part or part in ("str", "int", "float", "bool"))


def _format(exc: ValidationError) -> str:
    errors = exc.errors()
    first = errors[0]["loc"]
    # a value no branch of a union takes: the branch whose error got furthest into the value says what is wrong
    head = next((first[:k] for k, p in enumerate(first) if _is_union_tag(p)), first)
    err = max((e for e in errors if e["loc"][:len(head)] == head), key=lambda e: len(e["loc"]))
    last = len(err["loc"]) - 1
    loc = [p for k, p in enumerate(err["loc"])
           if not _is_union_tag(p) or (err["type"] == "extra_forbidden" and k == last)]
    path = ".".join(str(p) for p in loc) or "(top level)"
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    extra = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
    return f"{path}: {msg}{extra}"


def parse_scenario(data: dict, source: str = "scenario") -> Scenario:
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(f"{source}: {_format(exc)}") from None


def _read_toml(path: Path) -> dict:
    """A scenario file's TOML as a dict; every way a file can be unusable is a one-line ScenarioError."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ScenarioError(f"{path}: is a directory, not a scenario file") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start}): is it a scenario TOML?") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {str(exc).splitlines()[0]}") from None
    if not data:  # an empty (or comment-only) file would silently run every default
        raise ScenarioError(f"{path}: empty scenario (no keys): write at least name = \"...\"")
    return data


def apply_overrides(data: dict, overrides: dict) -> None:
    """Set dotted keys (`agents.count`) in a scenario's TOML dict; a path through a non-table is a ScenarioError."""
    for dotted, value in overrides.items():
        parts = str(dotted).split(".")
        if not all(parts):
            raise ScenarioError(f"--set {dotted}: empty key part")
        node = data
        for depth, part in enumerate(parts[:-1]):
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                where = ".".join(parts[:depth + 1])
                raise ScenarioError(f"--set {dotted}: {where} is a {type(node).__name__}, not a table")
        node[parts[-1]] = value


def load_scenario(path: str | Path, overrides: dict | None = None) -> Scenario:
    """Read and validate a scenario TOML; `overrides` maps dotted keys to values (e.g. {'agents.count': 9})."""
    path = Path(path)
    data = _read_toml(path)
    apply_overrides(data, overrides or {})
    scenario = parse_scenario(data, str(path))
    scenario._folder = path.resolve().parent
    return scenario
