"""The thesis' figures of a collaborative-carrying leg: pose per axis, displacement, xy path, box height."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from deploy.carry.metrics import carry_mask
from deploy.carry.scenario import CarryScenario, GoalReference


def write_carry_plots(out_dir: Path, s: CarryScenario, a: dict, suffix: str = "") -> None:
    """The thesis' figures: reference vs actual per axis (5.6.1-2), displacement (5.6.3-4 / 5.9.2-3), xy path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = carry_mask(a)
    t, pose, ref, delta, delta_d = a["t"][tr], a["pose_f"][tr], a["ref"][tr], a["delta"][tr], a["delta_d"][tr]
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    pose, ref = pose.copy(), ref.copy()
    pose[:, 2] = np.unwrap(pose[:, 2])
    if np.all(np.isfinite(ref[:, 2])):
        ref[:, 2] = np.unwrap(ref[:, 2])
    for k, label in enumerate(("x [m]", "y [m]", "theta [rad]")):
        if s.push:
            axes[k].plot(t, 10 * delta[:, k], "g-", lw=0.8, label="displacement x10")
        else:
            axes[k].plot(t, ref[:, k], "C1--", label="reference")
        axes[k].plot(t, pose[:, k], "C0-", label="formation")
        axes[k].set_ylabel(label)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("carrying time [s]")
    fig.suptitle(f"{s.name}{suffix}: formation pose")
    fig.tight_layout()
    fig.savefig(out_dir / f"pose_per_axis{suffix}.png", dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for k, label in enumerate(("delta x [m]", "delta y [m]", "delta theta [rad]")):
        axes[k].plot(t, delta_d[:, k], "C1--", label="target delta^d")
        axes[k].plot(t, delta[:, k], "C0-", label="measured delta (eq. 4.14)")
        axes[k].set_ylabel(label)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("carrying time [s]")
    fig.tight_layout()
    fig.savefig(out_dir / f"displacement{suffix}.png", dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 6))
    if np.all(np.isfinite(ref[:, :2])):
        ax.plot(ref[:, 0], ref[:, 1], "C1--", label="reference")
    ax.plot(pose[:, 0], pose[:, 1], "C0-", label="formation centre")
    bases = a["bases"][tr]
    for i in range(3):
        ax.plot(bases[:, i, 0], bases[:, i, 1], color="0.7", lw=0.6)
    if isinstance(s.reference, GoalReference):
        ax.plot(*s.reference.goal_xy_m, "C1*", ms=12, label="goal")
    if s.obstacle:
        for radius, style in ((s.obstacle.radius_m, "r-"), (s.obstacle.clearance_m, "r:")):
            phi = np.linspace(0, 2 * math.pi, 100)
            ax.plot(s.obstacle.xy_m[0] + radius * np.cos(phi), s.obstacle.xy_m[1] + radius * np.sin(phi), style)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / f"path_xy{suffix}.png", dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 2.5))
    ax.plot(a["t"], a["obj"][:, 2], "C0-")
    ax.axhline(a["object_height_m"], color="C1", ls="--")
    ax.set_xlabel("time [s] (setup, then carrying)")
    ax.set_ylabel("box height [m]")
    fig.tight_layout()
    fig.savefig(out_dir / f"box_height{suffix}.png", dpi=100)
    plt.close(fig)
