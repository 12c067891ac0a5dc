"""The quadrotor's velocity loop as PX4 / ArduPilot fly it: a jerk- and acceleration-limited setpoint shaper with its
acceleration fed forward, then a PID on velocity; and the gains of the whole cascade beside their parameter names.

Structure: ArduPilot AC_PosControl::input_vel_accel_xy / shape_vel_accel (the setpoint shaped with the square-root
controller, accel_max and jerk_max, KPv = jerk_max / accel_max), then AC_PosControl::update_xy_controller's velocity
PID (PSC_VELXY_P/I/D) on the shaped velocity, its acceleration fed forward; PX4 PositionControl::_velocityControl
is the same PID (MPC_XY_VEL_P/I/D_ACC, MPC_Z_VEL_P/I/D_ACC) with the same anti-windup idea (no integration while the
output saturates). Values are tuned for this simulated 1.3 kg airframe (sim/vehicles.py QuadrotorParams) with
`zenflock bench vehicle`; PX4's and ArduPilot's defaults, for a heavier airframe, are in the comments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class QuadrotorGains:
    """The quadrotor cascade's gains and limits, velocity -> acceleration -> thrust vector -> attitude -> body rates.

    Each field names the PX4 / ArduPilot parameter it plays (their default in brackets; units converted to SI).
    """

    # -- velocity setpoint shaping (ArduPilot shape_vel_accel; PX4's trajectory generator in auto modes)
    max_horizontal_acceleration_mps2: float = 5.0    # PX4 MPC_ACC_HOR [3], ArduPilot PSC_ACC_XY / WPNAV_ACCEL
    max_up_acceleration_mps2: float = 4.0            # PX4 MPC_ACC_UP_MAX [4], ArduPilot PILOT_ACCEL_Z
    max_down_acceleration_mps2: float = 3.0          # PX4 MPC_ACC_DOWN_MAX [3]
    horizontal_jerk_mps3: float = 60.0               # PX4 MPC_JERK_AUTO [4] / MPC_JERK_MAX [8], ArduPilot PSC_JERK_XY [5]
    vertical_jerk_mps3: float = 60.0                 # ArduPilot PSC_JERK_Z [5]
    # -- velocity PID on the shaped setpoint, acceleration out (1/s, 1/s^2, dimensionless)
    horizontal_velocity_p_per_s: float = 5.0         # PX4 MPC_XY_VEL_P_ACC [1.8], ArduPilot PSC_VELXY_P [2]
    horizontal_velocity_i_per_s2: float = 0.5        # PX4 MPC_XY_VEL_I_ACC [0.4], ArduPilot PSC_VELXY_I [1]
    horizontal_velocity_d: float = 0.0               # PX4 MPC_XY_VEL_D_ACC [0.2], ArduPilot PSC_VELXY_D [0.5]: on the error
    vertical_velocity_p_per_s: float = 6.0           # PX4 MPC_Z_VEL_P_ACC [4], ArduPilot PSC_VELZ_P [5]
    vertical_velocity_i_per_s2: float = 2.0          # PX4 MPC_Z_VEL_I_ACC [2]
    vertical_velocity_d: float = 0.0                 # PX4 MPC_Z_VEL_D_ACC [0]
    integral_limit_mps2: float = 3.0                 # ArduPilot PSC_VELXY_IMAX [1000 cm/s^2 = 10]
    velocity_derivative_cutoff_hz: float = 20.0      # PX4 MPC_VELD_LP [5]: low-pass of the D term's acceleration
    # -- thrust vector
    max_tilt_rad: float = math.radians(30.0)          # PX4 MPC_TILTMAX_AIR [45 deg], ArduPilot ANGLE_MAX [30 deg]
    min_thrust_fraction_of_weight: float = 0.1       # PX4 MPC_THR_MIN [0.12 of full thrust]
    # -- attitude (angle error -> body rate) and rate (rate error -> angular acceleration) loops, roll, pitch, yaw
    attitude_p_per_s: tuple[float, float, float] = (30.0, 30.0, 5.0)  # PX4 MC_ROLL_P / MC_PITCH_P [6.5], MC_YAW_P [2.8]
    rate_p_per_s: tuple[float, float, float] = (150.0, 150.0, 12.0)   # PX4 MC_ROLLRATE_P / MC_PITCHRATE_P, MC_YAWRATE_P
    max_rate_rps: tuple[float, float, float] = (10.0, 10.0, 3.5)      # PX4 MC_ROLLRATE_MAX [220 deg/s], MC_YAWRATE_MAX
    max_yaw_error_rad: float = 0.5                   # how far the integrated yaw setpoint may run ahead of the vehicle
    # -- land detector (PX4 LNDMC_*)
    land_speed_threshold_mps: float = 0.1            # PX4 LNDMC_Z_VEL_MAX [0.25 m/s]
    land_thrust_fraction_of_weight: float = 0.9
    land_detect_time_s: float = 0.5                  # PX4 LNDMC_TRIG_TIME [1 s]

    def __post_init__(self) -> None:
        if not 0.0 < self.max_tilt_rad < math.pi / 2.0:
            raise ValueError(f"max_tilt_rad must be in (0, pi/2): got {self.max_tilt_rad}")
        for f in fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            allowed_zero = f.name.endswith(("_d", "_i_per_s2"))
            if any(not (v >= 0.0 if allowed_zero else v > 0.0) for v in values):
                raise ValueError(f"{f.name} must be {'>=' if allowed_zero else '>'} 0: got {value}")


def sqrt_controller(error: np.ndarray, p: float, second_order_limit: float, dt_s: float) -> np.ndarray:
    """ArduPilot's sqrt_controller (AP_Math/control.cpp), element-wise: p * error near zero, beyond the linear
    distance limit / p^2 the rate sqrt(2 limit (|e| - d / 2)) that a limited second derivative can stop from, and
    never more than closes the error in one step."""
    magnitude = np.abs(error)
    return np.copysign(_sqrt_controller_magnitude(magnitude, p, second_order_limit, dt_s), error)


def _sqrt_controller_magnitude(magnitude: np.ndarray, p: float, second_order_limit: float, dt_s: float) -> np.ndarray:
    """sqrt_controller of errors >= 0 (the norm of a horizontal error)."""
    linear_m = second_order_limit / (p * p)
    root = np.sqrt(np.maximum(2.0 * second_order_limit * (magnitude - 0.5 * linear_m), 0.0))
    rate = np.where(magnitude > linear_m, root, p * magnitude)
    return np.minimum(rate, magnitude * (1.0 / dt_s))


_XYZ_FROM_COLUMNS = np.array([0, 0, 1])  # (M, 2) [horizontal, vertical] -> (M, 3) x, y, z


class VelocityLoop:
    """For M quadrotors: world velocity setpoints -> world acceleration setpoints (m/s^2), run at physics rate."""

    def __init__(self, count: int, gains: QuadrotorGains, timestep_s: float) -> None:
        self.gains = gains
        self.timestep_s = timestep_s
        self.shaped_velocity_mps = np.zeros((count, 3))       # ArduPilot _vel_desired
        self.shaped_acceleration_mps2 = np.zeros((count, 3))  # ArduPilot _accel_desired: fed forward
        self.integral_mps2 = np.zeros((count, 3))
        self.filtered_acceleration_mps2 = np.zeros((count, 3))  # the D term's measured acceleration, low-passed
        self._last_velocity_mps = np.zeros((count, 3))
        self._p = np.array([gains.horizontal_velocity_p_per_s] * 2 + [gains.vertical_velocity_p_per_s])
        self._i = np.array([gains.horizontal_velocity_i_per_s2] * 2 + [gains.vertical_velocity_i_per_s2])
        self._d = np.array([gains.horizontal_velocity_d] * 2 + [gains.vertical_velocity_d])
        self._any_d = bool(self._d.any())
        self._i_dt = self._i * timestep_s
        self._jerk = np.array([gains.horizontal_jerk_mps3, gains.vertical_jerk_mps3])
        # ArduPilot's KPv = jerk_max / accel_max, horizontal and vertical (up)
        self._shaping_p = self._jerk / np.array([gains.max_horizontal_acceleration_mps2,
                                                 gains.max_up_acceleration_mps2])
        self._jerk_step = self._jerk * timestep_s
        cutoff_rps = 2.0 * math.pi * gains.velocity_derivative_cutoff_hz
        self._derivative_blend = timestep_s * cutoff_rps / (1.0 + timestep_s * cutoff_rps)

    def reset(self, rows: np.ndarray, velocity_world_mps: np.ndarray) -> None:
        """Rows (a mask or indices) not flying: the shaper starts from their velocity, the integral from zero."""
        self.shaped_velocity_mps[rows] = velocity_world_mps[rows]
        self.shaped_acceleration_mps2[rows] = 0.0
        self.integral_mps2[rows] = 0.0
        self.filtered_acceleration_mps2[rows] = 0.0
        self._last_velocity_mps[rows] = velocity_world_mps[rows]

    def _shape(self, setpoint_mps: np.ndarray) -> None:
        """One step of shape_vel_accel: acceleration toward the setpoint from the sqrt controller, jerk-limited.

        Performance optimization: the horizontal error's norm and the vertical error's magnitude go through the
        sqrt controller and the jerk limit together, as the two columns of an (M, 2) array.
        """
        g, dt_s = self.gains, self.timestep_s
        error = setpoint_mps - self.shaped_velocity_mps
        magnitude = np.empty((len(error), 2))
        np.hypot(error[:, 0], error[:, 1], out=magnitude[:, 0])
        np.abs(error[:, 2], out=magnitude[:, 1])
        rate = _sqrt_controller_magnitude(magnitude, self._shaping_p, self._jerk, dt_s)
        limit = np.empty_like(magnitude)
        limit[:, 0] = g.max_horizontal_acceleration_mps2
        limit[:, 1] = np.where(error[:, 2] > 0.0, g.max_up_acceleration_mps2, g.max_down_acceleration_mps2)
        scale = np.minimum(rate, limit) / np.maximum(magnitude, 1e-12)
        change = error * scale[:, _XYZ_FROM_COLUMNS]  # the target acceleration ...
        change -= self.shaped_acceleration_mps2       # ... less the current one, jerk-limited
        np.hypot(change[:, 0], change[:, 1], out=magnitude[:, 0])
        np.abs(change[:, 2], out=magnitude[:, 1])
        change *= np.minimum(1.0, self._jerk_step / np.maximum(magnitude, 1e-12))[:, _XYZ_FROM_COLUMNS]
        self.shaped_acceleration_mps2 += change
        self.shaped_velocity_mps += self.shaped_acceleration_mps2 * dt_s

    def acceleration_setpoints(self, setpoint_mps: np.ndarray, velocity_world_mps: np.ndarray,
                               saturated: np.ndarray) -> np.ndarray:
        """(M, 3) acceleration setpoints from (M, 3) velocity setpoints and velocities; `saturated` (M,) rows whose
        last output hit the tilt or thrust limit integrate nothing this step (PX4's anti-reset-windup)."""
        dt_s = self.timestep_s
        self._shape(setpoint_mps)
        if self._any_d:
            measured_acceleration = (velocity_world_mps - self._last_velocity_mps) / dt_s
            self._last_velocity_mps = velocity_world_mps.copy()
            self.filtered_acceleration_mps2 += self._derivative_blend * (measured_acceleration
                                                                         - self.filtered_acceleration_mps2)
        error = self.shaped_velocity_mps - velocity_world_mps
        limit = self.gains.integral_limit_mps2
        if saturated.any():
            error[saturated] = 0.0  # no integration while saturated; error is used for the integral only from here
            proportional = self._p * (self.shaped_velocity_mps - velocity_world_mps)
        else:
            proportional = self._p * error
        self.integral_mps2 = np.minimum(np.maximum(self.integral_mps2 + self._i_dt * error, -limit), limit)
        # D on the error's derivative (ArduPilot's PID): the shaped acceleration less the measured one
        output = self.shaped_acceleration_mps2 + proportional + self.integral_mps2
        if self._any_d:
            output += self._d * (self.shaped_acceleration_mps2 - self.filtered_acceleration_mps2)
        return output
