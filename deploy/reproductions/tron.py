"""Reproductions of Tron et al.: Fig. 11a-c formations, rotation estimation, bearing localization, three-quadrotor experiments."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from control.batch_sim import perturb_bearings, simulate_bearing_formation
from control.bearing_localization import (
    centralized_bearing_localization,
    distributed_bearing_localization,
    localization_rmse_m,
    measure_bearings,
)
from control.distributed_gradient import directed_edges
from control.formation_shapes import formation_points
from control.graphs import edges_from_spec, neighbour_lists
from control.reshaping import Reshaping
from control.rigidity import bearing_rigidity
from control.rotation_estimation import estimate_rotations, relative_rotations, rotation_errors_rad
from control.so3 import perturb_rotations, random_rotations
from deploy.reproductions import plotting

CONVERGED_BEARING_DEG = 0.01
CONVERGED_RANGE_M = 1e-3
CHUNK_STEPS = 500
LOCALIZATION_DT = 0.03  # below 2 / lambda_max of the eq. 16 Hessian (~40-60 for knn graphs of 10 nodes)


def _stack(desired: np.ndarray, edges, runs: int, rng: np.random.Generator, dimension: int, spread_m: float):
    """Independent random starts as one disconnected graph (the vectorised simulator handles them in one pass)."""
    count = len(desired)
    starts = rng.uniform(-spread_m, spread_m, (runs, count, 3))
    if dimension == 2:
        starts[:, :, 2] = 0.0
    starts += (desired.mean(axis=0) - starts.mean(axis=1))[:, None, :]  # centroid on the desired one, as in the paper
    big_edges = [(i + r * count, j + r * count) for r in range(runs) for i, j in edges]
    return starts.reshape(-1, 3), np.tile(desired, (runs, 1)), big_edges


def _iterations_to(errors: np.ndarray, threshold: float) -> int | None:
    """First iteration after which errors stay below threshold (None if never)."""
    above = np.flatnonzero(errors >= threshold)
    if len(above) == 0:
        return 0
    return None if above[-1] == len(errors) - 1 else int(above[-1] + 1)


def _figure_11(out_dir: Path, seeds: int | None, *, label: str, count: int, dimension: int, spec: str,
               ranged: bool, max_steps: int, desired: np.ndarray, quick: bool = False) -> dict:
    runs = seeds or 20
    max_steps = CHUNK_STEPS if quick else max_steps
    rng = np.random.default_rng(11)
    edges = edges_from_spec(spec, desired)
    rigidity = bearing_rigidity(desired, edges, dimension)
    range_edges = [edges[0]] if ranged else []
    scale = float(np.max(np.linalg.norm(desired - desired.mean(axis=0), axis=1)))
    start, big_desired, big_edges = _stack(desired, edges, runs, rng, dimension, 1.5 * scale)
    big_range = [(i + r * count, j + r * count) for r in range(runs) for i, j in range_edges]
    law = "bearing_distance" if ranged else "bearing"
    bearing_chunks, range_chunks, position_chunks = [], [], []
    positions_now, steps = start, 0
    while True:
        out = simulate_bearing_formation(
            positions_now, big_desired, big_edges, law=law, gain=1.0, max_speed_mps=1.0, dt_s=0.05, steps=CHUNK_STEPS,
            dimension=dimension, range_edges=big_range,
        )
        first = 0 if steps == 0 else 1
        bearing_chunks.append(out["bearing_error_deg"][first:].reshape(-1, runs, len(edges)).max(axis=2))
        if ranged:
            range_chunks.append(out["range_edge_error_m"][first:].reshape(-1, runs, len(range_edges)).max(axis=2))
        position_chunks.append(out["positions"][first:, :count])  # run 0 only, for the trajectory plot
        positions_now, steps = out["positions"][-1], steps + CHUNK_STEPS
        done = bearing_chunks[-1][-1] < CONVERGED_BEARING_DEG
        if ranged:
            done &= range_chunks[-1][-1] < CONVERGED_RANGE_M
        if np.all(done) or steps >= max_steps:
            break
    bearing = np.concatenate(bearing_chunks)
    ranges = np.concatenate(range_chunks) if ranged else None
    trajectory_0 = np.concatenate(position_chunks)
    ends = np.stack([start, positions_now]).reshape(2, runs, count, 3)
    run_scale = np.sqrt(np.mean(np.sum((ends - ends.mean(axis=2, keepdims=True)) ** 2, axis=3), axis=2))
    converged = bearing[-1] < CONVERGED_BEARING_DEG
    if ranged:
        converged &= ranges[-1] < CONVERGED_RANGE_M
    iterations = [_iterations_to(bearing[:, r], CONVERGED_BEARING_DEG) for r in range(runs)]
    reached = [n for n in iterations if n is not None]
    degrees = [len(n) for n in neighbour_lists(edges, count)]
    metrics = {
        "runs": runs,
        "converged_runs": int(np.sum(converged)),
        "final_max_bearing_error_deg": float(bearing[-1].max()),
        "final_range_edge_error_m": float(ranges[-1].max()) if ranged else None,
        "median_iterations_to_0.01deg": float(np.median(reached)) if reached else None,
        "max_iterations_to_0.01deg": max(reached) if len(reached) == runs else None,
        "iterations_simulated": steps,
        "neighbours_per_agent": f"{min(degrees)}-{max(degrees)}",
        "bearing_rigid": rigidity.rigid,
        "min_final_over_initial_scale": float(np.min(run_scale[-1] / run_scale[0])),
    }
    iteration = np.arange(steps + 1)
    curves = {"max bearing error per run (deg)": bearing}
    plotting.log_curves(out_dir / "bearing_error.png", iteration, curves, xlabel="iteration (dt = 0.05 s)",
                        ylabel="deg", title=f"{label}: bearing error, {runs} random starts", threshold=CONVERGED_BEARING_DEG)
    if ranged:
        plotting.log_curves(out_dir / "range_edge_error.png", iteration, {"range-edge error per run (m)": ranges},
                            xlabel="iteration", ylabel="m", title=f"{label}: distance error on the range edge",
                            threshold=CONVERGED_RANGE_M)
    plotting.trajectories_xy(out_dir / "trajectories.png", trajectory_0, desired, edges, title=f"{label}: run 0",
                             range_edges=range_edges)
    paper = {
        "converged_runs": "all (Theorem 1, noiseless)",
        "final_max_bearing_error_deg": "decreasing to ~0, log plot (Fig. 11 middle)",
        "neighbours_per_agent": "2-3" if dimension == 2 else "3-6",
    }
    if ranged:
        paper["final_range_edge_error_m"] = "decreasing to ~0 (Fig. 11 bottom)"
    notes = (f"{count} agents, {dimension}-D, graph {spec} ({len(edges)} edges), gain 1, dt 0.05 s, max speed 1 m/s, "
             f"starts uniform in +-{1.5 * scale:.1f} m with the desired centroid; converged = max bearing error "
             f"< {CONVERGED_BEARING_DEG} deg" + (f" and range-edge error < {CONVERGED_RANGE_M} m" if ranged else ""))
    return {"metrics": metrics, "paper": paper, "notes": notes}


def tron_fig11a(out_dir: Path, seeds: int | None, quick: bool = False) -> dict:
    """Tron Fig. 11a: 7 agents, 2-D, bearing-only formation from random starts."""
    desired = formation_points("polygon", 7, 2, 2.0)
    return _figure_11(out_dir, seeds, label="Fig. 11a", count=7, dimension=2, spec="knn:3", ranged=False,
                      max_steps=10000, desired=desired, quick=quick)


def tron_fig11b(out_dir: Path, seeds: int | None, quick: bool = False) -> dict:
    """Tron Fig. 11b: 7 agents, 2-D, bearings plus one range edge (eq. 23)."""
    desired = formation_points("polygon", 7, 2, 2.0)
    return _figure_11(out_dir, seeds, label="Fig. 11b", count=7, dimension=2, spec="knn:3", ranged=True,
                      max_steps=20000, desired=desired, quick=quick)


def tron_fig11c(out_dir: Path, seeds: int | None, quick: bool = False) -> dict:
    """Tron Fig. 11c: 11 agents, 3-D, 3-6 neighbours each, bearings plus one range edge."""
    desired = np.random.default_rng(1100).uniform(-2.0, 2.0, (11, 3))
    return _figure_11(out_dir, seeds, label="Fig. 11c", count=11, dimension=3, spec="knn:3", ranged=True,
                      max_steps=20000, desired=desired, quick=quick)


ROTATION_SEED, ROTATION_NOISE_DEG = 13, 3.0
LOCALIZATION_SEED, LOCALIZATION_NOISE_DEG = 16, 2.0


def _rotation_graph(rng: np.random.Generator):
    points = rng.uniform(0.0, 1.0, (50, 3))
    return points, edges_from_spec("knn:5", points)


def _localization_graph(rng: np.random.Generator):
    truth = rng.uniform(-5.0, 5.0, (10, 3))
    return truth, edges_from_spec("knn:6", truth)


def rotation_graph():
    """tron-rotation's run 0 graph: (50, 3) points in the unit cube, their knn:5 edges (the live form runs it)."""
    return _rotation_graph(np.random.default_rng(ROTATION_SEED))


def localization_graph():
    """tron-localization's run 0 graph: (10, 3) points in a 10 m cube, their knn:6 edges."""
    return _localization_graph(np.random.default_rng(LOCALIZATION_SEED))


def tron_rotation(out_dir: Path, seeds: int | None, quick: bool = False) -> dict:
    """Tron eq. 13-15: rotation estimation on a 50-node random graph with 3 deg noise (cf. ~3 deg median, < 8 deg max)."""
    runs = seeds or 5
    rng = np.random.default_rng(ROTATION_SEED)
    errors, noiseless, starts = [], [], []
    history_plot = {}
    for run in range(runs):
        points, edges = _rotation_graph(rng)
        directed = directed_edges(edges)
        truth = random_rotations(50, rng)
        exact = relative_rotations(truth, directed)
        noisy = perturb_rotations(exact[: len(edges)], np.radians(ROTATION_NOISE_DEG), rng)
        measured = np.concatenate([noisy, np.swapaxes(noisy, 1, 2)])
        start = random_rotations(50, rng)
        estimate, history = estimate_rotations(directed, measured, start, reshaping=Reshaping("tron", 2.0), dt=0.01,
                                               iterations=100 if quick else 800)
        errors.append(np.degrees(rotation_errors_rad(estimate, truth)))
        starts.append(np.degrees(rotation_errors_rad(start, truth)))
        clean, clean_history = estimate_rotations(directed, exact, perturb_rotations(truth, 0.3, rng), dt=0.01,
                                                   iterations=100 if quick else 600)
        noiseless.append(float(np.max(rotation_errors_rad(clean, truth))))
        if run == 0:
            history_plot = {"noisy (3 deg), random start": history, "noiseless, start in X (eq. 14)": clean_history}
    errors = np.concatenate(errors)
    length = max(len(h) for h in history_plot.values())
    padded = {k: np.pad(h, (0, length - len(h)), mode="edge") for k, h in history_plot.items()}
    plotting.log_curves(out_dir / "cost.png", np.arange(length), padded, xlabel="iteration (dt = 0.01)",
                        ylabel="phi (eq. 5)", title="rotation estimation: global cost")
    metrics = {
        "runs": runs,
        "nodes": 50,
        "noise_deg": ROTATION_NOISE_DEG,
        "median_error_deg": float(np.median(errors)),
        "mean_error_deg": float(np.mean(errors)),
        "max_error_deg": float(np.max(errors)),
        "mean_start_error_deg": float(np.mean(np.concatenate(starts))),
        "noiseless_max_error_rad": max(noiseless),
    }
    paper = {"median_error_deg": "~3 (real images, 14 cameras)", "max_error_deg": "< 8 (real images)"}
    notes = "knn:5 random geometric graph, f_R of eq. 15 with b = 2, gradient step dt = 0.01, random (uniform) starts"
    return {"metrics": metrics, "paper": paper, "notes": notes}


def tron_localization(out_dir: Path, seeds: int | None, quick: bool = False) -> dict:
    """Tron eq. 16-17: bearing-only localization vs the centralized least-squares solution of the same measurements."""
    runs = seeds or 10
    iterations = 300 if quick else 4000
    rng = np.random.default_rng(LOCALIZATION_SEED)
    ratios, distributed_errors, central_errors, noiseless = [], [], [], []
    for _ in range(runs):
        truth, edges = _localization_graph(rng)
        rotations = random_rotations(10, rng)
        directed = directed_edges(edges)
        exact = measure_bearings(truth, rotations, directed)
        clean, _, _ = distributed_bearing_localization(directed, rotations, exact, rng.standard_normal((10, 3)),
                                                       dt=LOCALIZATION_DT, iterations=iterations)
        noiseless.append(localization_rmse_m(clean, truth))
        noisy = perturb_bearings(exact, np.radians(LOCALIZATION_NOISE_DEG), 3, rng)
        estimate, _, history = distributed_bearing_localization(directed, rotations, noisy, rng.standard_normal((10, 3)),
                                                                dt=LOCALIZATION_DT, iterations=iterations)
        world = np.einsum("eji,ej->ei", rotations[directed[:, 0]], noisy)
        central, _ = centralized_bearing_localization(directed, world, 10)
        distributed_errors.append(localization_rmse_m(estimate, truth))
        central_errors.append(localization_rmse_m(central, truth))
        ratios.append(distributed_errors[-1] / central_errors[-1])
    plotting.log_curves(out_dir / "cost.png", np.arange(len(history)), {"phi, last run (2 deg noise)": history},
                        xlabel=f"iteration (dt = {LOCALIZATION_DT})", ylabel="phi (eq. 5)", title="bearing-only localization")
    metrics = {
        "runs": runs,
        "error_ratio_to_centralized": float(np.mean(ratios)),
        "max_error_ratio_to_centralized": float(np.max(ratios)),
        "distributed_rmse_m": float(np.mean(distributed_errors)),
        "centralized_rmse_m": float(np.mean(central_errors)),
        "noiseless_max_rmse_m": float(np.max(noiseless)),
    }
    paper = {"error_ratio_to_centralized": "distributed close to centralized (Fig. 10, qualitative)"}
    notes = ("10 nodes uniform in a 10 m cube, knn:6, known rotations, 2 deg bearing noise; errors after similarity "
             "(Procrustes) alignment; centralized = bounded least squares of the same cost (scipy lsq_linear). With noise "
             "the distributed iterate reaches the best shape quickly but then only shrinks slowly toward the lambda >= 1 "
             "face (a near-flat scale direction), so it is a scale-free estimate and can beat the constrained optimum")
    return {"metrics": metrics, "paper": paper, "notes": notes}


def tron_exp(out_dir: Path, seeds: int | None, quick: bool = False) -> dict:
    """Tron Fig. 13: 3 agents with a leader: scale +0.2 m, equilateral to isosceles, group motion."""
    side_m = 1.0
    angles = np.radians([0.0, 120.0, 240.0])
    base = np.stack([np.cos(angles), np.sin(angles), np.ones(3)], axis=1) * np.array([side_m / np.sqrt(3)] * 2 + [1.0])
    edges = [(0, 1), (0, 2), (1, 2)]
    steps = 150 if quick else 600  # 40 s at 15 Hz; quick: 10 s, all of it in the leader's motion
    common = dict(law="bearing_distance", range_edges=edges, gain=1.0, max_speed_mps=0.5, dt_s=1.0 / 15.0, dimension=3)
    leader_still = {0: np.zeros(3)}
    bigger = base[0] + (base - base[0]) * (side_m + 0.2) / side_m
    scale_run = simulate_bearing_formation(base, bigger, edges, steps=steps, leaders=leader_still, **common)
    legs_m, base_m = 1.3, 1.0
    apex = base[0]
    direction = (base[1:].mean(axis=0) - apex) / np.linalg.norm(base[1:].mean(axis=0) - apex)
    side = np.cross(direction, [0.0, 0.0, 1.0])
    height = np.sqrt(legs_m**2 - (base_m / 2) ** 2)
    isosceles = np.array([apex, apex + height * direction + side * base_m / 2, apex + height * direction - side * base_m / 2])
    shape_run = simulate_bearing_formation(base, isosceles, edges, steps=steps, leaders=leader_still, **common)
    rng = np.random.default_rng(seeds or 13)

    def leader_command(time_s: float) -> np.ndarray:
        return np.array([0.15, 0.05, 0.05]) if time_s < 20.0 else np.zeros(3)

    motion_run = simulate_bearing_formation(base, base, edges, steps=steps, leaders={0: leader_command}, **common)
    noisy_run = simulate_bearing_formation(base, base, edges, steps=steps, leaders={0: leader_command},
                                           bearing_noise_rad=np.radians(3.0), rng=rng, **common)
    moving = motion_run["time_s"] < 20.0
    for name, run in (("scale", scale_run), ("shape", shape_run), ("motion", motion_run)):
        plotting.lines(out_dir / f"{name}_errors.png", run["time_s"],
                       {"max bearing error (deg)": run["bearing_error_deg"].max(axis=1),
                        "max distance error (cm)": 100 * run["distance_error_m"].max(axis=1)},
                       xlabel="time (s)", ylabel="error", title=f"Fig. 13 {name}")
        plotting.trajectories_xy(out_dir / f"{name}_xy.png", run["positions"],
                                 {"scale": bigger, "shape": isosceles, "motion": base}[name], edges, title=name)
    metrics = {
        "scale_final_distance_error_m": float(scale_run["distance_error_m"][-1].max()),
        "scale_final_bearing_error_deg": float(scale_run["bearing_error_deg"][-1].max()),
        "shape_final_distance_error_m": float(shape_run["distance_error_m"][-1].max()),
        "shape_final_bearing_error_deg": float(shape_run["bearing_error_deg"][-1].max()),
        "motion_max_bearing_error_while_moving_deg": float(motion_run["bearing_error_deg"][moving].max()),
        "motion_final_bearing_error_deg": float(motion_run["bearing_error_deg"][-1].max()),
        "motion_noisy_plateau_bearing_error_deg": float(np.median(noisy_run["bearing_error_deg"][steps // 2:].max(axis=1))),
    }
    paper = {"motion_noisy_plateau_bearing_error_deg": "~5 (hardware: ellipse-fit noise, camera miscalibration)",
             "scale_final_distance_error_m": "recovers from the step (Fig. 13a)",
             "shape_final_distance_error_m": "recovers from the step (Fig. 13b)"}
    notes = ("leader 0 holds position (scale, shape) or moves at (0.15, 0.05, 0.05) m/s for 20 s (motion); bearings and "
             "distances on all three edges, control at 15 Hz, 0.5 m/s cap; the noisy run adds 3 deg bearing noise")
    return {"metrics": metrics, "paper": paper, "notes": notes}
