"""The `estimation` block of summary.json: the rotation (and position) estimates the agents reported in their
statuses, against the truth, after removing the gauge; and the plot of those errors over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from control.rotation_estimation import rotation_errors_rad
from sim.local_frames import LocalFrames

SERIES_STEP_S = 0.25  # the error-over-time plot takes every agent's latest report at this spacing


def true_rotations(plan) -> np.ndarray:
    """(N, 3, 3): each agent's true R_i, the world frame -> its odometry frame (Tron's convention, eq. 2)."""
    s = plan.scenario
    n = s.agents.count
    if s.estimation.frame != "local":
        return np.repeat(np.eye(3)[None], n, axis=0)
    frames = LocalFrames.seeded(n, s.estimation.local_offset_m, s.seed, s.dimension)
    return np.swapaxes(frames.rotations_world_odometry(), -1, -2)


def _rotation_errors_deg(latest: dict[int, np.ndarray], agents: list[int], truth: np.ndarray) -> np.ndarray:
    """Errors of the agents' latest rotations after the one global rotation that fits them best (the gauge)."""
    if len(agents) < 2:
        return np.zeros(0)
    return np.degrees(rotation_errors_rad(np.array([latest[i] for i in agents]), truth[agents]))


def estimation_summary(record) -> tuple[dict | None, dict]:
    """(the summary block, or None when no agent reported an estimate; arrays for the plot)."""
    samples = sorted(record.estimates, key=lambda row: row[0])
    if not samples:
        return None, {}
    truth = true_rotations(record.plan)
    alive = set(record.alive_at_end)
    latest: dict[int, np.ndarray] = {}
    times, worst, middle = [], [], []
    next_s = -np.inf
    for k, (time_s, agent, rotation) in enumerate(samples):
        latest[agent] = np.asarray(rotation, dtype=float).reshape(3, 3)
        if time_s >= next_s or k == len(samples) - 1:
            errors = _rotation_errors_deg(latest, sorted(latest.keys() & alive), truth)
            if errors.size:
                times.append(time_s)
                worst.append(float(errors.max()))
                middle.append(float(np.median(errors)))
                next_s = time_s + SERIES_STEP_S
    final = _rotation_errors_deg(latest, sorted(latest.keys() & alive), truth)
    block = {"agents": int(final.size),
             "rotation_error_deg": ({"max": float(final.max()), "median": float(np.median(final))}
                                    if final.size else {"max": None, "median": None})}
    return block, {"times_s": np.array(times), "rotation_max_deg": np.array(worst),
                   "rotation_median_deg": np.array(middle)}


def write_estimation_plot(plot_dir: Path, series: dict) -> None:
    """plots/estimation_error.png: the rotation error (max and median over the agents) over time."""
    if not series or len(series["times_s"]) == 0:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.semilogy(series["times_s"], np.maximum(series["rotation_max_deg"], 1e-6), label="rotation, max")
    ax.semilogy(series["times_s"], np.maximum(series["rotation_median_deg"], 1e-6), label="rotation, median")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("error after the gauge [deg]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(plot_dir / "estimation_error.png", dpi=110)
    plt.close(fig)
