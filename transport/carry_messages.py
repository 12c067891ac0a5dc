"""Wire structs of the collaborative-carrying run (thesis MPC): world state, manipulator commands, push and cut."""

from __future__ import annotations

import msgspec


class TransportStateMsg(msgspec.Struct, kw_only=True):
    """world -> brain and agents, every step: motion capture (with per-source stamps) and the arms' joint state."""

    v: int = 1
    step: int
    time_s: float
    base_poses: list[list[float]]
    base_stamps_s: list[float]
    object_position_m: list[float]
    object_rpy_rad: list[float]
    object_stamp_s: float
    arm_ee_in_base_m: list[list[float]]
    grippers_closed: bool
    operator_contact: bool
    transport_time_s: float | None = None


class ManipulatorCmdMsg(msgspec.Struct, kw_only=True):
    """brain -> agent i (agent/<i>/transport_cmd) and agent i -> world (vehicle/<i>/transport_cmd)."""

    v: int = 1
    agent: int
    step: int
    time_s: float
    base_velocity_body: list[float]
    arm_target_in_base_m: list[float]
    close_gripper: bool
    stopped: bool = False
    transport_time_s: float | None = None


class PushMsg(msgspec.Struct, kw_only=True):
    """ops/push: the operator's hand moves the object by (dx, dy) [m] and holds it for hold_s [s]."""

    v: int = 1
    dx_m: float
    dy_m: float = 0.0
    hold_s: float = 10.0


class CutMsg(msgspec.Struct, kw_only=True):
    """ops/cut: motion capture stops updating one base for duration_s (fault injection)."""

    v: int = 1
    base: int
    duration_s: float
