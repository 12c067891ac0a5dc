"""What the verbs share: `--set` overrides, the `--router` session, a process's certificate, the plan of a scenario."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

from deploy.scenario import load_scenario
from deploy.user_errors import UsageError


def overrides_from_flags(agents: Optional[int], seed: Optional[int], sets: list[str] | None) -> dict:
    """`--agents`, `--seed` and every `--set KEY=JSON` (a value that is not JSON is taken as a string) as overrides."""
    out: dict = {}
    for item in sets or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UsageError(f"--set expects KEY=JSON: got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    if agents is not None:
        out["agents.count"] = agents
    if seed is not None:
        out["seed"] = seed
    return out


def router_session(router: Optional[str], tls=None):
    """The session of a process that connects to `--router` (default the loopback router); a bad endpoint is one line."""
    from transport.session import DEFAULT_ROUTER_ENDPOINT, SessionConfig
    try:
        return SessionConfig(connect=(router or DEFAULT_ROUTER_ENDPOINT,), tls=tls)
    except ValueError as exc:
        raise UsageError(f"--router: {exc}") from None


def process_identity(scenario, common_name: str, must_exist: bool = True):
    """[security] enabled: this process's certificate in security.keys (None on a plain run)."""
    if not scenario.security.enabled:
        return None
    from transport.security import TlsIdentity
    if not scenario.security.keys:
        raise UsageError("security.enabled needs security.keys (a `zenflock keys` folder; `zenflock run` makes one)")
    folder = Path(scenario.security.keys)
    if scenario.folder is not None and not folder.is_absolute():
        folder = scenario.folder / folder
    try:
        return TlsIdentity.in_folder(folder, common_name, must_exist=must_exist)
    except FileNotFoundError as exc:
        raise UsageError(str(exc)) from None


def plan_for_process(scenario_path: Path, sets: list[str] | None, router: Optional[str], common_name: str):
    """The plan of one process started by hand (`zenflock agent|world|live-view`): scenario, overrides, its session."""
    from deploy.run.plan import make_plan
    scenario = load_scenario(scenario_path, overrides_from_flags(None, None, sets))
    return make_plan(scenario, router_session(router, process_identity(scenario, common_name)))
