"""Matplotlib (Agg) figures for the reproductions: error curves on a log axis, xy trajectories, tables as bars."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def log_curves(path: Path, x: np.ndarray, curves: dict[str, np.ndarray], *, xlabel: str, ylabel: str, title: str,
               threshold: float | None = None) -> Path:
    """Write one PNG with each curve on a log y axis (values clipped at 1e-16 so zeros stay plottable)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, values in curves.items():
        values = np.asarray(values, dtype=float)
        if values.ndim == 1:
            ax.semilogy(x, np.maximum(values, 1e-16), label=label)
        else:
            for k, column in enumerate(values.T):
                ax.semilogy(x, np.maximum(column, 1e-16), lw=0.7, color=f"C{k % 10}", label=label if k == 0 else None)
    if threshold is not None:
        ax.axhline(threshold, color="k", ls="--", lw=0.8, label=f"{threshold:g}")
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def trajectories_xy(path: Path, positions: np.ndarray, desired: np.ndarray, edges, *, title: str,
                    range_edges=()) -> Path:
    """Tron Fig. 11 top: trajectories (grey), start (red x), final (red o + lines), desired aligned on the final (blue)."""
    plt = _pyplot()
    final = positions[-1]
    d = desired - desired.mean(axis=0)
    f = final - final.mean(axis=0)
    scale = max(float(np.sum(d * f) / max(np.sum(d * d), 1e-12)), 0.0)
    aligned = final.mean(axis=0) + scale * d
    fig, ax = plt.subplots(figsize=(6, 6))
    for agent in range(positions.shape[1]):
        ax.plot(positions[:, agent, 0], positions[:, agent, 1], color="0.6", lw=0.8)
    ax.plot(positions[0, :, 0], positions[0, :, 1], "rx")
    ranged = {tuple(sorted(e)) for e in range_edges}
    for i, j in edges:
        width = 3.0 if (min(i, j), max(i, j)) in ranged else 1.0
        ax.plot(*aligned[[i, j], :2].T, "b--", lw=width)
        ax.plot(*final[[i, j], :2].T, "r-", lw=width, alpha=0.7)
    ax.plot(aligned[:, 0], aligned[:, 1], "bs", mfc="none")
    ax.plot(final[:, 0], final[:, 1], "ro", mfc="none")
    ax.set(xlabel="x (m, east)", ylabel="y (m, north)", title=title)
    ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def lines(path: Path, x: np.ndarray, curves: dict[str, np.ndarray], *, xlabel: str, ylabel: str, title: str,
          hline: float | None = None) -> Path:
    """Write one PNG of plain line plots (linear axes), with an optional horizontal reference line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, values in curves.items():
        ax.plot(x, values, label=label)
    if hline is not None:
        ax.axhline(hline, color="k", ls="--", lw=0.8, label=f"{hline:g}")
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
