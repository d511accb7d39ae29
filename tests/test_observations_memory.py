"""The scan's memory: points kept in the odom frame, read back per sector around the base; the profile's option."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from lt_env import ConfigError
from lt_env.sensors.scan_memory import ScanMemory

MEMORY = {"scan_memory": 20, "scan_sectors": 8}


def _sector(bearing: float, sectors: int) -> int:
    return int(math.floor((bearing + math.pi) / (2 * math.pi / sectors)))


def test_a_point_seen_ahead_stays_where_it_was_as_the_robot_moves_and_turns():
    m = ScanMemory(length=3, sectors=8, keep_range=1.2, max_range=5.0)
    r = m.update(np.array([[1.0, 0.0], [np.nan, np.nan]]), np.array([0.0, 0.0, 0.0]))
    assert r[_sector(0.0, 8)] == pytest.approx(1.0) and np.count_nonzero(r < 5.0) == 1
    # 0.6 m on along +x and turned left by 90 deg: the point is 0.4 m away on the right (bearing -90 deg)
    r = m.update(np.empty((0, 2)), np.array([0.6, 0.0, math.pi / 2]))
    assert r[_sector(-math.pi / 2 + 1e-9, 8)] == pytest.approx(0.4) and np.count_nonzero(r < 5.0) == 1
    # two more scans without points: the first falls out of the memory of 3
    r = m.update(np.empty((0, 2)), np.array([0.6, 0.0, math.pi / 2]))
    assert np.count_nonzero(r < 5.0) == 1
    r = m.update(np.empty((0, 2)), np.array([0.6, 0.0, math.pi / 2]))
    assert (r == 5.0).all()


def test_far_points_are_not_kept_and_reset_forgets():
    m = ScanMemory(length=10, sectors=4, keep_range=1.2, max_range=5.0)
    assert (m.update(np.array([[1.3, 0.0], [0.0, -1.25]]), np.zeros(6)) == 5.0).all()
    r = m.update(np.array([[0.0, 0.5]]), np.array([1.0, 2.0, 0.0]))  # bearing +90 deg: sector 3 of 4
    assert r.tolist() == [5.0, 5.0, 5.0, 0.5]
    m.reset()
    assert (m.update(np.empty((0, 2)), np.array([1.0, 2.0, 0.0])) == 5.0).all()


def test_bad_memory_arguments():
    for kwargs, word in (({"length": 0}, "length"), ({"sectors": 0}, "sectors"), ({"keep_range": 0.0}, "keep_range"),
                         ({"max_range": -1.0}, "max_range")):
        with pytest.raises(ValueError, match=word):
            ScanMemory(**{"length": 2, "sectors": 4, "keep_range": 1.0, "max_range": 5.0, **kwargs})
    for key, value in (("scan_memory", -1), ("scan_sectors", 0), ("scan_memory_range", 0.0)):
        with pytest.raises(ConfigError, match=f"observation.{key}"):
            gym.make("LTWarehouse-PointNav-v0", obs="scan", observation={key: value})


def test_scan_points_are_where_the_ranges_were_measured():
    env = gym.make("LTWarehouse-PointNav-v0", obs="scan")
    try:
        u = env.unwrapped
        env.reset(seed=0, options={"robot_pose": (-10.0, -2.0, math.pi / 2)})  # facing rack D, 1.5 m off
        sc = u._observation.scanner
        depth = u.chains["top"].last.depth
        r, p = sc.scan(depth), sc.points(depth)
        hit = r < sc.max_range
        assert hit.sum() > sc.beams // 2 and np.isnan(p[~hit]).all()
        np.testing.assert_allclose(np.hypot(p[hit, 0], p[hit, 1]), r[hit], rtol=1e-12)
        both = sc.scan_and_points(depth)  # one pass: the same ranges and points bit for bit
        assert np.array_equal(both[0], r) and np.array_equal(both[1], p, equal_nan=True)
    finally:
        env.close()


def test_the_profile_appends_the_memory_and_forgets_between_episodes():
    plain = gym.make("LTWarehouse-PointNav-v0", obs="scan")
    env = gym.make("LTWarehouse-PointNav-v0", obs="scan", observation=MEMORY)
    again = gym.make("LTWarehouse-PointNav-v0", obs="scan", observation=MEMORY)
    try:
        assert env.observation_space.shape == (32 + 8 + 10,)
        pose = {"robot_pose": (-10.0, -1.5, math.pi / 2)}  # facing rack D, 1 m before its face
        a, _ = plain.reset(seed=3, options=pose)
        b, _ = env.reset(seed=3, options=pose)
        assert env.observation_space.contains(b)
        np.testing.assert_array_equal(a[:32], b[:32])
        np.testing.assert_array_equal(a[32:], b[40:])
        assert b[32 + _sector(0.0, 8)] * 5.0 == pytest.approx(1.0, abs=0.05)  # the rack ahead
        # turned right by 90 deg (on the spot): the rack leaves the camera's view, the memory keeps it on the left
        for _ in range(12):
            b, *_ = env.step(np.array([0.0, 0.0, -1.0], np.float32))
        assert b[:32].min() * 5.0 > 1.5 and b[32 + _sector(math.pi / 2 - 1e-9, 8)] * 5.0 < 1.1
        # a new episode starts with no memory: as a fresh env with the same seed, bit for bit
        c, _ = env.reset(seed=4)
        d, _ = again.reset(seed=4)
        np.testing.assert_array_equal(c, d)
        for _ in range(3):
            action = np.array([0.5, 0.2, 0.3], np.float32)
            np.testing.assert_array_equal(env.step(action)[0], again.step(action)[0])
    finally:
        for e in (plain, env, again):
            e.close()
