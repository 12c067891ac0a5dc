"""The `estimation` block of summary.json: the rotation and position estimates the agents reported in their
statuses, against the truth, after removing the gauge; and the plot of those errors over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from control.bearing_localization import centralized_bearing_localization, similarity_align
from control.rotation_estimation import rotation_errors_rad
from sim.local_frames import LocalFrames

SERIES_STEP_S = 0.25  # the error-over-time plot takes every agent's latest report at this spacing


def true_rotations(plan) -> np.ndarray:
    """(N, 3, 3): each agent's true R_i, the world frame -> its odometry frame (Tron's convention, eq. 2)."""
    s = plan.scenario
    n = s.agents.count
    if s.estimation.frame != "local" or s.world.vehicles == "external":  # autopilots' frames: north-aligned, own home
        return np.repeat(np.eye(3)[None], n, axis=0)
    frames = LocalFrames.seeded(n, s.estimation.local_offset_m, s.seed, s.dimension)
    return np.swapaxes(frames.rotations_world_odometry(), -1, -2)


def rotation_errors_deg(estimates: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Errors of the rotations after the one global rotation that fits them best (the gauge)."""
    return np.degrees(rotation_errors_rad(estimates, truth)) if len(estimates) >= 2 else np.zeros(0)


def position_errors_m(estimates_m: np.ndarray, truth_m: np.ndarray, scale_free: bool) -> np.ndarray:
    """Errors of the positions after the best similarity (bearings only: scale is unobservable) or rigid motion."""
    if len(estimates_m) < 2:
        return np.zeros(0)
    aligned = similarity_align(estimates_m, truth_m, allow_scale=scale_free)
    return np.linalg.norm(aligned - truth_m, axis=1)


def _truth_at(record, time_s: float) -> np.ndarray | None:
    if not record.times_s:
        return None
    k = min(int(np.searchsorted(record.times_s, time_s - 1e-9)), len(record.times_s) - 1)
    return record.positions_m[k]


class _Latest:
    """Every agent's latest reported estimate, and the errors of those of the agents alive at the end."""

    def __init__(self, record) -> None:
        self.record, self.alive = record, set(record.alive_at_end)
        self.truth_rotations = true_rotations(record.plan)
        self.scale_free = record.plan.scenario.estimation.position == "bearing"
        self.rotations: dict[int, np.ndarray] = {}
        self.positions: dict[int, tuple[float, np.ndarray]] = {}  # agent -> (time reported, T_i)

    def take(self, time_s: float, agent: int, rotation: list[float], position: list[float]) -> None:
        if rotation:
            self.rotations[agent] = np.asarray(rotation, dtype=float).reshape(3, 3)
        if position:
            self.positions[agent] = (time_s, np.asarray(position, dtype=float))

    def errors(self) -> tuple[np.ndarray, np.ndarray]:
        agents = sorted(self.rotations.keys() & self.alive)
        rotation = (rotation_errors_deg(np.array([self.rotations[i] for i in agents]), self.truth_rotations[agents])
                    if agents else np.zeros(0))
        agents = sorted(self.positions.keys() & self.alive)
        truth = [_truth_at(self.record, self.positions[i][0]) for i in agents]
        if not agents or any(t is None for t in truth):
            return rotation, np.zeros(0)
        position = position_errors_m(np.array([self.positions[i][1] for i in agents]),
                                     np.array([t[i] for t, i in zip(truth, agents)]), self.scale_free)
        return rotation, position


def _stats(values: np.ndarray, kinds: tuple[str, str]) -> dict:
    if values.size == 0:
        return {k: None for k in kinds}
    out = {"max": float(values.max())}
    if "median" in kinds:
        out["median"] = float(np.median(values))
    if "rmse" in kinds:
        out["rmse"] = float(np.sqrt(np.mean(values ** 2)))
    return out


def centralized_rmse_m(record) -> float | None:
    """RMSE (after the same alignment) of the centralized least-squares localization (eq. 16 + 22 over every edge at
    once) of the measurements in the agents' last shares: their bearings in the common frame (rotated with the R_j
    each shared beside them) and, for bearing_distance, their ranges. None without shares or truth."""
    alive = sorted(set(record.alive_at_end) & record.last_shares.keys())
    if len(alive) < 2 or not record.positions_m:
        return None
    index = {a: k for k, a in enumerate(alive)}
    ranges = record.plan.scenario.estimation.position == "bearing_distance"
    directed, bearings, distances = [], [], []
    for agent in alive:
        share = record.last_shares[agent]
        flat = share.values.get("rotation")
        to_common = np.asarray(flat, dtype=float).reshape(3, 3).T if flat and len(flat) == 9 else np.eye(3)
        for row in share.bearings:
            if row.neighbour in index:
                directed.append((index[agent], index[row.neighbour]))
                bearings.append(to_common @ np.asarray(row.bearing_world, dtype=float))
                distances.append(row.range_m if ranges and np.isfinite(row.range_m) else np.nan)
    if not directed:
        return None
    solution, _ = centralized_bearing_localization(np.array(directed), np.array(bearings), len(alive),
                                                   np.array(distances))
    errors = position_errors_m(solution, record.positions_m[-1][alive], not ranges)
    return float(np.sqrt(np.mean(errors ** 2)))


def estimation_summary(record) -> tuple[dict | None, dict]:
    """(the summary block, or None when no agent reported an estimate; arrays for the plot)."""
    samples = sorted(record.estimates, key=lambda row: row[0])
    if not samples:
        return None, {}
    latest = _Latest(record)
    series: dict[str, list[float]] = {k: [] for k in ("times_s", "rotation_max_deg", "rotation_median_deg",
                                                       "position_max_m", "position_rmse_m")}
    next_s = -np.inf
    for k, sample in enumerate(samples):
        latest.take(*sample)
        if sample[0] >= next_s or k == len(samples) - 1:
            rotation, position = latest.errors()
            if rotation.size or position.size:
                series["times_s"].append(sample[0])
                series["rotation_max_deg"].append(float(rotation.max()) if rotation.size else np.nan)
                series["rotation_median_deg"].append(float(np.median(rotation)) if rotation.size else np.nan)
                series["position_max_m"].append(float(position.max()) if position.size else np.nan)
                series["position_rmse_m"].append(float(np.sqrt(np.mean(position ** 2))) if position.size else np.nan)
                next_s = sample[0] + SERIES_STEP_S
    rotation, position = latest.errors()
    block = {"agents": int(max(rotation.size, position.size))}
    if latest.rotations:
        block["rotation_error_deg"] = _stats(rotation, ("max", "median"))
    if latest.positions:
        block["position_error_m"] = _stats(position, ("max", "rmse"))
        centralized = centralized_rmse_m(record)
        block["position_error_m"]["centralized_rmse"] = centralized
        block["position_error_m"]["rmse_over_centralized"] = (
            block["position_error_m"]["rmse"] / centralized if centralized and block["position_error_m"]["rmse"]
            is not None else None)
    return block, {k: np.array(v) for k, v in series.items()}


def write_estimation_plot(plot_dir: Path, series: dict) -> None:
    """plots/estimation_error.png: rotation error (deg) and position error (m) over time, after the gauge."""
    if not series or len(series["times_s"]) == 0:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    t = series["times_s"]
    for key, label in (("rotation_max_deg", "rotation, max [deg]"), ("rotation_median_deg", "rotation, median [deg]"),
                       ("position_max_m", "position, max [m]"), ("position_rmse_m", "position, RMSE [m]")):
        if np.any(np.isfinite(series[key])):
            ax.semilogy(t, np.maximum(series[key], 1e-6), label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("error after the gauge")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(plot_dir / "estimation_error.png", dpi=110)
    plt.close(fig)
