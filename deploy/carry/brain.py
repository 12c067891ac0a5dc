"""The formation brain of a multi-process carrying run: world state in, the cascaded MPC, one command per robot out."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from control.carry_geometry import gma
from control.carry_velocity import CarryMeasurement
from deploy.carry.scenario import CarryScenario, make_cascade, reference_fn, world_params
from transport.carry_messages import ROBOTS, ManipulatorCmdMsg, latest_state
from transport.keys import Keys
from transport.messages import Counters, encode
from transport.session import Transport

STATE_SILENCE_LIMIT_S = 120.0  # no world state for this long: the brain gives up


async def run_brain(t: Transport, s: CarryScenario, keys: Keys, out: Path, orientation: str | None,
                    duration_s: float) -> Counters:
    """Step the cascade on every world state; after duration_s of carrying send ops/stop and write brain_*.npz.

    Malformed world states are counted (decode_errors, rejected) and dropped; returns the counts.
    """
    state_in = t.subscribe(keys.carry_state(), maxlen=4)
    cascade, reference = make_cascade(s, world_params(s)), reference_fn(s, orientation)
    cmd_out = [t.publisher(keys.carry_brain_cmd(i)) for i in range(ROBOTS)]
    log: dict[str, list] = {k: [] for k in ("step", "t", "phase", "pose_f", "ref", "delta", "delta_d", "stopped")}
    last_rx = time.monotonic()
    counters = Counters()
    while True:
        items = await state_in.wait(1.0)  # may return [] on a spurious wake-up: not a timeout
        st = latest_state([item.payload for item in items], counters)  # malformed ones counted and dropped
        if st is None:
            if time.monotonic() - last_rx > STATE_SILENCE_LIMIT_S:
                raise RuntimeError("brain: no valid world state for 120 s")
            continue
        last_rx = time.monotonic()
        meas = CarryMeasurement(np.array(st.base_poses), np.array(st.object_position_m),
                                np.array(st.object_rpy_rad), np.array(st.arm_ee_in_base_m),
                                np.array([*st.base_stamps_s, st.object_stamp_s]), st.operator_contact)
        cmd = cascade.step(meas, st.time_s, reference)
        t_tr = None if cascade.carry_start_s is None else st.time_s - cascade.carry_start_s
        for i in range(3):
            cmd_out[i].put(encode(ManipulatorCmdMsg(
                agent=i, step=st.step, time_s=st.time_s, base_velocity_body=cmd.base_velocity_body[i].tolist(),
                arm_target_in_base_m=cmd.arm_targets_in_base_m[i].tolist(),
                close_gripper=cmd.close_grippers, stopped=cmd.stopped, carry_time_s=t_tr)))
        obj, rpy = meas.object_position_m, meas.object_rpy_rad
        for name, value in (("step", st.step), ("t", st.time_s if t_tr is None else t_tr),
                            ("phase", cmd.phase.value), ("pose_f", cmd.formation_pose),
                            ("ref", reference(t_tr) if reference is not None and t_tr is not None
                             else np.full(3, np.nan)),
                            ("delta", np.r_[obj[:2] - cmd.formation_pose[:2], gma(rpy[2] - cmd.formation_pose[2])]),
                            ("delta_d", cmd.displacement_target), ("stopped", cmd.stopped)):
            log[name].append(value)
        if t_tr is not None and t_tr >= duration_s:
            t.put(keys.ops("stop"), b"")
            np.savez_compressed(out / f"brain_{orientation}.npz", **{k: np.asarray(v) for k, v in log.items()})
            return counters
