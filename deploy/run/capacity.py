"""What a run will take from this machine's memory, estimated from the scenario alone, before anything is planned."""

from __future__ import annotations

import math

from deploy.scenario import Scenario, ScenarioError

# Measured with `zenflock run scenarios/bearing7.toml --set duration_s=30` (resources.json, rss_mb): an agent
# process of one agent is 72.7 MB (mean, 73.3 max) and the world 105.6 MB for 7 vehicles; with
# `--agents 21 --set agents.per_process=7` an agent process is 90.3 MB (12.9 MB per agent) and the world 133.8 MB.
# So a process costs ~70 MB and each agent in it ~2.7 MB more; the world ~92 MB and ~2 MB per vehicle.
AGENT_PROCESS_MB = 70.0
AGENT_MB = 2.8
WORLD_MB = 92.0
WORLD_VEHICLE_MB = 2.0
ROUTER_AND_SUPERVISOR_MB = 250.0   # a router (~40 MB) and the supervisor with its imports and recorder
MB = 1e6
GIB = 2**30


def _edge_count(scenario: Scenario) -> int:
    """How many edges the graph spec gives at most (knn:K joins each agent to K others: at most K N edges)."""
    n, spec = scenario.agents.count, scenario.graph.edges
    if isinstance(spec, list):
        return len(spec)
    if spec == "complete":
        return n * (n - 1) // 2
    if spec == "ring":
        return n
    return min(int(spec[4:]), max(n - 1, 0)) * n


def estimate_bytes(scenario: Scenario) -> dict[str, float]:
    """Bytes each part of a run needs: processes (measured figures above) and the planning and rigidity maths.

    The rigidity test (`zenflock check`, and the summary's live graph) takes a full SVD of the d|E| x dN bearing
    rigidity matrix: the matrix, U, V and LAPACK's workspace, 8 (r^2 + c^2 + 2 r c) bytes; knn:K planning holds
    a few N x N x 3 distance arrays, ~40 N^2 bytes.
    """
    n, d = scenario.agents.count, scenario.dimension
    processes = math.ceil(n / scenario.agents.per_process)
    rows, cols = d * _edge_count(scenario), d * n
    knn = 40.0 * n * n if isinstance(scenario.graph.edges, str) and scenario.graph.edges.startswith("knn:") else 0.0
    return {
        "agent processes": (processes * AGENT_PROCESS_MB + n * AGENT_MB) * MB,
        "world, router, supervisor": (WORLD_MB + n * WORLD_VEHICLE_MB + ROUTER_AND_SUPERVISOR_MB) * MB,
        "planning and rigidity test": knn + 8.0 * (rows * rows + cols * cols + 2.0 * rows * cols),
    }


def available_bytes() -> float:
    import psutil
    return float(psutil.virtual_memory().available)


def check_memory(scenario: Scenario, available: float | None = None) -> float:
    """Raise a one-line ScenarioError when the run would not fit in this machine's available memory; the estimate."""
    parts = estimate_bytes(scenario)
    total = sum(parts.values())
    free = available_bytes() if available is None else available
    if total > free:
        s = scenario.agents
        biggest = max(parts, key=parts.get)
        raise ScenarioError(
            f"agents.count = {s.count} (per_process = {s.per_process}): the run needs about {total / GIB:.1f} GiB "
            f"of memory (estimate; most for {biggest}: {parts[biggest] / GIB:.1f} GiB) but this machine has "
            f"{free / GIB:.1f} GiB available: lower agents.count, raise agents.per_process or use a sparser graph")
    return total
