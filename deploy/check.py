"""`zenflock check`: a scenario's validity and the rigidity of its formation graph, in words."""

from __future__ import annotations

from control.rigidity import bearing_rigidity, distance_rigidity
from deploy.plan import make_plan
from deploy.scenario import Scenario
from transport.session import SessionConfig


def check_scenario(scenario: Scenario, echo=print) -> bool:
    """Print what the scenario runs and whether its formation is rigid; False when the law cannot converge."""
    plan = make_plan(scenario, SessionConfig())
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
    return bearing.rigid
