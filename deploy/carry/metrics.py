"""Figures of a collaborative-carrying leg: tracking, box height, obstacle clearance, push settling, watchdog stop."""

from __future__ import annotations

import math

import numpy as np

from control.carry_geometry import gma
from control.carry_velocity import Phase
from deploy.carry.scenario import CarryScenario

DROP_TOLERANCE_M = 0.02
SETTLE_THRESHOLD_M = 0.01


def carry_mask(a: dict) -> np.ndarray:
    """Rows of a leg's log taken in the carrying phase (after the start procedure)."""
    return a["phase"] == Phase.CARRY.value


def leg_metrics(s: CarryScenario, a: dict) -> dict:
    """Every figure of one leg: the common ones, then the obstacle, push and data-cut ones its scenario asks for."""
    metrics = _common_metrics(s, a)
    for extra, fn in ((s.obstacle, _obstacle_metrics), (s.push, _push_metrics), (s.data_cut, _cut_metrics)):
        if extra:
            metrics.update(fn(s, a))
    return metrics


def add_leg(metrics: dict, leg: dict, orientation: str | None) -> str:
    """Fold one leg's figures into the run's (a rotating leg's keys get a suffix); returns the suffix."""
    suffix = "" if orientation in (None, "fixed") else f"_{orientation}"
    metrics.update({f"{k}{suffix}": v for k, v in leg.items()} if suffix else leg)
    metrics["box_dropped"] = bool(metrics["box_dropped"] or leg["box_dropped"])
    return suffix


def empty_metrics() -> dict:
    """The figures every result.json names, before any leg ran."""
    return {"rms_tracking_error_m": None, "box_dropped": False, "min_obstacle_clearance_m": None,
            "push_settle_s": None}


def _common_metrics(s: CarryScenario, a: dict) -> dict:
    tr = carry_mask(a)
    err = np.linalg.norm(a["pose_f"][tr, :2] - a["ref"][tr, :2], axis=1)
    z_err = np.abs(a["obj"][tr, 2] - a["object_height_m"])
    metrics = {
        "rms_tracking_error_m": float(np.sqrt(np.mean(err ** 2))) if np.all(np.isfinite(err)) and len(err) else None,
        "max_tracking_error_m": float(np.max(err)) if np.all(np.isfinite(err)) and len(err) else None,
        "rms_heading_error_rad": (float(np.sqrt(np.mean(gma(a["pose_f"][tr, 2] - a["ref"][tr, 2]) ** 2)))
                                  if np.all(np.isfinite(a["ref"][tr])) and tr.any() else None),
        "box_dropped": bool(a["dropped"] or (len(z_err) and z_err.max() > DROP_TOLERANCE_M)),
        "max_box_height_error_m": float(z_err.max()) if len(z_err) else None,
        "setup_time_s": a["setup_s"],
        # how far the formation centre went while carrying (an operator's push moves it by about the push)
        "formation_moved_xy_m": ((a["pose_f"][tr][-1, :2] - a["pose_f"][tr][0, :2]).tolist() if tr.any() else None),
        "realtime_factor": a["sim_s"] / a["wall_s"],
    }
    return metrics


def _obstacle_metrics(s: CarryScenario, a: dict) -> dict:
    tr = carry_mask(a)
    dist = np.linalg.norm(a["pose_f"][tr, :2] - np.asarray(s.obstacle.xy_m), axis=1)
    goal = np.asarray(s.reference.goal_xy_m)
    final_err = float(np.linalg.norm(a["pose_f"][-1, :2] - goal))
    last = a["t"][tr] >= a["t"][tr][-1] - 10.0
    rms_last = float(np.sqrt(np.mean(np.linalg.norm(a["pose_f"][tr][last, :2] - goal, axis=1) ** 2)))
    return {"min_obstacle_clearance_m": float(dist.min()), "obstacle_d_m": s.obstacle.clearance_m,
            "final_goal_error_m": final_err, "rms_tracking_error_m": rms_last}


def _push_metrics(s: CarryScenario, a: dict) -> dict:
    tr = carry_mask(a)
    t, delta, pose = a["t"][tr], a["delta"][tr], a["pose_f"][tr]
    after = t >= s.push.at_s
    push_dir = np.array([s.push.dx_m, s.push.dy_m]) / max(math.hypot(s.push.dx_m, s.push.dy_m), 1e-12)
    mag = np.linalg.norm(delta[:, :2], axis=1)
    above = np.flatnonzero(after & (mag >= SETTLE_THRESHOLD_M))
    peak = float(mag[after].max()) if after.any() else 0.0
    settle = float(t[above[-1] + 1] - s.push.at_s) if len(above) and above[-1] + 1 < len(t) else None
    moved = float((pose[-1, :2] - pose[after][0, :2]) @ push_dir) if after.any() else 0.0
    return {"push_settle_s": settle, "peak_displacement_m": peak, "formation_moved_along_push_m": moved,
            "final_displacement_m": float(mag[-1])}


def _cut_metrics(s: CarryScenario, a: dict) -> dict:
    t, stopped, speed = a["fine_t"], a["fine_stopped"], a["fine_speed"]
    cut = s.data_cut
    start = cut.at_s
    trip = np.flatnonzero((t >= start) & stopped)
    trip_s = float(t[trip[0]] - start) if len(trip) else None
    still = np.flatnonzero((t >= start) & stopped & (speed < 0.005))
    stop_s = float(t[still[0]] - start) if len(still) else None
    resumed = bool(np.any((t > start + cut.duration_s + 0.2) & ~stopped))
    return {"watchdog_trip_after_cut_s": trip_s, "robots_stopped_after_cut_s": stop_s, "resumed_after_cut": resumed}
