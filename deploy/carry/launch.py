"""`zenflock carry`, `zenflock push` and the carrying run's hidden child verbs behind the CLI."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Optional

from deploy.user_errors import UsageError

# the carrying scenarios `zenflock reproduce` lists beside the batch reproductions
CARRY_REPRODUCTIONS = {
    "carry-circle": "Thesis §5.6-5.7: three manipulators carry a box around r = 0.5 m, fixed then rotating heading.",
    "carry-obstacle": "Thesis §5.8: from (1.0, 1.0) to (-1.0, -1.5) around an obstacle, with a 1 s data cut.",
    "carry-push": "Thesis §5.9: an operator pushes the box 5 cm in x; the formation follows.",
}
CARRY_SWARM = "carry"  # the swarm of a carry run, and so where `zenflock push` sends by default


def carry_keys(swarm: str):
    """The key expressions of a carry run's swarm; a name Zenoh cannot take is one line."""
    from transport.keys import Keys
    try:
        return Keys(swarm)
    except ValueError as exc:
        raise UsageError(f"--swarm: {exc}") from None


def launch_carry(name: str, out: Path, duration: Optional[float], processes: bool, router: Optional[str],
                 swarm: str, view: bool, view_port: Optional[int]) -> dict:
    """One carrying scenario in one process, or as processes (with `--view`, a view process too); prints its metrics."""
    from deploy.carry.scenario import load_carry_scenario
    load_carry_scenario(name)  # an unknown name or a bad file is a one-line error before anything starts
    if duration is not None and not duration > 0:
        raise UsageError(f"--duration must be > 0: got {duration}")
    if view_port is not None and not view:
        raise UsageError("--view-port needs --view")
    if view:  # the view is fed the processes' traffic
        from deploy.run.processes import free_tcp_port
        from deploy.view.server import rerun_cli
        rerun_cli()  # without the [view] extra: one line, before anything starts
        processes, view_port = True, view_port or free_tcp_port()
    if processes:
        carry_keys(swarm)
        if router is not None:
            from deploy.cli_inputs import router_session
            router_session(router)  # a malformed endpoint is a one-line error too
        from deploy.carry.processes import run_carry_processes
        result = run_carry_processes(name, out, duration, swarm=swarm, endpoint=router, view_port=view_port)
    else:
        from deploy.carry.one_process import run_carry
        result = run_carry(name, out, duration)
    print(json.dumps(result["metrics"], indent=2))
    return result


def launch_carry_file_as_run(scenario: Path, out: Optional[Path], force: bool, view: bool, view_port: Optional[int],
                             given: list[str]) -> None:
    """`zenflock run carry-*.toml`: the carrying scenario as processes in runs/<name>; refuses the run-only flags."""
    from deploy.carry.scenario import load_carry_scenario
    from deploy.run.launch import prepare_out
    if given:
        raise UsageError(f"{scenario}: a carrying scenario takes none of {', '.join(given)} (zenflock carry)")
    target = out or Path("runs") / load_carry_scenario(scenario).name  # a bad file: one line, nothing written
    prepare_out(target, force)
    launch_carry(str(scenario), target, None, True, None, CARRY_SWARM, view, view_port)


def run_carry_role(role: str, name: str, out: Path, router: str, swarm: str, orientation: Optional[str],
                   duration: float) -> None:
    """One process of a `zenflock carry --processes` leg (`zenflock carry-role`, which the run starts)."""
    from deploy.carry.processes import ROLES, run_role
    from deploy.carry.scenario import load_carry_scenario
    from deploy.run.processes import run_child
    if role not in ROLES:
        raise UsageError(f"carry role must be one of {', '.join(ROLES)}: got {role!r}")
    scenario, keys = load_carry_scenario(name), carry_keys(swarm)
    run_child(lambda: asyncio.run(run_role(role, scenario, router, keys, out, orientation, duration)),
              f"carry-{role}-{orientation}")


def run_carry_view_process(name: str, out: Path, router: str, swarm: str, web_port: int, grpc_port: int) -> None:
    """The `view` process of `zenflock carry --view` (`zenflock carry-view`, which the run starts)."""
    from deploy.carry.scenario import load_carry_scenario
    from deploy.run.processes import run_child
    from deploy.view.carry_feed import run_carry_view
    scenario = load_carry_scenario(name)
    carry_keys(swarm)
    run_child(lambda: run_carry_view(scenario, router, swarm, out, web_port, grpc_port), "view")


def push_box(dx: float, dy: float, hold: float, router: str, swarm: str, keys: Optional[Path]) -> None:
    """`zenflock push`: the operator's push on the carried box (ops/push), signed with the operator's certificate
    when `keys` is given (a secure router)."""
    from deploy.carry.processes import publish_push
    tls = None
    if keys is not None:
        from transport.security import OPERATOR_CN, TlsIdentity
        try:
            tls = TlsIdentity.in_folder(keys, OPERATOR_CN)
        except FileNotFoundError as exc:
            raise UsageError(str(exc)) from None
    try:
        publish_push(dx, dy, hold, endpoint=router, swarm=swarm, tls=tls)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
