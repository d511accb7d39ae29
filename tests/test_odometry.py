"""Wheel odometry: exact integration with noise off, seeded reproducible drift with noise on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lt_env.config import OdometryConfig, RobotConfig
from lt_env.robot.kinematics import integrate_se2, relative_pose2d, twist_to_wheel_speeds
from lt_env.robot.odometry import WheelOdometry

ROBOT = RobotConfig()
GEOM = (ROBOT.wheel_angles, ROBOT.wheel_base_radius, ROBOT.wheel_radius)
DT = 1.0 / 30.0


def _trajectory(seed: int = 0, steps: int = 300) -> np.ndarray:
    """Piecewise-constant random body twists, one per control step."""
    rng = np.random.default_rng(seed)
    seg = rng.uniform(-1, 1, size=(steps // 30 + 1, 3)) * [1.0, 1.0, 1.5]
    return np.repeat(seg, 30, axis=0)[:steps]


def _drive(odom: WheelOdometry, twists: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    truth = np.zeros(3)
    for t in twists:
        truth = integrate_se2(truth, t, DT)
        state = odom.update(twist_to_wheel_speeds(t, *GEOM), DT)
    return state, truth


def test_without_noise_odometry_is_exact():
    odom = WheelOdometry(OdometryConfig(enabled_noise=False), ROBOT)
    odom.reset(np.random.default_rng(0))
    twists = _trajectory()
    state, truth = _drive(odom, twists)
    np.testing.assert_allclose(state[:2], truth[:2], atol=1e-9)
    assert relative_pose2d(state[:3], truth)[2] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(state[3:], twists[-1], atol=1e-12)  # body-frame velocities
    assert state.dtype == np.float64 and state.shape == (6,)


def test_noise_drifts_reproducibly():
    cfg = OdometryConfig(enabled_noise=True, slip_std=0.02, bias_std=0.01)
    twists = _trajectory(1)
    runs = []
    for seed in (7, 7, 8):
        odom = WheelOdometry(cfg, ROBOT)
        odom.reset(np.random.default_rng(seed))
        runs.append(_drive(odom, twists))
    (a, truth), (b, _), (other, _) = runs
    np.testing.assert_array_equal(a, b)  # same seed -> identical odometry
    assert not np.allclose(a, other)
    err = np.hypot(*(a[:2] - truth[:2]))
    path = np.sum(np.hypot(twists[:, 0], twists[:, 1])) * DT
    assert 1e-3 * path < err < 0.2 * path, (err, path)


def test_drift_grows_with_noise_level_and_only_while_moving():
    twists = _trajectory(2)
    errs = []
    for slip, bias in ((0.005, 0.002), (0.05, 0.02)):
        e = []
        for seed in range(20):
            odom = WheelOdometry(OdometryConfig(slip_std=slip, bias_std=bias), ROBOT)
            odom.reset(np.random.default_rng(seed))
            state, truth = _drive(odom, twists)
            e.append(np.hypot(*(state[:2] - truth[:2])))
        errs.append(np.median(e))
    assert errs[1] > 3 * errs[0]
    odom = WheelOdometry(OdometryConfig(slip_std=0.05, bias_std=0.05), ROBOT)
    odom.reset(np.random.default_rng(0))
    for _ in range(100):
        state = odom.update(np.zeros(3), DT)
    np.testing.assert_array_equal(state, np.zeros(6))


def test_bias_is_drawn_per_episode():
    odom = WheelOdometry(OdometryConfig(slip_std=0.0, bias_std=0.01), ROBOT)
    rng = np.random.default_rng(3)
    odom.reset(rng)
    first = odom.wheel_scale
    odom.reset(rng)
    assert not np.allclose(first, odom.wheel_scale)
    assert np.all(np.abs(first - 1.0) < 0.06)
    # A pure bias (no slip) is a constant error: straight driving bends into a steady arc.
    state = None
    for _ in range(300):
        state = odom.update(twist_to_wheel_speeds([1.0, 0.0, 0.0], *GEOM), DT)
    assert abs(state[5]) > 0 and state[0] == pytest.approx(10.0, rel=0.05)


def test_reset_zeroes_state_and_bad_inputs_raise():
    odom = WheelOdometry(OdometryConfig(), ROBOT)
    with pytest.raises(ValueError, match="rng"):
        odom.update(np.ones(3), DT)
    odom.reset(np.random.default_rng(0))
    odom.update(np.ones(3), DT)
    odom.reset(np.random.default_rng(0))
    np.testing.assert_array_equal(odom.state, np.zeros(6))
    with pytest.raises(ValueError, match="wheel_speeds"):
        odom.update(np.ones(2), DT)
    with pytest.raises(ValueError, match="dt"):
        odom.update(np.ones(3), 0.0)
    with pytest.raises(ValueError, match="rng"):
        WheelOdometry(OdometryConfig(), ROBOT).reset(None)
    with pytest.raises(ValueError, match="slip_std"):
        WheelOdometry(OdometryConfig(slip_std=-1.0), ROBOT)
    assert math.isclose(WheelOdometry(OdometryConfig(enabled_noise=False)).update(np.zeros(3), DT)[2], 0.0)
