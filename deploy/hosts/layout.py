"""`zenflock run SCENARIO --hosts HOSTS.toml [--netns]`: a run laid out as the README's multi-host recipe says — one
router per host, the routers linked to the first host's, each process a client of its own host's router.

Without --netns the hosts share this machine's loopback (several routers, one network stack); with --netns each
host is a Linux network namespace of its own (deploy/hosts/netns.py), the dress rehearsal for real robots.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from deploy.scenario import ScenarioError


class _Host(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(pattern=r"^[a-z0-9]{1,8}$", description="a short name: letters and digits, at most 8")
    world: bool = False
    agents: list[int] = []


class _HostsFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    host: list[_Host] = Field(min_length=1)

    @field_validator("host")
    @classmethod
    def _one_world(cls, hosts):
        if sum(h.world for h in hosts) != 1:
            raise ValueError("exactly one host has world = true")
        names = [h.name for h in hosts]
        if len(set(names)) != len(names):
            raise ValueError(f"host names repeat: {names}")
        return hosts


@dataclass(frozen=True)
class Host:
    """One host of a layout: its agents, whether the world runs there, and (with --netns) its namespace and address."""

    name: str
    world: bool
    agents: tuple[int, ...]
    netns: str | None = None
    address: str = "127.0.0.1"


def load_hosts(path: Path, agent_count: int) -> list[Host]:
    """HOSTS.toml as hosts, the world's first (its router is the one the others link to); every agent on exactly
    one host. A bad file is one ScenarioError naming the problem."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(f"{path}: not a hosts TOML: {exc}") from None
    try:
        hosts = _HostsFile.model_validate(data).host
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ScenarioError(f"{path}: {where}: {first['msg'].removeprefix('Value error, ')}") from None
    placed = sorted(a for h in hosts for a in h.agents)
    if placed != list(range(agent_count)):
        raise ScenarioError(f"{path}: the hosts' agents must be 0..{agent_count - 1}, each once: got {placed}")
    hosts = sorted(hosts, key=lambda h: not h.world)
    return [Host(h.name, h.world, tuple(sorted(h.agents))) for h in hosts]


def hosts_for_run(hosts_path: Path | None, netns: bool, router: str | None, scenario) -> list | None:
    """`--hosts HOSTS.toml [--netns]` of `zenflock run`: the run's hosts (None without); refuses what cannot be laid
    out (a process split over hosts, a cut of the world's host) with one line."""
    from deploy.run.plan import agent_spans
    from deploy.user_errors import UsageError
    cuts = [(k, f) for k, f in enumerate(scenario.faults) if f.kind == "link_down"]
    if cuts and not netns:
        raise UsageError(f"faults[{cuts[0][0]}]: link_down takes a host's interface down: run with --hosts and --netns")
    if hosts_path is None:
        if netns:
            raise UsageError("--netns needs --hosts HOSTS.toml")
        return None
    hosts = load_hosts(hosts_path, scenario.agents.count)
    for first, last in agent_spans(scenario.agents.count, scenario.agents.per_process):
        on = {h.name for h in hosts for i in range(first, last + 1) if i in h.agents}
        if len(on) > 1:
            raise UsageError(f"--hosts: agents {first}-{last} share a process (agents.per_process) but sit on "
                             f"hosts {sorted(on)}")
    names = [h.name for h in hosts]
    for k, f in cuts:
        if f.host not in names:
            raise UsageError(f"faults[{k}].host: {f.host!r} is not a host of {hosts_path} ({', '.join(names)})")
        if f.host == names[0]:
            raise UsageError(f"faults[{k}].host: {f.host!r} runs the world and the supervisor's router; cut another")
    return hosts
