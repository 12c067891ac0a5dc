"""Collaborative-transport reproductions (thesis §5.6-5.9) in one process: MuJoCo world + cascaded MPC brain."""

from __future__ import annotations

import json
import math
import time
import tomllib
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from control.transport_geometry import gma
from control.transport_mpc import NavigationMPCParams
from deploy.reproduce import json_safe
from control.transport_velocity import (DisplacementMPCParams, InputWatchdog, Phase, TransportCascade,
                                        TransportMeasurement, TransportParams)
from sim.transport_world import TransportWorld, TransportWorldParams

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "scenarios"
TRANSPORT_REPRODUCTIONS = ("transport-circle", "transport-obstacle", "transport-push")
DROP_TOLERANCE_M = 0.02
SETTLE_THRESHOLD_M = 0.01


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CircleReference(_Strict):
    kind: Literal["circle"] = "circle"
    radius_m: float = Field(0.5, gt=0)
    period_s: float = Field(180.0, gt=0)
    theta0_rad: float = math.pi / 2
    orientations: list[Literal["fixed", "rotating"]] = ["fixed", "rotating"]


class GoalReference(_Strict):
    kind: Literal["goal"] = "goal"
    goal_xy_m: tuple[float, float]
    theta_rad: float = math.pi / 2


class OperatorReference(_Strict):
    kind: Literal["operator"] = "operator"


class Obstacle(_Strict):
    xy_m: tuple[float, float]
    radius_m: float = Field(0.15, gt=0)
    clearance_m: float = Field(..., gt=0, description="d of eq. 4.13: minimum formation-centre distance")


class Push(_Strict):
    at_s: float = Field(..., ge=0, description="transport time of the push")
    dx_m: float = 0.05
    dy_m: float = 0.0
    hold_s: float = Field(10.0, gt=0)


class DataCut(_Strict):
    base: int = Field(..., ge=0, le=2)
    at_s: float = Field(..., ge=0)
    duration_s: float = Field(1.0, gt=0)


class TransportScenario(_Strict):
    """One transport-*.toml file."""

    name: str
    description: str = ""
    duration_s: float = Field(..., gt=0, description="transport phase length, after the start procedure")
    setup_timeout_s: float = Field(60.0, gt=0)
    object_xy_m: tuple[float, float] = (0.0, 0.0)
    side_m: float = Field(0.9, gt=0)
    reference: CircleReference | GoalReference | OperatorReference = Field(..., discriminator="kind")
    obstacle: Obstacle | None = None
    push: Push | None = None
    data_cut: DataCut | None = None
    mocap_noise_m: float = Field(0.0, ge=0)
    reference_preview: bool = Field(True, description="give the navigation MPC the reference over its horizon "
                                                      "(false: the current reference held, as in eq. 4.11)")
    displacement_r: tuple[float, float, float, float, float, float] = Field(
        (0.5, 0.5, 0.5, 0.1, 0.1, 0.1), description="R of eq. 4.16; the thesis' 4 on rotation turns the box too slowly")
    obstacle_influence_m: float | None = Field(0.4, gt=0)
    seed: int = 1


def load_transport_scenario(name_or_path: str | Path) -> TransportScenario:
    """A scenario by name (scenarios/NAME.toml) or path; a wrong key or value raises ValueError naming it."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    try:
        return TransportScenario(**tomllib.loads(path.read_text()))
    except FileNotFoundError:
        raise ValueError(f"no transport scenario {str(name_or_path)!r}: expected {path}") from None
    except ValidationError as error:
        first = error.errors()[0]
        raise ValueError(f"{path.name}: {'.'.join(str(p) for p in first['loc'])}: {first['msg']}") from None


def _reference_fn(scenario: TransportScenario, orientation: str | None):
    ref = scenario.reference
    if isinstance(ref, CircleReference):
        w = 2 * math.pi / ref.period_s
        spin = w if orientation == "rotating" else 0.0
        return lambda t: np.array([ref.radius_m * math.cos(w * t), ref.radius_m * math.sin(w * t),
                                   ref.theta0_rad + spin * t])
    if isinstance(ref, GoalReference):
        goal = np.array([*ref.goal_xy_m, ref.theta_rad])
        return lambda t: goal
    return None


def run_leg(scenario: TransportScenario, orientation: str | None = None, duration_s: float | None = None) -> dict:
    """Simulate one leg: start procedure then transport; returns logged arrays (10 Hz) and timing figures."""
    s = scenario
    rng = np.random.default_rng(s.seed)
    object_xy = s.object_xy_m
    if isinstance(s.reference, CircleReference):
        object_xy = (s.reference.radius_m, 0.0)
    theta0 = s.reference.theta0_rad if isinstance(s.reference, CircleReference) else math.pi / 2
    world_params = TransportWorldParams(
        side_m=s.side_m, object_xy_m=object_xy, object_yaw_rad=theta0,
        obstacle_xy_m=s.obstacle.xy_m if s.obstacle else None,
        obstacle_radius_m=s.obstacle.radius_m if s.obstacle else 0.15)
    world = TransportWorld(world_params)
    params = TransportParams(side_m=s.side_m, grasp_points_m=tuple(map(tuple, world_params.grasp_points_in_object())),
                             arm_home_m=tuple(world_params.arm_home_in_base()), object_height_m=0.45,
                             displacement=DisplacementMPCParams(r=tuple(s.displacement_r)),
                             navigation=NavigationMPCParams(influence_clearance_m=s.obstacle_influence_m))
    cascade = TransportCascade(params, reference_preview=s.reference_preview)
    if s.obstacle:
        cascade.obstacles = [(*s.obstacle.xy_m, s.obstacle.clearance_m)]
    reference = _reference_fn(s, orientation)
    n_phys = int(round(params.inner_period_s / world_params.timestep_s))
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
        t_tr = None if cascade.transport_start_s is None else now - cascade.transport_start_s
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
        meas = TransportMeasurement(poses, truth.object_position_m, truth.object_rpy_rad, truth.arm_ee_in_base_m,
                                    stamps.copy(), truth.operator_contact)
        cmd = cascade.step(meas, now, reference)
        world.set_base_velocity(cmd.base_velocity_body)
        world.set_arm_targets(cmd.arm_targets_in_base_m)
        if cmd.close_grippers != truth.grippers_closed and not truth.dropped:
            world.close_grippers(cmd.close_grippers)
        if s.data_cut and cascade.transport_start_s is not None:
            log["fine_t"].append(now - cascade.transport_start_s)
            log["fine_stopped"].append(cmd.stopped)
            log["fine_speed"].append(float(np.max(np.linalg.norm(truth.base_velocity_world[:, :2], axis=1))))
        if tick % 10 == 0:
            t_tr = None if cascade.transport_start_s is None else now - cascade.transport_start_s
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
    arrays["setup_s"] = cascade.transport_start_s
    arrays["dropped"] = truth.dropped
    arrays["object_height_m"] = params.object_height_m
    return arrays


def _transport_mask(a: dict) -> np.ndarray:
    return a["phase"] == Phase.TRANSPORT.value


def _leg_metrics(s: TransportScenario, a: dict) -> dict:
    tr = _transport_mask(a)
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
        "realtime_factor": a["sim_s"] / a["wall_s"],
    }
    return metrics


def _obstacle_metrics(s: TransportScenario, a: dict) -> dict:
    tr = _transport_mask(a)
    dist = np.linalg.norm(a["pose_f"][tr, :2] - np.asarray(s.obstacle.xy_m), axis=1)
    goal = np.asarray(s.reference.goal_xy_m)
    final_err = float(np.linalg.norm(a["pose_f"][-1, :2] - goal))
    last = a["t"][tr] >= a["t"][tr][-1] - 10.0
    rms_last = float(np.sqrt(np.mean(np.linalg.norm(a["pose_f"][tr][last, :2] - goal, axis=1) ** 2)))
    return {"min_obstacle_clearance_m": float(dist.min()), "obstacle_d_m": s.obstacle.clearance_m,
            "final_goal_error_m": final_err, "rms_tracking_error_m": rms_last}


def _push_metrics(s: TransportScenario, a: dict) -> dict:
    tr = _transport_mask(a)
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


def _cut_metrics(s: TransportScenario, a: dict) -> dict:
    t, stopped, speed = a["fine_t"], a["fine_stopped"], a["fine_speed"]
    cut = s.data_cut
    start = cut.at_s
    trip = np.flatnonzero((t >= start) & stopped)
    trip_s = float(t[trip[0]] - start) if len(trip) else None
    still = np.flatnonzero((t >= start) & stopped & (speed < 0.005))
    stop_s = float(t[still[0]] - start) if len(still) else None
    resumed = bool(np.any((t > start + cut.duration_s + 0.2) & ~stopped))
    return {"watchdog_trip_after_cut_s": trip_s, "robots_stopped_after_cut_s": stop_s, "resumed_after_cut": resumed}


def run_transport(name: str, out_dir: Path, duration_s: float | None = None) -> dict:
    """Run transport-circle | transport-obstacle | transport-push (or a scenario path); write out_dir/result.json.

    result.json: name, description, metrics (rms_tracking_error_m, box_dropped, min_obstacle_clearance_m,
    push_settle_s and more), paper, notes, plots. duration_s overrides each leg's transport time (short test runs).
    """
    scenario = load_transport_scenario(name)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics: dict = {"rms_tracking_error_m": None, "box_dropped": False, "min_obstacle_clearance_m": None,
                     "push_settle_s": None}
    legs = scenario.reference.orientations if isinstance(scenario.reference, CircleReference) else [None]
    for orientation in legs:
        arrays = run_leg(scenario, orientation, duration_s)
        leg = _leg_metrics(scenario, arrays)
        if scenario.obstacle:
            leg.update(_obstacle_metrics(scenario, arrays))
        if scenario.push:
            leg.update(_push_metrics(scenario, arrays))
        if scenario.data_cut:
            leg.update(_cut_metrics(scenario, arrays))
        suffix = "" if orientation in (None, "fixed") else f"_{orientation}"
        if orientation == "rotating":
            metrics.update({f"{k}{suffix}": v for k, v in leg.items()})
            metrics["box_dropped"] = bool(metrics["box_dropped"] or leg["box_dropped"])
        else:
            metrics.update(leg)
        np.savez_compressed(out_dir / f"log{suffix}.npz", **{k: v for k, v in arrays.items()})
        write_transport_plots(out_dir, scenario, arrays, suffix)
    result = json_safe({
        "name": scenario.name, "description": scenario.description, "metrics": metrics,
        "paper": {"acceptance": "circle fixed RMS < 0.05 m, rotating < 0.08 m; box never dropped (height within "
                                "0.02 m); obstacle clearance > d; push displacement < 0.01 m within 30 s"},
        "notes": "one process: MuJoCo world + cascaded MPC brain at 100 Hz inner / 10 Hz outer",
        "plots": sorted(p.name for p in out_dir.glob("*.png")),
    })
    (out_dir / "result.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def write_transport_plots(out_dir: Path, s: TransportScenario, a: dict, suffix: str = "") -> None:
    """The thesis' figures: reference vs actual per axis (5.6.1-2), displacement (5.6.3-4 / 5.9.2-3), xy path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = _transport_mask(a)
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
    axes[-1].set_xlabel("transport time [s]")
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
    axes[-1].set_xlabel("transport time [s]")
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
    ax.set_xlabel("time [s] (setup, then transport)")
    ax.set_ylabel("box height [m]")
    fig.tight_layout()
    fig.savefig(out_dir / f"box_height{suffix}.png", dpi=100)
    plt.close(fig)



# ---- the same reproduction as real processes over Zenoh (router, world, brain, three manipulator agents) ----------

def _world_params(s: TransportScenario) -> TransportWorldParams:
    object_xy = (s.reference.radius_m, 0.0) if isinstance(s.reference, CircleReference) else s.object_xy_m
    theta0 = s.reference.theta0_rad if isinstance(s.reference, CircleReference) else math.pi / 2
    return TransportWorldParams(side_m=s.side_m, object_xy_m=object_xy, object_yaw_rad=theta0,
                                obstacle_xy_m=s.obstacle.xy_m if s.obstacle else None,
                                obstacle_radius_m=s.obstacle.radius_m if s.obstacle else 0.15)


def _cascade(s: TransportScenario, wp: TransportWorldParams) -> TransportCascade:
    params = TransportParams(side_m=s.side_m, grasp_points_m=tuple(map(tuple, wp.grasp_points_in_object())),
                             arm_home_m=tuple(wp.arm_home_in_base()), object_height_m=0.45,
                             displacement=DisplacementMPCParams(r=tuple(s.displacement_r)),
                             navigation=NavigationMPCParams(influence_clearance_m=s.obstacle_influence_m))
    cascade = TransportCascade(params, reference_preview=s.reference_preview)
    if s.obstacle:
        cascade.obstacles = [(*s.obstacle.xy_m, s.obstacle.clearance_m)]
    return cascade


async def _role(role: str, s: TransportScenario, endpoint: str, prefix: str, out: Path, orientation: str | None,
                duration_s: float) -> None:
    """One process of a multi-process leg: 'world', 'brain' or 'agent<i>'."""
    import asyncio

    import msgspec

    from sim.transport_world import ManipulatorCmdMsg, TransportStateMsg, serve_transport_world
    from transport.session import SessionConfig, Transport

    enc, dec = msgspec.msgpack.encode, msgspec.msgpack.decode
    with Transport(SessionConfig(connect=(endpoint,))) as t:
        t.liveliness_token(f"{prefix}/agent/{role}")
        if role == "world":
            await asyncio.sleep(1.0)  # let the brain and agents subscribe before step 0
            log = await serve_transport_world(t, prefix, TransportWorld(_world_params(s)))
            np.savez_compressed(out / f"world_{orientation}.npz", **log)
            return
        state_in = t.subscribe(f"{prefix}/world/transport_state", maxlen=4)
        if role == "brain":
            cascade, reference = _cascade(s, _world_params(s)), _reference_fn(s, orientation)
            cmd_out = [t.publisher(f"{prefix}/agent/{i}/transport_cmd") for i in range(3)]
            log: dict[str, list] = {k: [] for k in ("step", "t", "phase", "pose_f", "ref", "delta", "delta_d",
                                                    "stopped")}
            last_rx = time.monotonic()
            while True:
                items = await state_in.wait(1.0)  # may return [] on a spurious wake-up: not a timeout
                if not items:
                    if time.monotonic() - last_rx > 120.0:
                        raise RuntimeError("brain: no world state for 120 s")
                    continue
                last_rx = time.monotonic()
                st = dec(items[-1].payload, type=TransportStateMsg)
                meas = TransportMeasurement(np.array(st.base_poses), np.array(st.object_position_m),
                                            np.array(st.object_rpy_rad), np.array(st.arm_ee_in_base_m),
                                            np.array([*st.base_stamps_s, st.object_stamp_s]), st.operator_contact)
                cmd = cascade.step(meas, st.time_s, reference)
                t_tr = None if cascade.transport_start_s is None else st.time_s - cascade.transport_start_s
                for i in range(3):
                    cmd_out[i].put(enc(ManipulatorCmdMsg(
                        agent=i, step=st.step, time_s=st.time_s, base_velocity_body=cmd.base_velocity_body[i].tolist(),
                        arm_target_in_base_m=cmd.arm_targets_in_base_m[i].tolist(),
                        close_gripper=cmd.close_grippers, stopped=cmd.stopped, transport_time_s=t_tr)))
                obj, rpy = meas.object_position_m, meas.object_rpy_rad
                for name, value in (("step", st.step), ("t", st.time_s if t_tr is None else t_tr),
                                    ("phase", cmd.phase.value), ("pose_f", cmd.formation_pose),
                                    ("ref", reference(t_tr) if reference is not None and t_tr is not None
                                     else np.full(3, np.nan)),
                                    ("delta", np.r_[obj[:2] - cmd.formation_pose[:2],
                                                    gma(rpy[2] - cmd.formation_pose[2])]),
                                    ("delta_d", cmd.displacement_target), ("stopped", cmd.stopped)):
                    log[name].append(value)
                if t_tr is not None and t_tr >= duration_s:
                    t.put(f"{prefix}/ops/stop", b"")
                    np.savez_compressed(out / f"brain_{orientation}.npz", **{k: np.asarray(v) for k, v in log.items()})
                    return
        index = int(role.removeprefix("agent"))
        brain_in = t.subscribe(f"{prefix}/agent/{index}/transport_cmd", maxlen=16)
        stop_in = t.subscribe(f"{prefix}/ops/stop", maxlen=1)
        out_pub = t.publisher(f"{prefix}/vehicle/{index}/transport_cmd")
        watchdog, last = InputWatchdog(), None
        while not stop_in.drain():
            items = await state_in.wait(1.0)
            if not items:
                continue
            st = dec(items[-1].payload, type=TransportStateMsg)
            deadline = asyncio.get_running_loop().time() + 0.2
            received = brain_in.drain()
            while True:  # lockstep: wait briefly for the brain's command for this step
                for item in received:
                    last = dec(item.payload, type=ManipulatorCmdMsg)
                remaining = deadline - asyncio.get_running_loop().time()
                if (last is not None and last.step >= st.step) or remaining <= 0:
                    break
                received = await brain_in.wait(remaining)
            if last is None:
                continue
            fresh = watchdog.fresh(st.time_s, [last.time_s])  # §4.4.1: a stale brain command stops this robot
            out_pub.put(enc(ManipulatorCmdMsg(
                agent=index, step=st.step, time_s=st.time_s,
                base_velocity_body=last.base_velocity_body if fresh else [0.0, 0.0, 0.0],
                arm_target_in_base_m=last.arm_target_in_base_m, close_gripper=last.close_gripper,
                stopped=last.stopped or not fresh, transport_time_s=last.transport_time_s)))


def _merge_logs(world: dict, brain: dict, object_height_m: float) -> dict:
    """Per-step world truth and brain log -> the arrays run_leg returns (10 Hz rows plus per-step fine_*)."""
    steps = np.intersect1d(world["step"], brain["step"])
    w = {k: v[np.searchsorted(world["step"], steps)] for k, v in world.items()}
    b = {k: v[np.searchsorted(brain["step"], steps)] for k, v in brain.items()}
    tr = b["phase"] == Phase.TRANSPORT.value
    arrays = {k: b[k][::10] for k in ("t", "phase", "pose_f", "ref", "delta", "delta_d", "stopped")}
    arrays.update({k: w[k][::10] for k in ("obj", "rpy", "bases", "speed")})
    arrays["grip"] = w["dropped"][::10]
    arrays.update(fine_t=b["t"][tr], fine_stopped=b["stopped"][tr], fine_speed=w["speed"][tr])
    arrays.update(dropped=bool(w["dropped"].any()), object_height_m=object_height_m, sim_s=0.0, wall_s=1.0,
                  setup_s=float(steps[np.argmax(tr)] * 0.01) if tr.any() else None)
    return arrays


def run_transport_processes(name: str, out_dir: Path, duration_s: float | None = None, timeout_s: float = 900.0,
                            swarm: str = "transport", endpoint: str | None = None) -> dict:
    """As run_transport, but every robot, the world and the brain are processes talking over a Zenoh router.

    The supervisor (this process) hosts the router (on endpoint, default a free loopback port), spawns world, brain
    and agent0..2 per leg, injects the scenario's push (ops/push) and data cut (ops/cut) at their transport times,
    then merges the logs. Raises RuntimeError naming the processes that failed (their logs are in out_dir).
    """
    import asyncio
    import os
    import subprocess
    import sys
    import threading

    import msgspec

    from deploy.processes import child_env, free_tcp_port
    from sim.transport_world import CutMsg, PushMsg, TransportStateMsg
    from transport.router import serve_router
    from transport.session import SessionConfig, Transport

    scenario = load_transport_scenario(name)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    endpoint = endpoint or f"tcp/127.0.0.1:{free_tcp_port()}"  # a fixed one lets `zenflock push` reach the run
    ready, stop = threading.Event(), threading.Event()
    router = threading.Thread(target=serve_router, args=([endpoint],), kwargs={"ready": ready, "stop": stop},
                              daemon=True)
    router.start()
    ready.wait(10.0)
    prefix = f"zf/{swarm}"
    duration = scenario.duration_s if duration_s is None else duration_s
    legs = scenario.reference.orientations if isinstance(scenario.reference, CircleReference) else [None]
    metrics: dict = {"rms_tracking_error_m": None, "box_dropped": False, "min_obstacle_clearance_m": None,
                     "push_settle_s": None}
    source = name if Path(name).suffix else str(SCENARIO_DIR / f"{name}.toml")

    async def supervise(children: list) -> None:
        with Transport(SessionConfig(connect=(endpoint,))) as t:
            state_in = t.subscribe(f"{prefix}/world/transport_state", maxlen=4)
            pushed = cut = False
            while any(c.poll() is None for c in children) and not any(c.returncode for c in children):
                for item in await state_in.wait(0.5):
                    tt = msgspec.msgpack.decode(item.payload, type=TransportStateMsg).transport_time_s
                    if tt is None:
                        continue
                    if scenario.push and not pushed and tt >= scenario.push.at_s:
                        p = scenario.push
                        t.put(f"{prefix}/ops/push", msgspec.msgpack.encode(PushMsg(dx_m=p.dx_m, dy_m=p.dy_m,
                                                                                   hold_s=p.hold_s)))
                        pushed = True
                    if scenario.data_cut and not cut and tt >= scenario.data_cut.at_s:
                        c = scenario.data_cut
                        t.put(f"{prefix}/ops/cut", msgspec.msgpack.encode(CutMsg(base=c.base, duration_s=c.duration_s)))
                        cut = True

    try:
        for orientation in legs:
            wall0 = time.perf_counter()
            children = []
            for role in ("brain", "agent0", "agent1", "agent2", "world"):
                log = open(out_dir / f"{role}_{orientation}.log", "wb")
                children.append(subprocess.Popen(
                    [sys.executable, "-m", "deploy.transport_run", source, "--out", str(out_dir), "--role", role,
                     "--endpoint", endpoint, "--prefix", prefix, "--orientation", str(orientation),
                     "--duration", str(duration)], stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                    env=child_env(), cwd=os.getcwd()))
                log.close()
            try:
                asyncio.run(asyncio.wait_for(supervise(children), timeout_s))
            finally:
                for c in children:
                    if c.poll() is None:
                        c.terminate()
                        try:
                            c.wait(10)
                        except subprocess.TimeoutExpired:
                            c.kill()
                            c.wait()
            failed = [c.args[c.args.index("--role") + 1] for c in children if c.returncode not in (0, None)]
            if failed:
                raise RuntimeError(f"transport processes failed: {failed} (logs in {out_dir})")
            arrays = _merge_logs(dict(np.load(out_dir / f"world_{orientation}.npz")),
                                 dict(np.load(out_dir / f"brain_{orientation}.npz")), 0.45)
            arrays["wall_s"] = time.perf_counter() - wall0
            arrays["sim_s"] = float(arrays["t"][-1]) + (arrays["setup_s"] or 0.0)
            leg = _leg_metrics(scenario, arrays)
            for extra, fn in ((scenario.obstacle, _obstacle_metrics), (scenario.push, _push_metrics),
                              (scenario.data_cut, _cut_metrics)):
                if extra:
                    leg.update(fn(scenario, arrays))
            suffix = "" if orientation in (None, "fixed") else f"_{orientation}"
            metrics.update({f"{k}{suffix}": v for k, v in leg.items()} if suffix else leg)
            metrics["box_dropped"] = bool(metrics["box_dropped"] or leg["box_dropped"])
            write_transport_plots(out_dir, scenario, arrays, suffix)
    finally:
        stop.set()
        router.join(10.0)  # the router closes its session before the interpreter exits
    result = json_safe({"name": scenario.name, "description": scenario.description, "metrics": metrics,
                         "notes": "processes: Zenoh router, world (MuJoCo, lockstep), brain, agent0..2",
                         "plots": sorted(p.name for p in out_dir.glob("*.png"))})
    (out_dir / "result.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def publish_push(dx_m: float, dy_m: float = 0.0, hold_s: float = 10.0, *, endpoint: str = "tcp/127.0.0.1:7447",
                 swarm: str = "transport") -> None:
    """`zenflock push --dx 0.05 --dy 0`: one PushMsg on zf/<swarm>/ops/push through the router at endpoint."""
    import asyncio

    import msgspec

    from sim.transport_world import PushMsg
    from transport.session import SessionConfig, Transport

    if not (math.isfinite(dx_m) and math.isfinite(dy_m) and hold_s > 0):
        raise ValueError(f"push needs finite dx, dy and hold_s > 0: got {dx_m}, {dy_m}, {hold_s}")

    async def send() -> None:
        with Transport(SessionConfig(connect=(endpoint,))) as t:
            await asyncio.sleep(0.3)  # let the session reach the router
            t.put(f"zf/{swarm}/ops/push", msgspec.msgpack.encode(PushMsg(dx_m=dx_m, dy_m=dy_m, hold_s=hold_s)))
            await asyncio.sleep(0.2)

    asyncio.run(send())


if __name__ == "__main__":
    import argparse
    import asyncio

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("name", help=f"one of {', '.join(TRANSPORT_REPRODUCTIONS)} or a scenario .toml path")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--processes", action="store_true", help="run as router + world + brain + 3 agents")
    parser.add_argument("--role", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--endpoint", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--prefix", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--orientation", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        from deploy.processes import exit_with_parent

        exit_with_parent()
        scen = load_transport_scenario(args.name)
        asyncio.run(_role(args.role, scen, args.endpoint, args.prefix, args.out,
                          None if args.orientation == "None" else args.orientation, args.duration))
    else:
        run = run_transport_processes if args.processes else run_transport
        print(json.dumps(run(args.name, args.out, args.duration)["metrics"], indent=2))
