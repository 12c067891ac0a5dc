"""PhysicsWorld's MuJoCo address caches per vehicle kind (after dm_control's Binding), reached with bind(kind)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.vehicles import PointVehicleBuilder, QuadrotorBuilder


def _contiguous_block(addresses: np.ndarray) -> slice | None:
    """The slice a (P, k) address array covers when it is start, start + 1, ... in row-major order, else None."""
    if addresses.size == 0:
        return None
    start = int(addresses.flat[0])
    if not np.array_equal(addresses.ravel(), np.arange(start, start + addresses.size)):
        return None
    return slice(start, start + addresses.size)


def _addresses(values: list, width: int) -> np.ndarray:
    """A read-only (rows, width) int64 array: the world's own addresses, not to be written through a binding."""
    return _read_only(np.array(values, dtype=np.int64).reshape(-1, width))


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True)
class TrackingPoints:
    """The point rows tracking a position target (HOLD, TAKEOFF, LAND) at a step() call's first physics step."""

    # Performance optimization: the later physics steps of the call recompute only these rows (the others' setpoints
    # cannot change within the call), so their addresses are gathered once per call, not once per physics step.
    rows: np.ndarray  # (T,) rows among the point vehicles
    qpos_addresses: np.ndarray  # (T, 4)
    actuator_ids: np.ndarray  # (T, 4)
    origin_m: np.ndarray  # (T, 3)


@dataclass(slots=True)
class PointBinding:
    """The point vehicles' joints (x, y, z slides, yaw hinge) and velocity actuators, one row per point vehicle."""

    # Performance optimization: joint and actuator names are resolved to addresses once, here, so a physics step
    # is array indexing only.
    indices: np.ndarray  # (P,) vehicle indices, ascending
    qpos_addresses: np.ndarray  # (P, 4) x, y, z, yaw
    dof_addresses: np.ndarray  # (P, 4)
    actuator_ids: np.ndarray  # (P, 4)
    origin_m: np.ndarray  # (P, 3) world position at zero slide joints: the spawn position
    # Performance optimization: points come first in the MJCF, so their joints and actuators are usually one block
    # each; joint_positions and controls then read and write data through these slices (views) instead of
    # gathering and scattering every physics step. None: not one block (set both to None to force the gather path).
    qpos_block: slice | None
    ctrl_block: slice | None
    # Performance optimization: the (P, 3) positions computed at every step() call's first physics step go here,
    # not into a new array.
    position_buffer_m: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel, indices: np.ndarray, builders: Sequence[PointVehicleBuilder]) -> PointBinding:
        joint = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)  # noqa: E731
        actuator = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)  # noqa: E731
        qpos = _addresses([[model.jnt_qposadr[joint(name)] for name in b.joint_names] for b in builders], 4)
        actuators = _addresses([[actuator(name) for name in b.actuator_names] for b in builders], 4)
        origin_m = _read_only(np.array([b.initial_position_m for b in builders]).reshape(-1, 3))
        return cls(
            indices=_read_only(indices),
            qpos_addresses=qpos,
            dof_addresses=_addresses([[model.jnt_dofadr[joint(name)] for name in b.joint_names] for b in builders], 4),
            actuator_ids=actuators,
            origin_m=origin_m,
            qpos_block=_contiguous_block(qpos),
            ctrl_block=_contiguous_block(actuators),
            position_buffer_m=np.empty_like(origin_m),
        )

    def joint_positions(self, qpos: np.ndarray) -> np.ndarray:
        """(P, 4) x, y, z, yaw joint positions out of data.qpos: a view when they are one block, else a copy."""
        if self.qpos_block is not None:
            return qpos[self.qpos_block].reshape(-1, 4)
        return qpos[self.qpos_addresses]

    def controls(self, ctrl: np.ndarray) -> np.ndarray | None:
        """A (P, 4) view of data.ctrl for the points' actuators when they are one block, else None (scatter instead)."""
        return ctrl[self.ctrl_block].reshape(-1, 4) if self.ctrl_block is not None else None

    def tracking(self, rows: np.ndarray) -> TrackingPoints:
        """The addresses of these point rows, for the later physics steps of one step() call."""
        return TrackingPoints(rows, self.qpos_addresses[rows], self.actuator_ids[rows], self.origin_m[rows])


@dataclass(frozen=True, slots=True)
class QuadrotorBinding:
    """The quadrotors' bodies, free-joint velocities and motors, one row per quadrotor."""

    # Performance optimization: body, joint and motor names are resolved to addresses once, here, so the motor
    # thrusts of every physics step are array indexing only.
    indices: np.ndarray  # (Q,) vehicle indices, ascending
    body_ids: np.ndarray  # (Q,)
    linear_dof_addresses: np.ndarray  # (Q, 3) world-frame linear velocity in data.qvel
    angular_dof_addresses: np.ndarray  # (Q, 3) body-frame angular velocity in data.qvel
    motor_ids: np.ndarray  # (Q, 4)

    @classmethod
    def of(cls, model: mujoco.MjModel, indices: np.ndarray, builders: Sequence[QuadrotorBuilder],
           body_ids: np.ndarray) -> QuadrotorBinding:
        joint = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)  # noqa: E731
        actuator = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)  # noqa: E731
        dof = np.array([model.jnt_dofadr[joint(b.joint_name)] for b in builders], dtype=np.int64)
        return cls(
            indices=_read_only(indices),
            body_ids=_read_only(body_ids),
            linear_dof_addresses=_read_only((dof[:, None] + np.arange(3)).reshape(-1, 3)),
            angular_dof_addresses=_read_only((dof[:, None] + np.arange(3, 6)).reshape(-1, 3)),
            motor_ids=_addresses([[actuator(name) for name in b.motor_names] for b in builders], 4),
        )


@dataclass(frozen=True, slots=True)
class VehicleRows:
    """Per vehicle index: whether it is a quadrotor, its row in its kind's binding, and its linear-velocity dofs."""

    # Performance optimization: commands and truth come by vehicle index; these tables turn one into rows and
    # addresses without a search (arrays for batches, lists of plain bool and int for one vehicle at a time).
    is_quadrotor: np.ndarray  # (N,) bool
    group_rows: np.ndarray  # (N,) row in PointBinding or QuadrotorBinding
    linear_dof_addresses: np.ndarray  # (N, 3) world-frame linear velocity in data.qvel, either kind
    is_quadrotor_list: list[bool]
    group_rows_list: list[int]

    @classmethod
    def of(cls, points: PointBinding, quadrotors: QuadrotorBinding) -> VehicleRows:
        count = len(points.indices) + len(quadrotors.indices)
        is_quadrotor = np.zeros(count, dtype=bool)
        is_quadrotor[quadrotors.indices] = True
        group_rows = np.zeros(count, dtype=np.int64)
        group_rows[points.indices] = np.arange(len(points.indices))
        group_rows[quadrotors.indices] = np.arange(len(quadrotors.indices))
        linear = np.zeros((count, 3), dtype=np.int64)
        linear[points.indices] = points.dof_addresses[:, :3]
        linear[quadrotors.indices] = quadrotors.linear_dof_addresses
        return cls(_read_only(is_quadrotor), _read_only(group_rows), _read_only(linear),
                   is_quadrotor.tolist(), group_rows.tolist())

    def lookup(self, index: int) -> tuple[bool, int]:
        """(is_quadrotor, row in its kind's binding) for a vehicle index, or a ValueError."""
        count = len(self.group_rows_list)
        if not 0 <= int(index) < count:
            raise ValueError(f"vehicle index must be in 0..{count - 1}: got {index}")
        return self.is_quadrotor_list[int(index)], self.group_rows_list[int(index)]


def checked_velocity_batch(indices, velocities_world_mps, yaw_rates_rps,
                           count_vehicles: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """PhysicsWorld.set_velocity_commands' arguments checked (a ValueError naming what is wrong) and reduced to the
    last command per vehicle, as applying them one by one would leave it: (indices int64, (K, 3), (K,)), or None
    when there is none."""
    indices = np.asarray(indices)
    velocities = np.asarray(velocities_world_mps, dtype=float)
    yaw_rates = np.asarray(yaw_rates_rps, dtype=float)
    if indices.ndim != 1 or not (indices.dtype.kind in "iu" or indices.size == 0):
        raise ValueError(
            f"indices must be a 1-D array of integers: got dtype {indices.dtype}, shape {indices.shape}"
        )
    count = indices.shape[0]
    if velocities.shape != (count, 3):
        raise ValueError(
            f"velocities_world_mps must have shape ({count}, 3) for {count} indices: got {velocities.shape}"
        )
    if yaw_rates.shape != (count,):
        raise ValueError(f"yaw_rates_rps must have shape ({count},) for {count} indices: got {yaw_rates.shape}")
    if count == 0:
        return None
    indices = indices.astype(np.int64, copy=False)
    outside = (indices < 0) | (indices >= count_vehicles)
    if outside.any():
        raise ValueError(f"vehicle indices must be in 0..{count_vehicles - 1}: got {indices[outside].tolist()}")
    bad = ~(np.isfinite(velocities).all(axis=1) & np.isfinite(yaw_rates))
    if bad.any():
        raise ValueError(
            f"velocities_world_mps and yaw_rates_rps must be finite: got {velocities[bad].tolist()}, "
            f"{yaw_rates[bad].tolist()} for vehicles {indices[bad].tolist()}"
        )
    # The last command per vehicle, as applying them one by one would leave it.
    reversed_unique, reversed_first = np.unique(indices[::-1], return_index=True)
    if len(reversed_unique) < count:
        keep = count - 1 - reversed_first
        indices, velocities, yaw_rates = indices[keep], velocities[keep], yaw_rates[keep]
    return indices, velocities, yaw_rates
