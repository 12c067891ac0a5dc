"""Reproductions of the IBVR seed: two-static-agents triangle and 2 m single-agent distance regulation (eq. 4, 13)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from control.ibvr import IbvrParams, SphereCamera, apparent_area_px2, distance_from_area_m, ibvr_velocity
from control.saturation import saturate_speed
from deploy.reproductions import plotting

CAMERA = SphereCamera(radius_m=0.15, focal_px=600.0)
PARAMS = IbvrParams(gain=1.5e-7, camera=CAMERA, dimension=2)
DT_S = 0.04  # 25 Hz, the seed's perception rate
MAX_SPEED_MPS = 0.3


def _run(start_m: np.ndarray, static_m: np.ndarray, desired_m: np.ndarray, steps: int, rng: np.random.Generator,
         area_noise: float) -> tuple[np.ndarray, np.ndarray]:
    """Mobile agent under eq. 13 with areas from eq. 4 (multiplicative noise area_noise); returns positions and distances."""
    desired_areas = apparent_area_px2(desired_m, CAMERA)
    position = start_m.copy()
    positions, distances = [position.copy()], [np.linalg.norm(static_m - position, axis=1)]
    for _ in range(steps):
        offsets = static_m - position
        areas = apparent_area_px2(np.linalg.norm(offsets, axis=1), CAMERA, exact=True)
        areas = areas * (1.0 + area_noise * rng.standard_normal(len(areas)))
        velocity = saturate_speed(ibvr_velocity(offsets, areas, desired_areas, PARAMS), MAX_SPEED_MPS)
        position = position + DT_S * velocity
        positions.append(position.copy())
        distances.append(np.linalg.norm(static_m - position, axis=1))
    return np.array(positions), np.array(distances)


def _experiment(out_dir: Path, seeds: int | None, static_m: np.ndarray, desired_m: np.ndarray, label: str,
                quick: bool = False) -> dict:
    runs = seeds or 10
    rng = np.random.default_rng(25)
    steps = 600 if quick else 4000  # quick: 24 s instead of 160 s (the noisy figure reads the last 500 steps)
    final_errors, noisy_errors, settle = [], [], []
    for run in range(runs):
        # Start 1-4 m from the static agents' centroid: the law's gain falls as s^3 ~ d^-6, so a far start crawls.
        angle, radius = rng.uniform(0.0, 2.0 * np.pi), rng.uniform(1.0, 4.0)
        start = static_m.mean(axis=0) + radius * np.array([np.cos(angle), np.sin(angle), 0.0])
        while np.min(np.linalg.norm(static_m - start, axis=1)) < 0.6:
            angle = rng.uniform(0.0, 2.0 * np.pi)
            start = static_m.mean(axis=0) + radius * np.array([np.cos(angle), np.sin(angle), 0.0])
        positions, distances = _run(start, static_m, desired_m, steps, rng, 0.0)
        error = np.abs(distances - desired_m).max(axis=1)
        final_errors.append(float(error[-1]))
        inside = np.flatnonzero(error >= 0.05)
        settle.append(float(DT_S * (inside[-1] + 1)) if len(inside) else 0.0)
        _, noisy = _run(start, static_m, desired_m, steps, rng, 0.05)
        noisy_errors.append(float(np.abs(noisy[-500:] - desired_m).max(axis=1).mean()))
        if run == 0:
            time_s = DT_S * np.arange(steps + 1)
            plotting.lines(out_dir / "distance.png", time_s, {f"distance to static agent {k}": distances[:, k]
                                                              for k in range(len(static_m))},
                           xlabel="time (s)", ylabel="m", title=f"{label}: IBVR distance regulation", hline=float(desired_m[0]))
            plotting.trajectories_xy(out_dir / "trajectory.png", np.concatenate(
                [positions[:, None, :], np.repeat(static_m[None], len(positions), axis=0)], axis=1),
                np.concatenate([positions[-1:], static_m]), [], title=f"{label}: mobile agent path")
    metrics = {
        "runs": runs,
        "converged_runs_5cm": int(sum(e < 0.05 for e in final_errors)),
        "desired_distance_m": float(desired_m[0]),
        "final_max_distance_error_m": max(final_errors),
        "max_time_to_5cm_s": max(settle),
        "noisy_5pct_area_mean_distance_error_m": float(np.mean(noisy_errors)),
        "area_model_error_at_desired_m": float(abs(distance_from_area_m(
            apparent_area_px2(desired_m[0], CAMERA, exact=True), CAMERA) - desired_m[0])),
    }
    return metrics


def ibvr_triangle(out_dir: Path, seeds: int | None, quick: bool = False) -> dict:
    """IBVR seed V-A.1: one mobile agent keeps equal distance (2 m) from two static agents, from random starts."""
    static = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    metrics = _experiment(out_dir, seeds, static, np.array([2.0, 2.0]), "triangle", quick)
    paper = {"final_max_distance_error_m": "did not converge on hardware (detector failed to generalise, Fig. 26)"}
    notes = ("starts 1-4 m from the static agents' centroid; static agents 2 m apart, desired 2 m to each (an equilateral triangle), sphere r = 0.15 m, f = 600 px, "
             "kappa 1.5e-7, 25 Hz, 0.3 m/s cap, 160 s; the world uses the exact cap area, the law the far-field eq. 4. A start "
             "near the line through the static agents sits by a saddle and creeps (eq. 13 weights edges by s^2 ~ d^-4)")
    return {"metrics": metrics, "paper": paper, "notes": notes}


def ibvr_distance(out_dir: Path, seeds: int | None, quick: bool = False) -> dict:
    """IBVR seed V-A.2: single-agent regulation to 2 m from one static agent, from random starts."""
    metrics = _experiment(out_dir, seeds, np.array([[0.0, 0.0, 0.0]]), np.array([2.0]), "distance", quick)
    paper = {"desired_distance_m": 2.0, "final_max_distance_error_m": "error converges toward zero (Fig. 27)"}
    notes = ("starts 1-4 m away; sphere r = 0.15 m, f = 600 px, kappa 1.5e-7, 25 Hz, 0.3 m/s cap; the world uses the exact cap area "
             "(eq. 1), the law the far-field eq. 4, so the model bias is area_model_error_at_desired_m")
    return {"metrics": metrics, "paper": paper, "notes": notes}
