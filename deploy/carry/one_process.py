"""Collaborative-carrying reproductions (thesis §5.6-5.9) in one process: MuJoCo world + cascaded MPC brain."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from control.carry_geometry import gma
from control.carry_velocity import CarryMeasurement
from deploy.carry.metrics import add_leg, empty_metrics, leg_metrics
from deploy.carry.plots import write_carry_plots
from deploy.carry.processes import publish_push, run_carry_processes
from deploy.carry.scenario import (SCENARIO_DIR, CarryScenario, load_carry_scenario, make_cascade, reference_fn,
                                   scenario_legs, world_params)
from deploy.reproductions.result_json import json_safe
from sim.carry_world import CarryWorld

__all__ = ["SCENARIO_DIR", "CarryScenario", "load_carry_scenario", "publish_push", "run_carry", "run_carry_processes",
           "run_leg", "write_carry_plots"]


def run_leg(scenario: CarryScenario, orientation: str | None = None, duration_s: float | None = None) -> dict:
    """Simulate one leg: start procedure then carrying; returns logged arrays (10 Hz) and timing figures."""
    s = scenario
    rng = np.random.default_rng(s.seed)
    wp = world_params(s)
    world = CarryWorld(wp)
    cascade = make_cascade(s, wp)
    params = cascade.params
    reference = reference_fn(s, orientation)
    n_phys = int(round(params.inner_period_s / wp.timestep_s))
    duration = s.duration_s if duration_s is None else duration_s
    log: dict[str, list] = {k: [] for k in ("t", "phase", "pose_f", "ref", "obj", "rpy", "delta", "delta_d",
                                            "bases", "stopped", "speed", "grip", "fine_t", "fine_stopped",
                                            "fine_speed")}
    stamps = np.zeros(4)
    held_pose = None
    pushed = False
    tick = 0
    wall0 = time.perf_counter()
    truth = world.truth()
    while True:
        now = truth.time_s
        t_tr = None if cascade.carry_start_s is None else now - cascade.carry_start_s
        if t_tr is None and now > s.setup_timeout_s:
            raise RuntimeError(f"start procedure did not finish within {s.setup_timeout_s} s (phase "
                               f"{cascade.phase.value})")
        if t_tr is not None and t_tr >= duration:
            break
        poses = truth.base_poses.copy()
        if s.mocap_noise_m:
            poses[:, :2] += rng.normal(0.0, s.mocap_noise_m, (3, 2))
        stamps[:] = now
        cut = s.data_cut
        if cut and t_tr is not None and cut.at_s <= t_tr < cut.at_s + cut.duration_s:
            if held_pose is None:
                held_pose = (poses[cut.base].copy(), now)
            poses[cut.base], stamps[cut.base] = held_pose
        else:
            held_pose = None
        if s.push and t_tr is not None and not pushed and t_tr >= s.push.at_s:
            world.push(s.push.dx_m, s.push.dy_m, s.push.hold_s)
            pushed = True
        meas = CarryMeasurement(poses, truth.object_position_m, truth.object_rpy_rad, truth.arm_ee_in_base_m,
                                stamps.copy(), truth.operator_contact)
        cmd = cascade.step(meas, now, reference)
        world.set_base_velocity(cmd.base_velocity_body)
        world.set_arm_targets(cmd.arm_targets_in_base_m)
        if cmd.close_grippers != truth.grippers_closed and not truth.dropped:
            world.close_grippers(cmd.close_grippers)
        if s.data_cut and cascade.carry_start_s is not None:
            log["fine_t"].append(now - cascade.carry_start_s)
            log["fine_stopped"].append(cmd.stopped)
            log["fine_speed"].append(float(np.max(np.linalg.norm(truth.base_velocity_world[:, :2], axis=1))))
        if tick % 10 == 0:
            t_tr = None if cascade.carry_start_s is None else now - cascade.carry_start_s
            log["t"].append(now if t_tr is None else t_tr)
            log["phase"].append(cmd.phase.value)
            log["pose_f"].append(cmd.formation_pose)
            log["ref"].append(reference(t_tr) if (reference is not None and t_tr is not None)
                              else np.full(3, np.nan))
            log["obj"].append(truth.object_position_m)
            log["rpy"].append(truth.object_rpy_rad)
            log["delta"].append(np.r_[truth.object_position_m[:2] - cmd.formation_pose[:2],
                                      gma(truth.object_rpy_rad[2] - cmd.formation_pose[2])])
            log["delta_d"].append(cmd.displacement_target)
            log["bases"].append(truth.base_poses)
            log["stopped"].append(cmd.stopped)
            log["speed"].append(float(np.max(np.linalg.norm(truth.base_velocity_world[:, :2], axis=1))))
            log["grip"].append(truth.dropped)
        world.step(n_phys)
        truth = world.truth()
        tick += 1
    arrays = {k: np.asarray(v) for k, v in log.items()}
    arrays["wall_s"] = time.perf_counter() - wall0
    arrays["sim_s"] = truth.time_s
    arrays["setup_s"] = cascade.carry_start_s
    arrays["dropped"] = truth.dropped
    arrays["object_height_m"] = params.object_height_m
    return arrays


def run_carry(name: str, out_dir: Path, duration_s: float | None = None) -> dict:
    """`zenflock carry NAME --out DIR`: carry-circle | carry-obstacle | carry-push (or a scenario path) in this
    process; writes out_dir/result.json.

    result.json: name, description, metrics (rms_tracking_error_m, box_dropped, min_obstacle_clearance_m,
    push_settle_s and more), paper, notes, plots. duration_s overrides each leg's carrying time (short test runs).
    """
    scenario = load_carry_scenario(name)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics = empty_metrics()
    for orientation in scenario_legs(scenario):
        arrays = run_leg(scenario, orientation, duration_s)
        suffix = add_leg(metrics, leg_metrics(scenario, arrays), orientation)
        np.savez_compressed(out_dir / f"log{suffix}.npz", **{k: v for k, v in arrays.items()})
        write_carry_plots(out_dir, scenario, arrays, suffix)
    result = json_safe({
        "name": scenario.name, "description": scenario.description, "metrics": metrics,
        "paper": {"acceptance": "circle fixed RMS < 0.05 m, rotating < 0.08 m; box never dropped (height within "
                                "0.02 m); obstacle clearance > d; push displacement < 0.01 m within 30 s"},
        "notes": "one process: MuJoCo world + cascaded MPC brain at 100 Hz inner / 10 Hz outer",
        "plots": sorted(p.name for p in out_dir.glob("*.png")),
    })
    (out_dir / "result.json").write_text(json.dumps(result, indent=2) + "\n")
    return result

