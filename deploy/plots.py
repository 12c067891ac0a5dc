"""Run plots like Tron Fig. 11: trajectories with the desired formation, bearing and distance error per edge."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _aligned_desired(desired: np.ndarray, final: np.ndarray) -> np.ndarray:
    """Desired formation translated and scaled onto the final one (least squares, no rotation)."""
    d = desired - desired.mean(axis=0)
    f = final - final.mean(axis=0)
    scale = float(np.sum(d * f) / max(np.sum(d * d), 1e-12))
    return final.mean(axis=0) + max(scale, 0.0) * d


def write_run_plots(plot_dir: Path, plan, arrays: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_dir.mkdir(parents=True, exist_ok=True)
    traj, times = arrays["trajectory_m"], arrays["times_s"]
    edges = arrays["edges"]
    if len(traj) == 0:
        return
    final = traj[-1]
    desired = _aligned_desired(plan.desired_m, final)
    fig, ax = plt.subplots(figsize=(6, 6))
    for i in range(traj.shape[1]):
        ax.plot(traj[:, i, 0], traj[:, i, 1], color="0.7", lw=0.8)
    for i, j in plan.edges:
        ax.plot(*desired[[i, j], :2].T, "b--", lw=0.8)
        ax.plot(*final[[i, j], :2].T, "r-", lw=1.0)
    ax.plot(desired[:, 0], desired[:, 1], "bs", mfc="none", label="desired (aligned)")
    ax.plot(traj[0, :, 0], traj[0, :, 1], "rx", label="initial")
    ax.plot(final[:, 0], final[:, 1], "ro", mfc="none", label="final")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{plan.scenario.name}: trajectories")
    fig.tight_layout()
    fig.savefig(plot_dir / "trajectories_xy.png", dpi=110)
    plt.close(fig)

    for name, key, ylabel, log in (("bearing_error.png", "bearing_error_deg", "bearing error [deg]", True),
                                   ("distance_error.png", "distance_error_m", "distance error [m]", False)):
        values = arrays[key]
        if values.size == 0:
            continue
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for k, (i, j) in enumerate(edges):
            ax.plot(times, np.maximum(values[:, k], 1e-6) if log else values[:, k], lw=0.8, label=f"{i}-{j}")
        if log:
            ax.set_yscale("log")
        ax.set_xlabel("sim time [s]")
        ax.set_ylabel(ylabel)
        if len(edges) <= 16:
            ax.legend(ncol=4, fontsize=6)
        fig.tight_layout()
        fig.savefig(plot_dir / name, dpi=110)
        plt.close(fig)
