"""The MuJoCo world for a scenario: the vehicles' low-level controllers at physics rate, commands, and truth
(what it is built from: sim/world_spec.py)."""

from __future__ import annotations

import math
from typing import Literal, overload

import mujoco
import numpy as np

from control.ground_drive import GROUND_KINDS, GroundLimits
from sim.ground_bases import GroundBases
from sim.mjcf_builder import STANDARD_GRAVITY_MPS2, FloorParams, SurroundingsParams
from sim.physics_views import PointBinding, QuadrotorBinding, VehicleRows, checked_velocity_batch
from sim.point_autopilot import PointAutopilot
from sim.quadrotor_autopilot import FlightMode, GuidanceParams, QuadrotorAutopilot, QuadrotorGains
from sim.vehicles import PointParams, QuadrotorParams
# the specs live apart (no MuJoCo in them); VehicleSpec and WorldSpec are still imported from here
from sim.world_spec import GROUND_SPAWN_TOLERANCE_M, VehicleSpec, VehicleState, VehicleStates, WorldSpec, assemble_mjcf

__all__ = ["PhysicsWorld", "PointBinding", "QuadrotorBinding", "VehicleSpec", "VehicleState", "VehicleStates",
           "WorldSpec"]

_HOLD = int(FlightMode.HOLD)  # modes from HOLD up track a position target: their setpoints follow the state


class PhysicsWorld:
    """MuJoCo model and data for a WorldSpec; step() runs every vehicle's low-level controller at physics rate."""

    def __init__(
        self,
        spec: WorldSpec,
        *,
        point_params: PointParams = PointParams(),
        quadrotor_params: QuadrotorParams = QuadrotorParams(),
        quadrotor_gains: QuadrotorGains = QuadrotorGains(),
        guidance_params: GuidanceParams = GuidanceParams(),
        floor_params: FloorParams = FloorParams(),
        surroundings_params: SurroundingsParams = SurroundingsParams(),
        ground_limits: GroundLimits = GroundLimits(),
    ) -> None:
        self.spec = spec
        self.count = len(spec.vehicles)
        self.timestep_s = 1.0 / spec.physics_hz
        self._step_count = 0
        self.track_closest_pair = False  # set: closest_pair_m() is the least vehicle distance over every step
        self._closest_pair_m = math.inf
        self.mjcf_xml, builders = assemble_mjcf(
            spec, point_params, quadrotor_params, floor_params, surroundings_params
        )
        self.model = mujoco.MjModel.from_xml_string(self.mjcf_xml)
        self.data = mujoco.MjData(self.model)

        model = self.model
        body_id = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)  # noqa: E731
        ordered = [builders[index] for index in range(self.count)]
        self.body_ids = np.array([body_id(b.body_name) for b in ordered], dtype=np.int64)
        self.camera_names_by_vehicle = tuple(b.camera_names for b in ordered)
        self.camera_names = tuple(names[0] for names in self.camera_names_by_vehicle)
        self.marker_geom_names = tuple(b.marker_name for b in ordered)
        self.marker_offsets_body_m = np.array([b.marker_offset_body_m for b in ordered]).reshape(-1, 3)

        kinds = [vehicle.kind for vehicle in sorted(spec.vehicles, key=lambda vehicle: vehicle.index)]
        point_indices = np.array([i for i, kind in enumerate(kinds) if kind != "quadrotor"], dtype=np.int64)
        quad_indices = np.array([i for i, kind in enumerate(kinds) if kind == "quadrotor"], dtype=np.int64)
        points = [builders[int(index)] for index in point_indices]
        quads = [builders[int(index)] for index in quad_indices]
        self._points = PointBinding.of(model, point_indices, points)
        self._quadrotors = QuadrotorBinding.of(model, quad_indices, quads, self.body_ids[quad_indices])
        self._rows = VehicleRows.of(self._points, self._quadrotors)
        self._tracking = self._points.tracking(np.zeros(0, dtype=np.int64))  # set by every step() call
        # The yaw hinge's starting angle (the quadrotors' starting yaw is their body quaternion in the MJCF).
        self.data.qpos[self._points.qpos_addresses[:, 3]] = [b.initial_yaw_rad for b in points]

        self.gravity_mps2 = STANDARD_GRAVITY_MPS2
        self.point_autopilot = PointAutopilot(len(points), point_params.rest_height_m, guidance_params)
        self.quadrotor_autopilot = QuadrotorAutopilot(
            len(quads), quadrotor_params, self.timestep_s, quadrotor_gains, guidance_params, self.gravity_mps2
        )
        # ground bases (omni, unicycle) are point bodies whose controls the ground drive writes at every physics step
        ground_rows = [row for row, index in enumerate(point_indices) if kinds[index] in GROUND_KINDS]
        self.ground = GroundBases([kinds[point_indices[row]] for row in ground_rows], ground_limits)
        self._ground_rows = np.array(ground_rows, dtype=np.int64)
        self._ground_slot = {int(point_indices[row]): slot for slot, row in enumerate(ground_rows)}
        mujoco.mj_forward(self.model, self.data)
        self._velocity_before_last_step_mps = self.velocities_mps()
        self._spawn(point_params.rest_height_m, quadrotor_params.rest_height_m)

    def _spawn(self, point_rest_height_m: float, quadrotor_rest_height_m: float) -> None:
        """Airborne vehicles spawn armed and holding; vehicles at ground level spawn landed (quadrotors disarmed);
        ground bases spawn standing still on their wheels (armed, not landed)."""
        for row, index in enumerate(self._points.indices):
            position_m, yaw_rad = self._pose(index)
            if int(index) in self._ground_slot:  # its guidance only idles (zero velocity): the ground drive drives
                self.point_autopilot.guidance.command_velocity(row, np.zeros(3), 0.0)
                continue
            self.point_autopilot.landed[row] = position_m[2] <= point_rest_height_m + GROUND_SPAWN_TOLERANCE_M
            self.point_autopilot.guidance.hold(row, position_m, yaw_rad)
        for row, index in enumerate(self._quadrotors.indices):
            position_m, yaw_rad = self._pose(index)
            if position_m[2] <= quadrotor_rest_height_m + GROUND_SPAWN_TOLERANCE_M:
                self.quadrotor_autopilot.landed[row] = True
            else:
                self.quadrotor_autopilot.arm(row, position_m, yaw_rad)

    # ---- properties -------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return float(self.data.time)

    @property
    def step_count(self) -> int:
        return self._step_count

    @overload
    def bind(self, kind: Literal["point"]) -> PointBinding: ...
    @overload
    def bind(self, kind: Literal["quadrotor"]) -> QuadrotorBinding: ...

    def bind(self, kind: str) -> PointBinding | QuadrotorBinding:
        """The MuJoCo addresses of one kind's vehicles, one row each in index order (as dm_control's physics.bind).

        `world.bind("point").qpos_addresses` etc.: the world's own cache that step() reads, not a copy.
        """
        if kind == "point":
            return self._points
        if kind == "quadrotor":
            return self._quadrotors
        raise ValueError(f"kind must be 'point' or 'quadrotor': got {kind!r}")

    # ---- commands ---------------------------------------------------------------------------
    def _pose(self, index: int) -> tuple[np.ndarray, float]:
        rotation = self.data.xmat[self.body_ids[index]].reshape(3, 3)
        return self.data.xpos[self.body_ids[index]].copy(), math.atan2(rotation[1, 0], rotation[0, 0])

    def set_velocity_command(self, index: int, velocity_world_mps: np.ndarray, yaw_rate_rps: float = 0.0) -> None:
        """Track a world velocity and yaw rate (a disarmed quadrotor ignores it, as an autopilot would)."""
        velocity = np.asarray(velocity_world_mps, dtype=float)
        if (
            velocity.shape != (3,)
            or not all(map(math.isfinite, velocity.tolist()))
            or not math.isfinite(yaw_rate_rps)
        ):
            raise ValueError(
                f"velocity_world_mps must be 3 finite numbers and yaw_rate_rps finite: got {velocity_world_mps}, {yaw_rate_rps}"
            )
        is_quad, row = self._rows.lookup(index)
        slot = self._ground_slot.get(int(index))
        if slot is not None:
            self.ground.command_world(slot, velocity[:2], float(yaw_rate_rps))
        elif is_quad:
            self.quadrotor_autopilot.command_velocity(row, velocity, float(yaw_rate_rps))
        else:
            self.point_autopilot.guidance.command_velocity(row, velocity, float(yaw_rate_rps))
            self.point_autopilot.landed[row] = False

    def set_velocity_commands(
        self, indices: np.ndarray, velocities_world_mps: np.ndarray, yaw_rates_rps: np.ndarray
    ) -> None:
        """`set_velocity_command` for K vehicles at once: (K,) vehicle indices, (K, 3) world velocities, (K,) yaw rates.

        The same as calling set_velocity_command for each in order (a repeated index: its last command wins).
        Everything is checked before anything is applied.
        """
        checked = checked_velocity_batch(indices, velocities_world_mps, yaw_rates_rps, self.count)
        if checked is None:
            return
        indices, velocities, yaw_rates = checked
        if self._ground_slot:
            ground = np.array([int(i) in self._ground_slot for i in indices.tolist()], dtype=bool)
            if ground.any():
                slots = [self._ground_slot[int(i)] for i in indices[ground].tolist()]
                self.ground.command_world(slots, velocities[ground, :2], yaw_rates[ground])
                indices, velocities, yaw_rates = indices[~ground], velocities[~ground], yaw_rates[~ground]
        quad = self._rows.is_quadrotor[indices]
        rows = self._rows.group_rows[indices]
        if not quad.any():  # all point vehicles: the common case, without the masks
            self.point_autopilot.guidance.command_velocities(rows, velocities, yaw_rates)
            self.point_autopilot.landed[rows] = False
            return
        point = ~quad
        if point.any():
            self.point_autopilot.guidance.command_velocities(rows[point], velocities[point], yaw_rates[point])
            self.point_autopilot.landed[rows[point]] = False
        autopilot = self.quadrotor_autopilot
        armed = quad.copy()
        armed[quad] = autopilot.armed[rows[quad]]  # a disarmed quadrotor ignores the command
        autopilot.landed[rows[armed]] = False
        autopilot.guidance.command_velocities(rows[armed], velocities[armed], yaw_rates[armed])

    def set_body_twist(self, index: int, forward_mps: float, lateral_mps: float, yaw_rate_rps: float) -> None:
        """A ground base's body twist (a ROS robot's cmd_vel), held until the next command; the base's limits apply
        and a unicycle drops the lateral part. A ValueError for a vehicle that is not a ground base."""
        slot = self._ground_slot.get(int(index))
        if slot is None:
            raise ValueError(f"vehicle {index} is not a ground base (omni or unicycle): it takes no body twist")
        self.ground.command_body(slot, float(forward_mps), float(lateral_mps), float(yaw_rate_rps))

    def hold(self, index: int) -> None:
        """Hold the current position and yaw (ignored by a quadrotor that is disarmed or on the ground; a ground base
        stands still)."""
        slot = self._ground_slot.get(int(index))
        if slot is not None:
            self.ground.stop(slot)
            return
        is_quad, row = self._rows.lookup(index)
        position_m, yaw_rad = self._pose(index)
        if is_quad:
            self.quadrotor_autopilot.hold(row, position_m, yaw_rad)
        else:
            self.point_autopilot.guidance.hold(row, position_m, yaw_rad)

    def arm(self, index: int) -> None:
        is_quad, row = self._rows.lookup(index)
        if is_quad:
            self.quadrotor_autopilot.arm(row, *self._pose(index))
        else:
            self.point_autopilot.armed[row] = True

    def disarm(self, index: int) -> None:
        """Quadrotor: motors off, even in flight. Point vehicle: only the flag changes."""
        is_quad, row = self._rows.lookup(index)
        if is_quad:
            self.quadrotor_autopilot.disarm(row)
        else:
            self.point_autopilot.armed[row] = False

    def takeoff(self, index: int, altitude_m: float) -> None:
        """Arm if needed, climb to `altitude_m` (world z) over the current position, then hold there."""
        if not (math.isfinite(altitude_m) and altitude_m > 0.0):
            raise ValueError(f"altitude_m must be a finite height above the floor (> 0): got {altitude_m}")
        if int(index) in self._ground_slot:
            return  # a ground base stays on the ground
        is_quad, row = self._rows.lookup(index)
        position_m, yaw_rad = self._pose(index)
        if is_quad:
            self.quadrotor_autopilot.takeoff(row, position_m, yaw_rad, altitude_m)
        else:
            self.point_autopilot.guidance.takeoff(row, position_m, yaw_rad, altitude_m)
            self.point_autopilot.armed[row] = True
            self.point_autopilot.landed[row] = False

    def land(self, index: int) -> None:
        """Descend over the current position; on the ground the vehicle reports landed and disarms (a ground base
        stands still)."""
        if int(index) in self._ground_slot:
            self.ground.stop(self._ground_slot[int(index)])
            return
        is_quad, row = self._rows.lookup(index)
        position_m, yaw_rad = self._pose(index)
        if is_quad:
            self.quadrotor_autopilot.land(row, position_m, yaw_rad)
        elif not self.point_autopilot.landed[row]:
            # Descend at the landing speed (no target below the floor to slow down for) until standing height.
            self.point_autopilot.guidance.land(row, position_m, yaw_rad, -math.inf)

    # ---- stepping ---------------------------------------------------------------------------
    def _apply_controls(self, all_points: bool = True) -> None:
        """Run the low-level controllers on the current state (after mj_step1) and write data.ctrl.

        all_points False, for the later physics steps of one step() call: only the point vehicles that were
        tracking a position target (HOLD, TAKEOFF, LAND) at the call's first physics step are recomputed. The
        others' setpoints depend on their commands and modes alone, which nothing changes within the call,
        so their controls from the first physics step still stand in data.ctrl.
        """
        data, points, quadrotors = self.data, self._points, self._quadrotors
        if len(points.indices):
            autopilot = self.point_autopilot
            if all_points:
                self._tracking = points.tracking(np.flatnonzero(autopilot.guidance.mode >= _HOLD))
                joint_positions = points.joint_positions(data.qpos)
                position_m = np.add(points.origin_m, joint_positions[:, :3], out=points.position_buffer_m)
                controls = points.controls(data.ctrl)
                if controls is not None:
                    autopilot.velocity_controls(position_m, joint_positions[:, 3], out=controls)
                else:
                    data.ctrl[points.actuator_ids] = autopilot.velocity_controls(position_m, joint_positions[:, 3])
            elif len(self._tracking.rows):
                tracking = self._tracking
                joint_positions = data.qpos[tracking.qpos_addresses]
                data.ctrl[tracking.actuator_ids] = autopilot.velocity_controls(
                    tracking.origin_m + joint_positions[:, :3], joint_positions[:, 3], rows=tracking.rows
                )
            if len(self.ground):  # at every physics step: a unicycle's velocity turns with its heading
                rows = self._ground_rows
                yaws = data.qpos[points.qpos_addresses[rows, 3]]
                data.ctrl[points.actuator_ids[rows]] = self.ground.controls(yaws)
        if len(quadrotors.indices):
            data.ctrl[quadrotors.motor_ids] = self.quadrotor_autopilot.motor_thrusts_n(
                data.xpos[quadrotors.body_ids],
                data.qvel[quadrotors.linear_dof_addresses],
                data.xmat[quadrotors.body_ids].reshape(-1, 3, 3),
                data.qvel[quadrotors.angular_dof_addresses],
            )

    def step(self, duration_s: float) -> None:
        """Advance round(duration_s * physics_hz) physics steps, controllers at every step."""
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ValueError(f"duration_s must be finite and >= 0: got {duration_s}")
        steps = round(duration_s * self.spec.physics_hz)
        model, data = self.model, self.data
        tracking = self.track_closest_pair and self.count > 1
        for step in range(steps):
            mujoco.mj_step1(model, data)
            if tracking:
                self._note_closest_pair()
            self._apply_controls(all_points=step == 0)
            if step == steps - 1:
                self._velocity_before_last_step_mps = np.take(data.qvel, self._rows.linear_dof_addresses)
            mujoco.mj_step2(model, data)
        self._step_count += steps
        if steps:
            # Bring positions, rotations and cameras up to the integrated state for truth and rendering.
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            if tracking:
                self._note_closest_pair()

    def _note_closest_pair(self) -> None:
        p = np.take(self.data.xpos, self.body_ids, axis=0)
        squared = np.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=2)
        np.fill_diagonal(squared, np.inf)
        self._closest_pair_m = min(self._closest_pair_m, math.sqrt(float(squared.min())))

    def move_target(self, x_m: float, y_m: float) -> None:
        """[target] in vision mode: put the target's sphere at (x, y) (its height stays); seen from the next step."""
        body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "target")
        if body < 0:
            raise ValueError("this world has no target marker (WorldSpec.target_marker_radius_m = 0)")
        mocap = self.model.body_mocapid[body]
        self.data.mocap_pos[mocap, :2] = (x_m, y_m)
        mujoco.mj_kinematics(self.model, self.data)

    def take_closest_pair_m(self) -> float:
        """The least distance between two vehicle origins over every physics step since the last call (inf when
        not tracked or no step was made), and start again."""
        closest, self._closest_pair_m = self._closest_pair_m, math.inf
        return closest

    # ---- truth ------------------------------------------------------------------------------
    def positions_m(self) -> np.ndarray:
        """(N, 3) body origins in world frame."""
        return np.take(self.data.xpos, self.body_ids, axis=0)  # = xpos[body_ids], a few times faster

    def velocities_mps(self) -> np.ndarray:
        """(N, 3) body-origin velocities in world frame."""
        return np.take(self.data.qvel, self._rows.linear_dof_addresses)

    def rotations_world_body(self) -> np.ndarray:
        """(N, 3, 3) body-to-world rotations."""
        return np.take(self.data.xmat, self.body_ids, axis=0).reshape(-1, 3, 3)

    def vehicle_states(self) -> VehicleStates:
        """Every vehicle's `vehicle_state` at once, as arrays with one row per vehicle index (for publishing)."""
        data = self.data
        rotations = np.take(data.xmat, self.body_ids, axis=0).reshape(-1, 3, 3)
        velocities = np.take(data.qvel, self._rows.linear_dof_addresses)
        angular = np.zeros((self.count, 3))
        armed = np.zeros(self.count, dtype=bool)
        landed = np.zeros(self.count, dtype=bool)
        points, quadrotors = self._points, self._quadrotors
        if len(points.indices):
            angular[points.indices, 2] = data.qvel[points.dof_addresses[:, 3]]
            armed[points.indices] = self.point_autopilot.armed
            landed[points.indices] = self.point_autopilot.landed
        if len(quadrotors.indices):
            angular[quadrotors.indices] = data.qvel[quadrotors.angular_dof_addresses]
            armed[quadrotors.indices] = self.quadrotor_autopilot.armed
            landed[quadrotors.indices] = self.quadrotor_autopilot.landed
        acceleration = (velocities - self._velocity_before_last_step_mps) / self.timestep_s
        acceleration[:, 2] += self.gravity_mps2
        return VehicleStates(
            positions_m=np.take(data.xpos, self.body_ids, axis=0),
            velocities_world_mps=velocities,
            quaternions_wxyz=np.take(data.xquat, self.body_ids, axis=0),
            angular_velocities_body_rps=angular,
            specific_forces_body_mps2=np.einsum("nji,nj->ni", rotations, acceleration),  # R^T a per vehicle
            armed=armed,
            landed=landed,
        )

    def vehicle_state(self, index: int) -> VehicleState:
        is_quad, row = self._rows.lookup(index)
        data = self.data
        body = self.body_ids[index]
        rotation_world_body = data.xmat[body].reshape(3, 3).copy()
        velocity_world_mps = data.qvel[self._rows.linear_dof_addresses[index]]
        if is_quad:
            angular_velocity_body_rps = data.qvel[self._quadrotors.angular_dof_addresses[row]]
            armed = bool(self.quadrotor_autopilot.armed[row])
            landed = bool(self.quadrotor_autopilot.landed[row])
        else:
            angular_velocity_body_rps = np.array([0.0, 0.0, data.qvel[self._points.dof_addresses[row, 3]]])
            armed = bool(self.point_autopilot.armed[row])
            landed = bool(self.point_autopilot.landed[row])
        acceleration_world_mps2 = (velocity_world_mps - self._velocity_before_last_step_mps[index]) / self.timestep_s
        acceleration_world_mps2[2] += self.gravity_mps2
        return VehicleState(
            position_m=data.xpos[body].copy(),
            velocity_world_mps=velocity_world_mps,
            rotation_world_body=rotation_world_body,
            quaternion_wxyz=data.xquat[body].copy(),
            angular_velocity_body_rps=angular_velocity_body_rps,
            specific_force_body_mps2=rotation_world_body.T @ acceleration_world_mps2,
            armed=armed,
            landed=landed,
        )

    def close(self) -> None:
        """Release the MuJoCo model and data; the world cannot step afterwards."""
        self.model = None
        self.data = None
