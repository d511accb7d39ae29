"""Observation profiles: their spaces, the scan against a brute-force projection, the sensor defaults."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from lt_env import ConfigError
from lt_env.observations import SENSOR_DEFAULTS, odometry_features, sensor_defaults
from lt_env.sensors.range_scan import RangeScanner
from lt_env.tasks.pointnav import goal_features


@pytest.fixture(scope="module")
def scan_env():
    env = gym.make("LTWarehouse-PointNav-v0", obs="scan")
    yield env
    env.close()


def test_profiles_bring_their_sensors_and_given_kwargs_win():
    assert sensor_defaults({"obs": "state"})["cameras"] == []
    assert sensor_defaults({"obs": "state", "task": "changefind"})["cameras"] == ["top", "bottom"]
    assert sensor_defaults({"obs": "scan", "task": "changefind"})["cameras"] == ["top", "bottom"]
    assert sensor_defaults({"obs": "scan", "task": "pointnav"})["cameras"] == ["top"]
    assert sensor_defaults({"obs": "scan", "width": 128})["width"] == 128
    assert "width" not in sensor_defaults({"obs": "scan", "camera": {"width": 96}})
    assert sensor_defaults({}) == {} and SENSOR_DEFAULTS["rgbd"] == {}


def test_spaces_of_each_profile():
    for obs, check in (
        ("state", lambda s: s.shape == (10,) and s.dtype == np.float32),
        ("scan", lambda s: s.shape == (42,) and s.dtype == np.float32 and s.low[:32].min() == 0),
        ("depth", lambda s: s["depth_top"].shape == (48, 64, 1) and s["depth_top"].dtype == np.uint8
         and s["state"].shape == (10,)),
    ):
        env = gym.make("LTWarehouse-PointNav-v0", obs=obs)
        try:
            assert check(env.observation_space), obs
            o, _ = env.reset(seed=0)
            assert env.observation_space.contains(o)
        finally:
            env.close()


def test_scan_is_the_nearest_obstacle_point_per_beam(scan_env):
    u = scan_env.unwrapped
    obs, _ = scan_env.reset(seed=0, options={"robot_pose": (-10.0, -2.0, math.pi / 2)})  # facing rack D
    depth = u.chains["top"].last.depth
    info = u.camera_info("top")
    K, T = np.asarray(info["K"]), np.asarray(info["T_base_optical"])
    sc = u._observation.scanner
    expected = []
    for b in range(sc.beams):
        lo = (b * 64) // sc.beams
        hi = ((b + 1) * 64) // sc.beams
        best = sc.max_range
        for v in sc.rows:
            for col in range(lo, hi):
                z = float(depth[v, col])
                if z <= 0:
                    continue
                p = T[:3, :3] @ (z * np.array([(col + 0.5 - K[0, 2]) / K[0, 0], (v + 0.5 - K[1, 2]) / K[1, 1], 1]))
                p = p + T[:3, 3]
                if 0.05 <= p[2] <= 2.0:
                    best = min(best, math.hypot(p[0], p[1]))
        expected.append(best / sc.max_range)
    np.testing.assert_allclose(obs[:32], expected, rtol=1e-5)
    assert 1.2 < obs[:32].min() * 5.0 < 1.8, "rack D's face is 1.5 m from the aisle's centre"


def test_state_features():
    f = goal_features(np.array([3.0, 4.0]), np.array([0.0, 0.0, math.pi / 2, 0, 0, 0]))
    # the goal 5 m away, seen from a robot facing +y: bearing atan2(-3, 4)
    assert f[0] == pytest.approx(0.8) and f[1] == pytest.approx(-0.6) and f[2] == pytest.approx(math.tanh(5 / 4))
    o = odometry_features(np.array([60.0, -3.0, 0.0, 2.0, 0.5, -1.5]), 1.0, 1.5)
    assert o.tolist() == pytest.approx([1.0, -0.1, 1.0, 0.0, 1.0, 0.5, -1.0])


def test_bad_profiles_and_scanner_arguments():
    with pytest.raises(ConfigError, match="observation.profile"):
        gym.make("LTWarehouse-PointNav-v0", obs="lidar")
    with pytest.raises(ConfigError, match="needs an enabled camera"):
        gym.make("LTWarehouse-PointNav-v0", obs="scan", cameras=[])
    with pytest.raises(ConfigError, match="scan_beams"):
        gym.make("LTWarehouse-PointNav-v0", obs="scan", observation={"scan_beams": 100})
    with pytest.raises(ValueError, match="beams"):
        RangeScanner(np.eye(3), np.eye(4), (8, 6), beams=9, rows=2)
    sc = RangeScanner(np.eye(3), np.eye(4), (8, 6), beams=4, rows=2)
    with pytest.raises(ValueError, match="shape"):
        sc.scan(np.zeros((5, 8)))


def test_map_pose_is_the_start_pose_composed_with_odometry():
    env = gym.make("LTWarehouse-PointNav-v0", obs="state", odometry_noise=False, observation={"map_pose": True})
    patrol = gym.make("LTWarehouse-Patrol-v0", obs="scan", observation={"map_pose": True})
    try:
        assert env.observation_space.shape == (10 + 6,) and patrol.observation_space.shape == (39 + 4,)
        u = env.unwrapped
        o, _ = env.reset(seed=5)
        for _ in range(15):
            o, *_ = env.step(np.array([0.6, 0.2, 0.4], np.float32))
        assert env.observation_space.contains(o)
        x, y, yaw = u.robot.pose2d()
        # the building is 30 x 20 m around the origin; noise-free odometry tracks the true pose to millimetres
        np.testing.assert_allclose(o[10:14], [x / 15.0, y / 10.0, math.cos(yaw), math.sin(yaw)], atol=2e-3)
        np.testing.assert_allclose(o[14:], u.task.goal / (15.0, 10.0), atol=1e-6)
        p, _ = patrol.reset(seed=5)
        assert patrol.observation_space.contains(p)
        sx, sy, syaw = patrol.unwrapped.start_pose
        np.testing.assert_allclose(p[-4:], [sx / 15.0, sy / 10.0, math.cos(syaw), math.sin(syaw)], atol=1e-6)
    finally:
        env.close()
        patrol.close()
