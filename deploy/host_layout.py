"""`zenflock run SCENARIO --hosts HOSTS.toml [--netns]`: a run laid out as the README's multi-host recipe says — one
router per host, the routers linked to the first host's, each process a client of its own host's router.

Without --netns the hosts share this machine's loopback (several routers, one network stack); with --netns each
host is a Linux network namespace of its own (deploy/netns_network.py), the dress rehearsal for real robots.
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
