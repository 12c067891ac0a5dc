"""`zenflock bench formation`: bearing-only formation in the batch simulator, iterations to converge and time, N = 5..100."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from control.batch_sim import formation_velocities, simulate_bearing_formation
from control.bearing_formation import BearingFormationParams, bearing_formation_velocity
from control.graphs import edges_from_spec, neighbour_lists
from control.rigidity import bearing_rigidity
from deploy.bench.dispatch import BenchOptions
from deploy.bench.timing import call_durations_s
from deploy.reproductions import plotting


def _rigid_random_formation(count: int, neighbours: int, rng: np.random.Generator) -> tuple[np.ndarray, list]:
    side_m = 2.0 * count ** (1.0 / 3.0)  # constant density: about one agent per 8 m^3
    for _ in range(20):
        desired = rng.uniform(-side_m / 2, side_m / 2, (count, 3))
        edges = edges_from_spec(f"knn:{min(neighbours, count - 1)}", desired)
        if bearing_rigidity(desired, edges, 3).rigid:
            return desired, edges
    raise ValueError(f"no bearing-rigid knn:{neighbours} formation of {count} agents found in 20 draws")


def bench_formation_scaling(
    agent_counts=(5, 10, 20, 50, 100),
    neighbours: int = 4,
    *,
    threshold_deg: float = 0.01,
    max_iterations: int = 20000,
    chunk_iterations: int = 1000,
    seed: int = 0,
    start_noise: float = 0.3,
    plot_path: Path | None = None,
) -> dict:
    """Bearing-only formation (Tron eq. 7, 18-20), random rigid 3-D knn formations: iterations to converge and time.

    Starts are the desired formation plus Gaussian noise of start_noise x the mean edge length, so the iteration count
    measures the linear rate, which falls with N as the bearing Laplacian's smallest non-trivial eigenvalue does. From
    random starts a large bearing-only formation shrinks (x . x' = -2 k phi) until the 1 m/s x 0.05 s step is comparable
    to the spacing and then chatters; see tron-fig11* for random starts.

    Keys per N: n{N}_iterations_to_converge (None if not within max_iterations), n{N}_final_max_bearing_error_deg,
    n{N}_time_per_iteration_s (whole vectorised network step), n{N}_per_agent_law_time_s (one agent's
    bearing_formation_velocity call, what a live agent pays), n{N}_mean_degree, n{N}_edges.
    """
    rng = np.random.default_rng(seed)
    figures: dict = {"neighbours_knn": neighbours, "threshold_deg": threshold_deg, "dt_s": 0.05, "gain": 1.0,
                     "max_iterations": max_iterations, "start_noise": start_noise}
    for count in agent_counts:
        desired, edges = _rigid_random_formation(count, neighbours, rng)
        index = np.asarray(edges)
        spacing_m = float(np.mean(np.linalg.norm(desired[index[:, 1]] - desired[index[:, 0]], axis=1)))
        positions = desired + start_noise * spacing_m * rng.standard_normal(desired.shape)
        iterations, converged_at, final_error = 0, None, float("nan")
        while iterations < max_iterations and converged_at is None:
            out = simulate_bearing_formation(positions, desired, edges, gain=1.0, max_speed_mps=1.0, dt_s=0.05,
                                             steps=chunk_iterations, dimension=3)
            worst = out["bearing_error_deg"].max(axis=1)
            below = np.flatnonzero(worst < threshold_deg)
            if len(below):
                converged_at = iterations + int(below[0])
            positions, iterations = out["positions"][-1], iterations + chunk_iterations
            final_error = float(worst[-1])
        step = call_durations_s(
            lambda: formation_velocities(positions, desired, edges, law="bearing", gain=1.0, dimension=3), 50)
        groups = neighbour_lists(edges, count)
        params = BearingFormationParams(gain=1.0, dimension=3)
        sample = groups[: min(count, 20)]

        def one_agent_each():
            for i, group in enumerate(sample):
                offsets = positions[group] - positions[i]
                goal = desired[group] - desired[i]
                bearing_formation_velocity(offsets / np.linalg.norm(offsets, axis=1, keepdims=True),
                                           goal / np.linalg.norm(goal, axis=1, keepdims=True), None, params)

        per_agent = call_durations_s(one_agent_each, 20) / len(sample)
        figures[f"n{count}_iterations_to_converge"] = converged_at
        figures[f"n{count}_final_max_bearing_error_deg"] = final_error
        figures[f"n{count}_time_per_iteration_s"] = float(np.median(step))
        figures[f"n{count}_per_agent_law_time_s"] = float(np.median(per_agent))
        figures[f"n{count}_mean_degree"] = float(np.mean([len(g) for g in groups]))
        figures[f"n{count}_edges"] = len(edges)
    if plot_path is not None:
        counts = np.array(list(agent_counts))
        iterations = [figures[f"n{n}_iterations_to_converge"] or np.nan for n in counts]
        plotting.lines(Path(plot_path), counts, {
            "iterations to converge / 1000": np.array(iterations, dtype=float) / 1000.0,
            "network step time (ms)": 1e3 * np.array([figures[f"n{n}_time_per_iteration_s"] for n in counts]),
            "per-agent law time (x10 us)": 1e5 * np.array([figures[f"n{n}_per_agent_law_time_s"] for n in counts]),
        }, xlabel="agents N", ylabel="see legend", title=f"bearing formation scaling, knn:{neighbours}")
    return figures


def run(options: BenchOptions) -> dict:
    """`zenflock bench formation`: N = 5, 10, 20, 50, 100 on knn:4."""
    return bench_formation_scaling()
