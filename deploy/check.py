"""`zenflock check`: a scenario's validity and the rigidity of its formation graph, in words."""

from __future__ import annotations

import math

from control.graphs import neighbour_lists
from control.rigidity import bearing_rigidity, distance_rigidity
from deploy.camera_coverage import camera_coverage_warnings
from deploy.capacity import check_memory
from deploy.plan import check_plugins, make_plan
from deploy.scenario import Scenario
from transport.session import SessionConfig


def check_scenario(scenario: Scenario, echo=print) -> bool:
    """Print what the scenario runs and whether its formation is rigid; False when the law cannot converge."""
    check_memory(scenario)  # refused as the run would be; the estimate includes the rigidity SVD below
    plan = make_plan(scenario, SessionConfig())
    check_plugins(plan)
    d = scenario.dimension
    n = scenario.agents.count
    echo(f"{scenario.name}: {n} {scenario.agents.vehicle} agents, {d}-D, {len(plan.edges)} edges, "
         f"law {scenario.control.law}, {scenario.mode}")
    bearing = bearing_rigidity(plan.desired_m, plan.edges, d)
    distance = distance_rigidity(plan.desired_m, plan.edges, d)
    echo(f"bearing rigidity: rank {bearing.rank} / {bearing.expected_rank} needed -> "
         f"{'infinitesimally bearing-rigid' if bearing.rigid else 'NOT bearing-rigid'}")
    if not bearing.rigid:
        echo(f"  warning: {bearing.reason}")
    echo(f"distance rigidity: rank {distance.rank} / {distance.expected_rank} needed -> "
         f"{'infinitesimally distance-rigid' if distance.rigid else 'NOT distance-rigid'}")
    if not distance.rigid:
        echo(f"  note: {distance.reason}")
    if scenario.control.law == "bearing_distance" and not plan.range_pairs:
        echo("  warning: bearing_distance law without range edges")
    if scenario.sensing.mode == "vision":
        _check_cameras(scenario, plan, echo)
    return bearing.rigid


def _check_cameras(scenario: Scenario, plan, echo) -> None:
    """Vision: say what the cameras see and warn about graph edges they cannot observe in the formation."""
    v = scenario.sensing
    world = plan.world
    focal_px = 0.5 * v.width / math.tan(math.radians(v.fov_deg) / 2.0)
    echo(f"vision: {v.cameras} camera(s) per robot, {v.width}x{v.height}, {v.fov_deg:.0f} deg horizontal "
         f"({world.camera_fovy_deg:.0f} deg vertical), {scenario.control.rate_hz / world.camera_every_steps:g} Hz, "
         f"marker radius {v.marker_radius_m} m")
    warnings = camera_coverage_warnings(
        plan.desired_m, neighbour_lists(plan.edges, scenario.agents.count), dimension=scenario.dimension,
        cameras=v.cameras, hfov_deg=v.fov_deg, vfov_deg=world.camera_fovy_deg, focal_px=focal_px,
        marker_radius_m=v.marker_radius_m, yaws_rad=world.initial_yaws_rad)
    for line in warnings:
        echo(f"  warning: {line}")
    if not warnings:
        echo("every graph edge is observable by the cameras in the desired formation")
