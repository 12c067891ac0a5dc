"""`zenflock router`: a Zenoh router, one per host; with a keys folder, TLS only and the run's access control."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from deploy.cli_inputs import overrides_from_flags
from deploy.scenario import load_scenario
from deploy.user_errors import UsageError


def run_router_process(listen: list[str], connect: list[str], keys: Optional[Path], scenario: Optional[Path],
                       name: str, sets: Optional[list[str]]) -> None:
    """Serve a router on `listen`, linked to `connect`; secure with `keys` (the access control follows `scenario`)."""
    from transport.router import serve_router
    tls, acl = None, None
    if keys is not None:
        if scenario is None:
            raise UsageError("--keys needs --scenario (the access control follows the run's agents and swarm)")
        from deploy.run.keys import routers_in
        from deploy.run.plan import agent_spans, name_as_swarm
        from transport.keys import Keys
        from transport.security import TlsIdentity, access_control, router_cn
        s = load_scenario(scenario, overrides_from_flags(None, None, sets))
        try:
            tls = TlsIdentity.in_folder(keys, router_cn(name))
        except FileNotFoundError as exc:
            raise UsageError(str(exc)) from None
        acl = access_control(Keys(s.swarm or name_as_swarm(s.name)), agent_spans(s.agents.count, s.agents.per_process),
                             [r for r in routers_in(keys) if r != name])
    try:
        from deploy.run.processes import exit_with_parent
        exit_with_parent()
        serve_router(listen, connect, tls=tls, access_control=acl)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
