"""Pure kinematics of the omni base: IK/FK, acceleration limiting, exact SE(2) integration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lt_env.config import RobotConfig
from lt_env.robot.kinematics import (
    integrate_se2,
    limit_twist,
    limit_twist_scalar,
    relative_pose2d,
    se2_exp_displacement,
    se2_log_twist,
    twist_to_wheel_speeds,
    wheel_jacobian,
    wheel_speeds_to_twist,
    wrap_angle,
)

CFG = RobotConfig()
GEOM = (CFG.wheel_angles, CFG.wheel_base_radius, CFG.wheel_radius)


def test_pure_rotation_gives_equal_wheel_speeds():
    w = twist_to_wheel_speeds([0.0, 0.0, 1.2], *GEOM)
    np.testing.assert_allclose(w, np.full(3, 1.2 * CFG.wheel_base_radius / CFG.wheel_radius), atol=1e-12)


def test_pure_x_translation_pattern():
    # Wheel 0 (front, at 0 deg) rolls sideways to x: it stands still; the rear wheels turn opposite.
    w = twist_to_wheel_speeds([0.5, 0.0, 0.0], *GEOM)
    s = math.sin(math.radians(120.0)) * 0.5 / CFG.wheel_radius
    np.testing.assert_allclose(w, [0.0, -s, s], atol=1e-12)


def test_pure_y_translation_pattern():
    w = twist_to_wheel_speeds([0.0, 0.3, 0.0], *GEOM)
    np.testing.assert_allclose(w, np.array([1.0, -0.5, -0.5]) * 0.3 / CFG.wheel_radius, atol=1e-12)


def test_ik_fk_round_trip_and_batches():
    rng = np.random.default_rng(1)
    twists = rng.uniform(-2, 2, size=(200, 3))
    speeds = twist_to_wheel_speeds(twists, *GEOM)
    assert speeds.shape == (200, 3)
    np.testing.assert_allclose(wheel_speeds_to_twist(speeds, *GEOM), twists, atol=1e-12)
    for t, s in zip(twists[:5], speeds[:5], strict=True):
        np.testing.assert_allclose(twist_to_wheel_speeds(t, *GEOM), s, atol=1e-15)


def test_ik_matches_wheel_contact_velocity():
    # Each wheel's speed * radius equals the base velocity at the wheel, projected on its rolling direction.
    rng = np.random.default_rng(2)
    for vx, vy, wz in rng.uniform(-1, 1, size=(20, 3)):
        w = twist_to_wheel_speeds([vx, vy, wz], *GEOM)
        for i, th in enumerate(CFG.wheel_angles):
            px, py = CFG.wheel_base_radius * math.cos(th), CFG.wheel_base_radius * math.sin(th)
            v_point = (vx - wz * py, vy + wz * px)
            roll = (-math.sin(th), math.cos(th))
            along = v_point[0] * roll[0] + v_point[1] * roll[1]
            assert w[i] * CFG.wheel_radius == pytest.approx(along, abs=1e-12)


def test_bad_geometry_and_inputs_raise():
    with pytest.raises(ValueError, match="wheel_angles"):
        wheel_jacobian((0.0, 0.0, 0.0), 0.2, 0.05)
    with pytest.raises(ValueError, match="wheel_radius"):
        wheel_jacobian(CFG.wheel_angles, 0.2, 0.0)
    with pytest.raises(ValueError, match="twist"):
        twist_to_wheel_speeds([1.0, 2.0], *GEOM)
    with pytest.raises(ValueError, match="speeds"):
        wheel_speeds_to_twist([1.0, float("nan"), 0.0], *GEOM)


def test_limit_twist_bounds_each_step_and_keeps_direction():
    dt, a_lin, a_ang = 1 / 240, 1.5, 3.0
    cur = np.zeros(3)
    target = np.array([1.0, 1.0, -1.5])
    steps = 0
    while not np.allclose(cur, target):
        nxt = limit_twist(cur, target, a_lin, a_ang, dt)
        d = nxt - cur
        assert math.hypot(d[0], d[1]) <= a_lin * dt + 1e-12
        assert abs(d[2]) <= a_ang * dt + 1e-12
        if not np.allclose(nxt[:2], target[:2]):
            assert d[0] == pytest.approx(d[1])  # change points at the target
        cur = nxt
        steps += 1
    # |(1, 1)| = 1.414 m/s at 1.5 m/s^2 -> 0.943 s; wz 1.5 rad/s at 3 rad/s^2 -> 0.5 s.
    assert steps == math.ceil(math.sqrt(2.0) / (a_lin * dt) - 1e-9)
    np.testing.assert_array_equal(limit_twist(target, target, a_lin, a_ang, dt), target)
    assert limit_twist_scalar(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.1, 0.1) == pytest.approx((0.1, 0.0, 0.0))
    with pytest.raises(ValueError, match="dt"):
        limit_twist(cur, target, a_lin, a_ang, -1.0)


def test_integrate_se2_constant_twist_arc():
    v, w = 0.8, 0.5
    r = v / w
    quarter = integrate_se2([0.0, 0.0, 0.0], [v, 0.0, w], (math.pi / 2) / w)
    np.testing.assert_allclose(quarter, [r, r, math.pi / 2], atol=1e-12)
    full = integrate_se2([1.0, -2.0, 0.3], [v, 0.2, w], 2 * math.pi / w)
    np.testing.assert_allclose(full[:2], [1.0, -2.0], atol=1e-12)
    assert wrap_angle(full[2] - 0.3) == pytest.approx(0.0, abs=1e-12)


def test_integrate_se2_matches_fine_quadrature_and_composes():
    pose0 = np.array([0.5, 1.0, 2.5])
    twist = np.array([0.7, -0.3, 1.1])
    T = 1.7
    n = 200_000
    x, y, th = pose0
    h = T / n  # vectorised midpoint-rule integration of the same motion
    ths = th + twist[2] * h * (np.arange(n) + 0.5)
    x += np.sum((np.cos(ths) * twist[0] - np.sin(ths) * twist[1]) * h)
    y += np.sum((np.sin(ths) * twist[0] + np.cos(ths) * twist[1]) * h)
    exact = integrate_se2(pose0, twist, T)
    np.testing.assert_allclose(exact[:2], [x, y], atol=1e-9)
    two = integrate_se2(integrate_se2(pose0, twist, 0.6), twist, T - 0.6)
    np.testing.assert_allclose(two, exact, atol=1e-12)
    # Pure rotation stays in place; wz = 0 is a straight line.
    np.testing.assert_allclose(integrate_se2([1, 2, 0], [0, 0, 1], 1.0)[:2], [1, 2], atol=1e-15)
    straight = integrate_se2([0, 0, math.pi / 2], [1, 0, 0], 2.0)
    np.testing.assert_allclose(straight, [0, 2, math.pi / 2], atol=1e-12)


def test_se2_log_inverts_exp_and_relative_pose():
    rng = np.random.default_rng(3)
    for vx, vy, wz in rng.uniform(-2, 2, size=(50, 3)):
        d = se2_exp_displacement(vx, vy, wz, 0.3)
        np.testing.assert_allclose(se2_log_twist(*d, 0.3), [vx, vy, wz], atol=1e-12)
        p0 = rng.uniform(-3, 3, 3)
        p1 = integrate_se2(p0, [vx, vy, wz], 0.3)
        np.testing.assert_allclose(relative_pose2d(p0, p1), d, atol=1e-12)
    with pytest.raises(ValueError, match="dt"):
        se2_log_twist(0.0, 0.0, 0.0, 0.0)


def test_wrap_angle():
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    np.testing.assert_allclose(wrap_angle(np.array([0.0, 2 * math.pi, -7.0])), [0.0, 0.0, -7.0 + 2 * math.pi])
