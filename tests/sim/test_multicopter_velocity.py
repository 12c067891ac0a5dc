"""sim/multicopter_velocity.py: the sqrt controller against ArduPilot's scalar code, the shaper's limits, the gains' checks."""

import math

import numpy as np
import pytest

from sim.multicopter_velocity import QuadrotorGains, VelocityLoop, sqrt_controller


def ardupilot_sqrt_controller(error: float, p: float, second_order_limit: float, dt: float) -> float:
    """AP_Math/control.cpp sqrt_controller, transcribed as plain scalar code (the reference)."""
    linear_dist = second_order_limit / (p * p)
    if error > linear_dist:
        correction_rate = math.sqrt(2.0 * second_order_limit * (error - linear_dist / 2.0))
    elif error < -linear_dist:
        correction_rate = -math.sqrt(2.0 * second_order_limit * (-error - linear_dist / 2.0))
    else:
        correction_rate = error * p
    return max(-abs(error) / dt, min(abs(error) / dt, correction_rate))


def test_sqrt_controller_matches_ardupilots_scalar_code():
    errors = np.linspace(-3.0, 3.0, 601)
    for p, limit, dt in ((12.0, 60.0, 0.002), (2.0, 5.0, 0.05), (15.0, 60.0, 0.1)):
        expected = [ardupilot_sqrt_controller(float(e), p, limit, dt) for e in errors]
        np.testing.assert_allclose(sqrt_controller(errors, p, limit, dt), expected, rtol=1e-12, atol=1e-12)


def test_a_large_step_is_shaped_within_the_acceleration_and_jerk_limits_without_overshoot():
    gains, dt_s = QuadrotorGains(), 0.002
    loop = VelocityLoop(1, gains, dt_s)
    setpoint = np.array([[3.0, 0.0, 2.0]])
    velocities, accelerations = [], []
    for _ in range(2000):  # 4 s, the vehicle tracking the shaped setpoint exactly
        loop.acceleration_setpoints(setpoint, loop.shaped_velocity_mps.copy(), np.zeros(1, dtype=bool))
        velocities.append(loop.shaped_velocity_mps[0].copy())
        accelerations.append(loop.shaped_acceleration_mps2[0].copy())
    velocities, accelerations = np.array(velocities), np.array(accelerations)
    assert np.hypot(accelerations[:, 0], accelerations[:, 1]).max() <= gains.max_horizontal_acceleration_mps2 + 1e-9
    assert accelerations[:, 2].max() <= gains.max_up_acceleration_mps2 + 1e-9
    jerk = np.diff(accelerations, axis=0) / dt_s
    assert np.abs(jerk[:, 0]).max() <= gains.horizontal_jerk_mps3 * (1 + 1e-9)
    assert np.abs(jerk[:, 2]).max() <= gains.vertical_jerk_mps3 * (1 + 1e-9)
    assert velocities[:, 0].max() <= 3.0 + 1e-9 and velocities[:, 2].max() <= 2.0 + 1e-9
    np.testing.assert_allclose(velocities[-1], [3.0, 0.0, 2.0], atol=1e-6)


def test_gains_are_checked():
    with pytest.raises(ValueError, match="max_tilt_rad"):
        QuadrotorGains(max_tilt_rad=2.0)
    with pytest.raises(ValueError, match="horizontal_velocity_p_per_s"):
        QuadrotorGains(horizontal_velocity_p_per_s=0.0)
    with pytest.raises(ValueError, match="rate_p_per_s"):
        QuadrotorGains(rate_p_per_s=(1.0, -1.0, 1.0))
    QuadrotorGains(horizontal_velocity_d=0.0, vertical_velocity_i_per_s2=0.0)  # D and I may be off
