"""`zenflock agent`: one agent (or several sharing a session) of a scenario, on a simulated, MAVLink or camera-seeing
vehicle, as a robot's computer or a run's supervisor starts it."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Optional

from deploy.cli_inputs import overrides_from_flags, plan_for_process
from deploy.scenario import load_scenario
from deploy.user_errors import UsageError


@dataclass(frozen=True)
class AgentFlags:
    """The command line of `zenflock agent`, as given (None: not given)."""

    scenario: Path
    id_: Optional[int] = None
    ids: Optional[str] = None
    router: Optional[str] = None
    sets: Optional[list[str]] = None
    vehicle: Optional[str] = None
    mavlink: Optional[str] = None
    autopilot: Optional[str] = None
    camera: Optional[list[str]] = None
    calibration: Optional[list[str]] = None
    mount: Optional[list[str]] = None
    record_camera: bool = False
    camera_pace: str = "realtime"
    nice: int = 0


def agent_configs(flags: AgentFlags) -> list:
    """Each agent's config for this process, or one line naming what of the command line cannot be run."""
    from transport.security import agent_cn
    if (flags.id_ is None) == (flags.ids is None):
        raise UsageError("give exactly one of --id N or --ids 0,1,2")
    try:
        wanted = [flags.id_] if flags.id_ is not None else [int(x) for x in flags.ids.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--ids expects comma-separated integers: got {flags.ids!r}") from None
    if not wanted:
        raise UsageError("--ids names no agent")
    plan = plan_for_process(flags.scenario, flags.sets, flags.router, agent_cn(min(wanted)))
    for i in wanted:
        if not 0 <= i < len(plan.agents):
            raise UsageError(f"agent id {i} outside 0..{len(plan.agents) - 1} of {flags.scenario}")
    configs = [plan.agents[i] for i in wanted]
    if flags.vehicle not in (None, "sim", "mavlink"):
        raise UsageError(f"--vehicle must be sim or mavlink: got {flags.vehicle!r}")
    if flags.vehicle == "sim":
        configs = [replace(c, vehicle_link="sim_batch" if c.batches else "sim") for c in configs]
    if flags.vehicle == "mavlink" or configs[0].vehicle_link == "mavlink":
        if len(configs) != 1:
            raise UsageError("a MAVLink vehicle is one robot: give --id, not several --ids")
        url = flags.mavlink or configs[0].mavlink_url
        pilot = flags.autopilot or configs[0].autopilot
        if not url:
            raise UsageError("--vehicle mavlink needs --mavlink URL (e.g. udpin:0.0.0.0:14550)")
        if pilot not in ("ardupilot", "px4"):
            raise UsageError(f"--autopilot must be ardupilot or px4: got {pilot!r}")
        configs = [replace(configs[0], vehicle_link="mavlink", mavlink_url=url, autopilot=pilot)]
    if flags.camera:
        from deploy.nodes.camera_flags import camera_specs, with_cameras
        if len(configs) != 1:
            raise UsageError("--camera is one robot's: give --id, not several --ids")
        if not flags.calibration and not all(source.startswith("ros:") for source in flags.camera):
            raise UsageError("--camera needs --calibration FILE (zenflock calibrate writes one; a ROS camera, "
                             "ros:/TOPIC, may use its camera_info instead)")
        scenario = load_scenario(flags.scenario, overrides_from_flags(None, None, flags.sets))
        specs = camera_specs(flags.camera, flags.calibration or [], flags.mount or [], scenario,
                             record=flags.record_camera, pace=flags.camera_pace)
        configs = [with_cameras(configs[0], specs)]
    elif flags.calibration or flags.mount or flags.record_camera:
        raise UsageError("--calibration, --mount and --record-camera go with --camera SOURCE")
    return configs


def run_agent_process(flags: AgentFlags) -> None:
    """Check the command line, then run this process's agents until their supervisor (or Ctrl-C) ends them."""
    from agent.process import run_agents
    from deploy.run.processes import run_child
    from transport.session import use_compact_runtime
    configs = agent_configs(flags)
    import logging
    logging.basicConfig(format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("agent.lockstep_batch").setLevel(logging.INFO)  # which path stepped the agents, and why
    use_compact_runtime()
    if flags.nice:
        import os
        os.nice(flags.nice)  # before Zenoh starts its thread, which inherits it
    run_child(lambda: asyncio.run(run_agents(configs, configs[0].session)), f"agents-{configs[0].agent_id}")
