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
    from matplotlib.collections import LineCollection

    plot_dir.mkdir(parents=True, exist_ok=True)
    traj, times = arrays["trajectory_m"], arrays["times_s"]
    edges = arrays["edges"]
    if len(traj) == 0:
        return
    final = traj[-1]
    desired = _aligned_desired(plan.desired_m, final)
    fig, ax = plt.subplots(figsize=(6, 6))
    # one collection per kind of line, not an artist per vehicle and edge: hundreds of robots plot in a second
    ax.add_collection(LineCollection(traj[:, :, :2].transpose(1, 0, 2), colors="0.7", linewidths=0.8))
    pairs = np.asarray(plan.edges, dtype=int).reshape(-1, 2)
    ax.add_collection(LineCollection(desired[pairs][:, :, :2], colors="b", linestyles="--", linewidths=0.8))
    ax.add_collection(LineCollection(final[pairs][:, :, :2], colors="r", linewidths=1.0))
    ax.plot(desired[:, 0], desired[:, 1], "bs", mfc="none", label="desired (aligned)")
    ax.plot(traj[0, :, 0], traj[0, :, 1], "rx", label="initial")
    ax.plot(final[:, 0], final[:, 1], "ro", mfc="none", label="final")
    ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper right", fontsize=8)  # "best" searches every line: minutes for a large swarm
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


def write_closest_pair_plot(plot_dir: Path, closest: list[tuple[float, float]], safety_distance_m: float) -> None:
    """plots/closest_pair.png: the least distance between two vehicles over every physics step, against D_c (runs
    whose world tracks it: flocking, safety cbf)."""
    if not closest:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_dir.mkdir(parents=True, exist_ok=True)
    times, distances = np.array(closest).T
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(times, distances, lw=0.9, label="closest pair (every physics step)")
    ax.axhline(safety_distance_m, color="r", ls="--", lw=0.9, label=f"D_c = {safety_distance_m:g} m")
    ax.set_xlabel("sim time [s]")
    ax.set_ylabel("distance [m]")
    ax.set_ylim(bottom=0.0)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(plot_dir / "closest_pair.png", dpi=110)
    plt.close(fig)
