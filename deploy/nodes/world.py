"""`zenflock world`: the world process of a scenario — MuJoCo, or (world.vehicles = external) sensing from the
autopilots the agents fly."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Optional

from deploy.cli_inputs import plan_for_process


def run_world_process(scenario: Path, router: Optional[str], sets: Optional[list[str]]) -> None:
    """Plan the scenario for the world's certificate, then run the world until its supervisor (or Ctrl-C) ends it."""
    from deploy.run.processes import run_child
    from transport.security import WORLD_CN
    plan = plan_for_process(scenario, sets, router, WORLD_CN)
    if plan.world.vehicles == "external":  # no MuJoCo: the vehicles are autopilots the agents fly
        from sim.external_world import run_external_world as run_world
    else:
        from sim.world_process import run_world
    run_child(lambda: asyncio.run(run_world(plan.world)), "world")
