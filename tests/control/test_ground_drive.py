"""Ground bases' drive maths: the unicycle's look-ahead rule moves the look-ahead point at the law's velocity, the
omni base's body-frame velocity, and the twist limits."""

import math

import numpy as np
import pytest

from control.ground_drive import GroundLimits, body_from_world_xy, limit_twist, unicycle_twist, unicycle_twists


def _lookahead_velocity(v, omega, yaw, lookahead_m, dt=1e-6):
    """The look-ahead point's velocity under (v, omega), by a finite difference of p' = p + l h(theta)."""
    h0 = np.array([math.cos(yaw), math.sin(yaw)])
    p1 = v * dt * h0
    yaw1 = yaw + omega * dt
    h1 = np.array([math.cos(yaw1), math.sin(yaw1)])
    return ((p1 + lookahead_m * h1) - lookahead_m * h0) / dt


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5, math.pi])
def test_unicycle_twist_moves_the_lookahead_point_at_the_laws_velocity(yaw):
    u = np.array([0.3, -0.4])
    v, omega = unicycle_twist(u, yaw, 0.2)
    np.testing.assert_allclose(_lookahead_velocity(v, omega, yaw, 0.2), u, atol=1e-5)
    # the control experiment: the turn rate without the 1/l of the rule misses u
    assert np.linalg.norm(_lookahead_velocity(v, omega * 0.2, yaw, 0.2) - u) > 0.1
    # and the robot's own position moves at u projected on its heading
    h = np.array([math.cos(yaw), math.sin(yaw)])
    np.testing.assert_allclose(v * h, np.outer(h, h) @ u, atol=1e-12)


def test_vectorised_twists_equal_the_one_robot_rule():
    rng = np.random.default_rng(0)
    u, yaws = rng.normal(size=(6, 2)), rng.uniform(-3, 3, 6)
    rows = unicycle_twists(u, yaws, 0.15)
    for k in range(6):
        np.testing.assert_allclose(rows[k], unicycle_twist(u[k], yaws[k], 0.15), atol=1e-12)


def test_omni_body_velocity_is_the_world_velocity_in_the_body_frame():
    forward, lateral = body_from_world_xy((1.0, 0.0), math.pi / 2)  # facing +y: world +x is to the right
    assert forward == pytest.approx(0.0, abs=1e-12) and lateral == pytest.approx(-1.0)


def test_limits_keep_the_direction_clip_the_rate_and_zero_non_finite():
    limits = GroundLimits(max_speed_mps=0.5, max_yaw_rate_rps=1.0, lookahead_m=0.2)
    f, l, w = limit_twist(3.0, 4.0, -5.0, limits)
    assert (f, l, w) == pytest.approx((0.3, 0.4, -1.0))
    assert limit_twist(math.nan, 0.0, 0.1, limits) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="lookahead_m must be > 0"):
        GroundLimits(lookahead_m=0.0)
    with pytest.raises(ValueError, match="lookahead_m must be > 0"):
        unicycle_twist((1.0, 0.0), 0.0, -1.0)
