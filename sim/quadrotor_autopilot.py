"""Vectorised flight-mode guidance and the quadrotor cascade: velocity -> thrust vector -> attitude -> torques -> X mix."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from sim.mjcf_builder import STANDARD_GRAVITY_MPS2
from sim.multicopter_velocity import QuadrotorGains, VelocityLoop
from sim.vehicles import QuadrotorParams


class FlightMode(IntEnum):
    """What a vehicle's low-level controller is doing."""

    IDLE = 0  # no setpoint: a quadrotor's motors are off, a point vehicle stands still
    VELOCITY = 1  # track a world velocity and a yaw rate
    HOLD = 2  # hold a position and a yaw
    TAKEOFF = 3  # climb to a target altitude over the take-off point, then HOLD
    LAND = 4  # descend over the landing point until the ground stops the vehicle


# Plain ints for the per-step code: attribute lookups on an IntEnum cost microseconds each.
_IDLE, _VELOCITY, _HOLD, _TAKEOFF, _LAND = (int(mode) for mode in FlightMode)


def wrap_angle_rad(angle_rad: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def yaw_from_rotation_rad(rotation_world_body: np.ndarray) -> np.ndarray:
    """(M,) heading of body +x about world +z from (M, 3, 3) body-to-world rotations."""
    return np.arctan2(rotation_world_body[:, 1, 0], rotation_world_body[:, 0, 0])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (M, 3) arrays (np.cross is slow on small arrays)."""
    result = np.empty(a.shape)
    result[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    result[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    result[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return result


def _unit_rows(vectors: np.ndarray) -> np.ndarray:
    """Rows of an (M, 3) array scaled to unit length."""
    return vectors / np.sqrt((vectors * vectors).sum(axis=1))[:, None]


@dataclass(frozen=True)
class GuidanceParams:
    """Outer-loop gains and speed limits shared by point vehicles and quadrotors."""

    position_gain_per_s: float = 1.5
    yaw_gain_per_s: float = 2.0
    max_horizontal_speed_mps: float = 5.0
    max_climb_speed_mps: float = 2.0
    max_descent_speed_mps: float = 1.5
    takeoff_climb_speed_mps: float = 1.0
    land_speed_mps: float = 0.5
    max_yaw_rate_rps: float = 2.0
    takeoff_tolerance_m: float = 0.05

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not value > 0.0:
                raise ValueError(f"{name} must be > 0: got {value}")


class Guidance:
    """Per-vehicle flight modes and their setpoints, turned into velocity and yaw-rate setpoints for all at once."""

    def __init__(self, count: int, params: GuidanceParams = GuidanceParams()) -> None:
        self.params = params
        self.mode = np.full(count, FlightMode.IDLE, dtype=np.int64)
        self.velocity_command_world_mps = np.zeros((count, 3))
        self.yaw_rate_command_rps = np.zeros(count)
        self.target_position_m = np.zeros((count, 3))
        self.target_yaw_rad = np.zeros(count)

    def command_velocity(self, row: int, velocity_world_mps: np.ndarray, yaw_rate_rps: float) -> None:
        self.mode[row] = _VELOCITY
        self.velocity_command_world_mps[row] = velocity_world_mps
        self.yaw_rate_command_rps[row] = yaw_rate_rps

    def command_velocities(self, rows: np.ndarray, velocities_world_mps: np.ndarray, yaw_rates_rps: np.ndarray) -> None:
        """command_velocity for each of (K,) distinct rows at once, from (K, 3) velocities and (K,) yaw rates."""
        self.mode[rows] = _VELOCITY
        self.velocity_command_world_mps[rows] = velocities_world_mps
        self.yaw_rate_command_rps[rows] = yaw_rates_rps

    def hold(self, row: int, position_m: np.ndarray, yaw_rad: float) -> None:
        self.mode[row] = FlightMode.HOLD
        self.target_position_m[row] = position_m
        self.target_yaw_rad[row] = yaw_rad

    def takeoff(self, row: int, position_m: np.ndarray, yaw_rad: float, altitude_m: float) -> None:
        self.mode[row] = FlightMode.TAKEOFF
        self.target_position_m[row] = (position_m[0], position_m[1], altitude_m)
        self.target_yaw_rad[row] = yaw_rad

    def land(self, row: int, position_m: np.ndarray, yaw_rad: float, ground_height_m: float) -> None:
        """Descend over `position_m` toward `ground_height_m` (-inf: until something stops the vehicle)."""
        self.mode[row] = FlightMode.LAND
        self.target_position_m[row] = (position_m[0], position_m[1], ground_height_m)
        self.target_yaw_rad[row] = yaw_rad

    def idle(self, row: int) -> None:
        self.mode[row] = FlightMode.IDLE

    def setpoints(self, position_m: np.ndarray, yaw_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) world velocity and (N,) yaw-rate setpoints from (N, 3) positions and (N,) yaws; ends finished take-offs."""
        velocity_mps, yaw_rate_rps, _ = self.setpoints_and_mode_counts(position_m, yaw_rad)
        return velocity_mps, yaw_rate_rps

    def setpoints_and_mode_counts(
        self, position_m: np.ndarray, yaw_rad: np.ndarray, rows: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """`setpoints`, and how many vehicles were in each FlightMode when it was called.

        With `rows` (K,) given, only those vehicles: position_m (K, 3) and yaw_rad (K,) are theirs, and so are
        the setpoints and counts (every row's setpoint is its own, so they equal those rows of the full call).
        Work is skipped for modes nobody is in: when all track velocity commands, the setpoints are the
        limited commands.
        """
        params = self.params
        mode = self.mode if rows is None else self.mode[rows]
        counts = np.bincount(mode, minlength=len(FlightMode)).tolist()
        tracking_count = sum(counts[_HOLD:])  # HOLD, TAKEOFF, LAND: mode >= HOLD
        all_tracking = 0 < tracking_count == len(mode)  # e.g. the holding few: no commands to merge
        if not all_tracking:
            if rows is None:
                velocity_mps = self.velocity_command_world_mps.copy()
                yaw_rate_rps = self.yaw_rate_command_rps.copy()
            else:
                velocity_mps = self.velocity_command_world_mps[rows]
                yaw_rate_rps = self.yaw_rate_command_rps[rows]
        if tracking_count:
            target_position_m = self.target_position_m if rows is None else self.target_position_m[rows]
            target_yaw_rad = self.target_yaw_rad if rows is None else self.target_yaw_rad[rows]
            if counts[_LAND]:
                # A target at -inf (landing without knowing the ground) gives -inf here, clipped below.
                with np.errstate(invalid="ignore"):
                    position_velocity_mps = params.position_gain_per_s * (target_position_m - position_m)
            else:
                position_velocity_mps = params.position_gain_per_s * (target_position_m - position_m)
            yaw_velocity_rps = params.yaw_gain_per_s * wrap_angle_rad(target_yaw_rad - yaw_rad)
            if all_tracking:
                velocity_mps, yaw_rate_rps = position_velocity_mps, yaw_velocity_rps
            else:
                tracking = mode >= _HOLD
                velocity_mps[tracking] = position_velocity_mps[tracking]
                yaw_rate_rps[tracking] = yaw_velocity_rps[tracking]
            if counts[_TAKEOFF]:
                reached = (mode == _TAKEOFF) & (
                    np.abs(target_position_m[:, 2] - position_m[:, 2]) < params.takeoff_tolerance_m
                )
                mode[reached] = _HOLD
                if rows is not None:
                    self.mode[rows[reached]] = _HOLD
        if counts[_IDLE]:
            idle = mode == _IDLE
            velocity_mps[idle] = 0.0
            yaw_rate_rps[idle] = 0.0
        self._limit(velocity_mps, yaw_rate_rps, mode, any_landing=counts[_LAND] > 0,
                    any_taking_off=counts[_TAKEOFF] > 0)
        return velocity_mps, yaw_rate_rps, counts

    def _limit(
        self, velocity_mps: np.ndarray, yaw_rate_rps: np.ndarray, mode: np.ndarray, *, any_landing: bool,
        any_taking_off: bool,
    ) -> None:
        """Speed limits, in place: horizontal norm, per-mode climb and descent rates, yaw rate.

        `mode` is the rows' modes; any_landing / any_taking_off False say none is in LAND / TAKEOFF, so one
        limit serves all.
        """
        params = self.params
        horizontal_mps = np.hypot(velocity_mps[:, 0], velocity_mps[:, 1])
        too_fast = horizontal_mps > params.max_horizontal_speed_mps
        if too_fast.any():
            velocity_mps[too_fast, :2] *= (params.max_horizontal_speed_mps / horizontal_mps[too_fast])[:, None]
        lowest_mps = (
            np.where(mode == _LAND, -params.land_speed_mps, -params.max_descent_speed_mps)
            if any_landing
            else -params.max_descent_speed_mps
        )
        highest_mps = (
            np.where(mode == _TAKEOFF, params.takeoff_climb_speed_mps, params.max_climb_speed_mps)
            if any_taking_off
            else params.max_climb_speed_mps
        )
        climb_mps = velocity_mps[:, 2]
        np.minimum(np.maximum(climb_mps, lowest_mps, out=climb_mps), highest_mps, out=climb_mps)
        np.minimum(
            np.maximum(yaw_rate_rps, -params.max_yaw_rate_rps, out=yaw_rate_rps),
            params.max_yaw_rate_rps,
            out=yaw_rate_rps,
        )


def allocation_matrix(airframe: QuadrotorParams) -> np.ndarray:
    """(4, 4) map from motor thrusts (N) to [collective thrust N, roll, pitch, yaw torque N m] in body frame."""
    motors_m = airframe.motor_positions_body_m()
    return np.stack(
        (
            np.ones(4),
            motors_m[:, 1],
            -motors_m[:, 0],
            airframe.motor_reaction_signs() * airframe.yaw_torque_per_thrust_m,
        )
    )


def mix_motor_thrusts_n(
    wrench_body: np.ndarray, allocation_inverse: np.ndarray, max_thrust_n: float
) -> np.ndarray:
    """(M, 4) motor thrusts in [0, max] from (M, 4) [thrust, torques]; yaw torque is scaled down first, then thrust shifted."""
    base_n = wrench_body[:, :3] @ allocation_inverse[:, :3].T
    yaw_n = wrench_body[:, 3:4] * allocation_inverse[:, 3]
    room_n = np.where(yaw_n > 0.0, max_thrust_n - base_n, base_n)
    yaw_magnitude_n = np.abs(yaw_n)
    with np.errstate(divide="ignore", invalid="ignore"):
        yaw_scale = np.where(yaw_magnitude_n > 0.0, room_n / yaw_magnitude_n, np.inf).min(axis=1)
    thrusts_n = base_n + np.minimum(np.maximum(yaw_scale, 0.0), 1.0)[:, None] * yaw_n
    # Keep roll and pitch torque by shifting the collective thrust into the motors' range.
    excess_n = thrusts_n.max(axis=1) - max_thrust_n
    deficit_n = -thrusts_n.min(axis=1)
    thrusts_n -= np.where(excess_n > 0.0, excess_n, np.where(deficit_n > 0.0, -deficit_n, 0.0))[:, None]
    return np.minimum(np.maximum(thrusts_n, 0.0), max_thrust_n)


class QuadrotorAutopilot:
    """The cascade for M quadrotors at once, run at physics rate; arrays are indexed by quadrotor row."""

    def __init__(
        self,
        count: int,
        airframe: QuadrotorParams,
        timestep_s: float,
        gains: QuadrotorGains = QuadrotorGains(),
        guidance_params: GuidanceParams = GuidanceParams(),
        gravity_mps2: float = STANDARD_GRAVITY_MPS2,
    ) -> None:
        if not timestep_s > 0.0:
            raise ValueError(f"timestep_s must be > 0: got {timestep_s}")
        self.airframe = airframe
        self.gains = gains
        self.timestep_s = timestep_s
        self.gravity_mps2 = gravity_mps2
        self.guidance = Guidance(count, guidance_params)
        self.armed = np.zeros(count, dtype=bool)
        self.landed = np.zeros(count, dtype=bool)
        self.velocity_loop = VelocityLoop(count, gains, timestep_s)
        self.saturated = np.zeros(count, dtype=bool)  # the last thrust vector hit the tilt or thrust limit
        self.yaw_setpoint_rad = np.zeros(count)
        self.still_time_s = np.zeros(count)
        self.collective_thrust_n = np.zeros(count)
        self._allocation_inverse = np.linalg.inv(allocation_matrix(airframe))
        self._inertia_kgm2 = np.array(airframe.inertia_kgm2)
        self._attitude_p = np.array(gains.attitude_p_per_s)
        self._rate_p = np.array(gains.rate_p_per_s)
        self._max_rate = np.array(gains.max_rate_rps)
        self._weight_n = airframe.mass_kg * gravity_mps2

    # Mode changes. Positions and yaws are the vehicle's current ones, in world frame.
    def arm(self, row: int, position_m: np.ndarray, yaw_rad: float) -> None:
        """Arm; on the ground the motors stay off until a take-off, in the air the vehicle holds where it is."""
        self.armed[row] = True
        if not self.landed[row] and self.guidance.mode[row] == FlightMode.IDLE:
            self.hold(row, position_m, yaw_rad)

    def disarm(self, row: int) -> None:
        """Cut the motors (in flight too: the vehicle falls)."""
        self.armed[row] = False
        self.guidance.idle(row)

    def command_velocity(self, row: int, velocity_world_mps: np.ndarray, yaw_rate_rps: float) -> None:
        if self.armed[row]:
            self.landed[row] = False
            self.guidance.command_velocity(row, velocity_world_mps, yaw_rate_rps)

    def hold(self, row: int, position_m: np.ndarray, yaw_rad: float) -> None:
        if self.armed[row] and not self.landed[row]:
            self.guidance.hold(row, position_m, yaw_rad)
            self.yaw_setpoint_rad[row] = yaw_rad

    def takeoff(self, row: int, position_m: np.ndarray, yaw_rad: float, altitude_m: float) -> None:
        """Arm if needed and climb to `altitude_m` (world z) over the current position."""
        self.armed[row] = True
        self.landed[row] = False
        self.still_time_s[row] = 0.0
        self.guidance.takeoff(row, position_m, yaw_rad, altitude_m)
        self.yaw_setpoint_rad[row] = yaw_rad

    def land(self, row: int, position_m: np.ndarray, yaw_rad: float) -> None:
        if self.armed[row] and not self.landed[row]:
            self.still_time_s[row] = 0.0
            self.guidance.land(row, position_m, yaw_rad, -math.inf)

    def motor_thrusts_n(
        self,
        position_m: np.ndarray,
        velocity_world_mps: np.ndarray,
        rotation_world_body: np.ndarray,
        angular_velocity_body_rps: np.ndarray,
    ) -> np.ndarray:
        """(M, 4) motor thrusts (N) from the (M, 3) position, velocity, (M, 3, 3) attitude and (M, 3) body rates."""
        gains = self.gains
        dt_s = self.timestep_s
        mass_kg = self.airframe.mass_kg
        yaw_rad = yaw_from_rotation_rad(rotation_world_body)
        velocity_setpoint_mps, yaw_rate_setpoint_rps = self.guidance.setpoints(position_m, yaw_rad)
        flying = self.armed & (self.guidance.mode != _IDLE)

        # Yaw setpoint: integrate the rate, never more than max_yaw_error_rad ahead of the vehicle.
        yaw_error_rad = wrap_angle_rad(self.yaw_setpoint_rad + yaw_rate_setpoint_rps * dt_s - yaw_rad)
        self.yaw_setpoint_rad = yaw_rad + np.minimum(
            np.maximum(yaw_error_rad, -gains.max_yaw_error_rad), gains.max_yaw_error_rad
        )
        self.yaw_setpoint_rad[~flying] = yaw_rad[~flying]

        # Velocity loop (shaped setpoint, PID, acceleration fed forward) -> thrust vector, thrust- and tilt-limited.
        if not flying.all():
            self.velocity_loop.reset(~flying, velocity_world_mps)
        acceleration_mps2 = self.velocity_loop.acceleration_setpoints(velocity_setpoint_mps, velocity_world_mps,
                                                                      self.saturated)
        thrust_world_n = mass_kg * acceleration_mps2
        thrust_world_n[:, 2] += self._weight_n
        vertical_n = thrust_world_n[:, 2].copy()
        thrust_world_n[:, 2] = np.minimum(
            np.maximum(thrust_world_n[:, 2], gains.min_thrust_fraction_of_weight * self._weight_n),
            4.0 * self.airframe.max_thrust_per_motor_n,
        )
        horizontal_n = np.hypot(thrust_world_n[:, 0], thrust_world_n[:, 1])
        horizontal_limit_n = math.tan(gains.max_tilt_rad) * thrust_world_n[:, 2]
        tilted_out = horizontal_n > horizontal_limit_n
        scale = np.where(tilted_out, horizontal_limit_n / np.maximum(horizontal_n, 1e-12), 1.0)
        thrust_world_n[:, :2] *= scale[:, None]
        self.saturated = tilted_out | (vertical_n != thrust_world_n[:, 2])

        # Desired attitude: body z along the thrust vector, body x toward the yaw setpoint (Lee et al. 2010).
        rotation_desired = np.empty_like(rotation_world_body)
        z_desired = _unit_rows(thrust_world_n)
        heading = np.zeros_like(z_desired)
        heading[:, 0] = np.cos(self.yaw_setpoint_rad)
        heading[:, 1] = np.sin(self.yaw_setpoint_rad)
        y_desired = _unit_rows(_cross(z_desired, heading))
        rotation_desired[:, :, 0] = _cross(y_desired, z_desired)
        rotation_desired[:, :, 1] = y_desired
        rotation_desired[:, :, 2] = z_desired
        self.collective_thrust_n = np.maximum((thrust_world_n * rotation_world_body[:, :, 2]).sum(axis=1), 0.0)

        # Attitude on SO(3) (e_R = vee(Rd^T R - R^T Rd) / 2, Lee et al. 2010) as PX4's cascade: the angle error
        # gives a body-rate setpoint (MC_ROLL_P...), rate-limited, the yaw rate fed forward; the rate error gives
        # an angular acceleration (MC_ROLLRATE_P...), torque = J alpha + w x J w.
        error_matrix = np.swapaxes(rotation_desired, 1, 2) @ rotation_world_body
        error_matrix = error_matrix - np.swapaxes(error_matrix, 1, 2)
        attitude_error = 0.5 * error_matrix[:, (2, 0, 1), (1, 2, 0)]
        rate_setpoint_rps = np.minimum(np.maximum(-self._attitude_p * attitude_error, -self._max_rate), self._max_rate)
        rate_setpoint_rps += yaw_rate_setpoint_rps[:, None] * rotation_world_body[:, 2, :]
        inertia = self._inertia_kgm2
        torque_body_nm = inertia * (self._rate_p * (rate_setpoint_rps - angular_velocity_body_rps)) + _cross(
            angular_velocity_body_rps, inertia * angular_velocity_body_rps)

        wrench_body = np.concatenate((self.collective_thrust_n[:, None], torque_body_nm), axis=1)
        thrusts_n = mix_motor_thrusts_n(
            wrench_body, self._allocation_inverse, self.airframe.max_thrust_per_motor_n
        )
        thrusts_n[~flying] = 0.0
        self.collective_thrust_n[~flying] = 0.0
        self._detect_landing(velocity_world_mps)
        return thrusts_n

    def _detect_landing(self, velocity_world_mps: np.ndarray) -> None:
        """Landed once still with low thrust (while landing) or still and disarmed, for land_detect_time_s."""
        gains = self.gains
        still = (velocity_world_mps * velocity_world_mps).sum(axis=1) < gains.land_speed_threshold_mps**2
        landing = self.armed & (self.guidance.mode == _LAND)
        pressing_down = self.collective_thrust_n < gains.land_thrust_fraction_of_weight * self._weight_n
        candidate = still & ((landing & pressing_down) | ~self.armed)
        self.still_time_s = np.where(candidate, self.still_time_s + self.timestep_s, 0.0)
        touched_down = candidate & (self.still_time_s >= gains.land_detect_time_s) & ~self.landed
        if touched_down.any():
            self.landed[touched_down] = True
            self.armed[touched_down] = False
            self.guidance.mode[touched_down] = _IDLE
