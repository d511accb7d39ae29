"""The Gymnasium env: API checkers, determinism, bad actions, ground truth, vector envs."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from support import SMALL, rollout_digest, sessions_digest

import lt_env  # noqa: F401
from lt_env.config import ConfigError
from lt_env.world.builder import MAX_EDGE


def test_make_by_module_path():
    e = gym.make("lt_env:LTWarehouse-v0", cameras=[])
    try:
        obs, _ = e.reset(seed=1)
        assert set(obs) == {"odom"}
    finally:
        e.close()


def test_gymnasium_check_env_no_warnings():
    from gymnasium.utils.env_checker import check_env

    e = gym.make("LTWarehouse-v0", render_mode="rgb_array", render_width=64, render_height=48, **SMALL)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(e.unwrapped)
    finally:
        e.close()


def test_sb3_check_env_raw_and_wrapped():
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    from lt_env.wrappers import RLObservation

    rl = {"width": 128, "height": 96}
    raw = gym.make("LTWarehouse-v0", **rl).unwrapped
    wrapped = RLObservation(gym.make("LTWarehouse-v0", **rl).unwrapped, downscale=2)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sb3_env_checker.check_env(raw)
        # Float depth is not an image for SB3: its warnings on the raw env are expected and only about that.
        for w in caught:
            assert "depth" in str(w.message) or "float" in str(w.message).lower() or "image" in str(w.message)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            sb3_env_checker.check_env(wrapped)
        obs, _ = wrapped.reset(seed=0)
        assert obs["depth_top"].dtype == np.uint8 and obs["depth_top"].shape == (48, 64, 1)
        assert obs["rgb_top"].shape == (48, 64, 3)
    finally:
        raw.close()
        wrapped.close()


def test_observation_layout(env):
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    for cam in ("top", "bottom"):
        assert obs[f"rgb_{cam}"].dtype == np.uint8 and obs[f"rgb_{cam}"].shape == (48, 64, 3)
        d = obs[f"depth_{cam}"]
        assert d.dtype == np.float32 and d.shape == (48, 64)
        assert np.all(np.isfinite(d)) and np.all(d >= 0)
        # The aisle runs past the D435's 10 m range: far pixels read 0 (invalid), the rest is valid.
        assert (d > 0).mean() > (0.7 if cam == "top" else 0.3)
    assert obs["odom"].shape == (6,)
    assert np.allclose(obs["odom"], 0.0)
    # Ground truth only in info, never in the observation.
    assert "ground_truth" not in obs and "masks" not in obs


def test_ground_truth_format(env):
    env.reset(seed=5)
    gt = env.unwrapped.ground_truth()
    assert set(gt) >= {"time", "session", "robot", "objects", "masks"}
    assert len(gt["robot"]["pose"]) == 7
    assert gt["session"] == 0 and gt["time"] == 0.0
    classes = {o["class"] for o in gt["objects"]}
    assert classes <= {"static", "semi_static", "dynamic"} and {"static", "semi_static"} <= classes
    cats = {o["category"] for o in gt["objects"]}
    assert {"box", "rack", "pillar", "fire_extinguisher", "trash_bin", "pallet", "forklift"} <= cats
    ids = [o["id"] for o in gt["objects"]]
    assert len(ids) == len(set(ids))
    for o in gt["objects"]:
        assert set(o) >= {"id", "class", "category", "present", "pose"} and len(o["pose"]) == 7
    for cam in ("top", "bottom"):
        m = gt["masks"][cam]
        assert m.dtype == np.int32 and m.shape == (48, 64)
        assert set(np.unique(m)) - {-1} <= set(ids)
        assert (m >= 0).any()
    env.step(np.zeros(3))
    assert env.unwrapped.ground_truth()["time"] == pytest.approx(1.0 / 30.0)


def test_camera_info(env):
    info = env.unwrapped.camera_info("top")
    assert info["width"] == 64 and info["height"] == 48
    K = np.asarray(info["K"])
    assert K.shape == (3, 3)
    assert K[0, 0] == pytest.approx(615.256103515625 * 64 / 640)
    assert info["frame_id"] == "camera_top_optical_frame"
    T = np.asarray(info["T_base_optical"])
    assert T.shape == (4, 4) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)
    # Optical z (forward) points roughly along base x, tilted down for the top camera.
    z = T[:3, 2]
    assert z[0] > 0.8 and z[2] < 0
    zb = np.asarray(env.unwrapped.camera_info("bottom")["T_base_optical"])[:3, 2]
    assert zb[0] > 0.8 and zb[2] > 0
    with pytest.raises(ValueError, match="nope"):
        env.unwrapped.camera_info("nope")


@pytest.mark.parametrize(
    "action, match",
    [
        ([np.nan, 0, 0], "finite"),
        ([0, np.inf, 0], "finite"),
        ([0, 0], "shape"),
        ([[0, 0, 0]], "shape"),
        ("abc", "action"),
        (["0.5", "0", "0"], r"real numbers .*holding a str \('0.5'\)"),
        ([True, 0, 0], r"real numbers .*holding a bool"),
        ([0.5, 1j, 0], r"real numbers .*holding a complex"),
        (None, r"real numbers .*None of type NoneType"),
        ([None, 0, 0], r"real numbers .*holding a NoneType"),
        (np.array([0.5, 0.0, 0.0], dtype=object), r"real numbers .*numpy array of object"),
        (np.array([True, False, True]), r"real numbers .*numpy array of bool"),
        (np.zeros(3, np.complex64), r"real numbers .*numpy array of complex64"),
        ([[1], [2, 3]], r"real numbers .*holding a list"),
    ],
)
def test_bad_actions_raise_and_env_stays_usable(env, action, match):
    env.reset(seed=0)
    before = env.unwrapped.ground_truth()["time"]
    with pytest.raises(ValueError, match=match):
        env.step(action)
    assert env.unwrapped.ground_truth()["time"] == before
    obs, *_ = env.step(np.zeros(3))
    assert env.observation_space.contains(obs)


def test_real_number_actions_of_any_real_type_are_the_same_action():
    e = gym.make("LTWarehouse-v0", cameras=[])
    try:
        def odom_after(action):
            e.reset(seed=0)
            return e.step(action)[0]["odom"]

        want = odom_after([0.5, -0.25, 0.0])
        for action in ((0.5, -0.25, 0), np.array([0.5, -0.25, 0.0], np.float32),
                       [np.float64(0.5), np.float32(-0.25), np.int64(0)], np.array([0.5, -0.25, 0.0], np.float16)):
            np.testing.assert_array_equal(odom_after(action), want)
        np.testing.assert_array_equal(odom_after(np.array([1, -3, 0], np.int16)), odom_after([1.0, -1.0, 0.0]))
    finally:
        e.close()


def test_out_of_range_actions_are_clipped():
    a = gym.make("LTWarehouse-v0", cameras=[], odometry_noise=False)
    b = gym.make("LTWarehouse-v0", cameras=[], odometry_noise=False)
    try:
        a.reset(seed=0)
        b.reset(seed=0)
        for _ in range(20):
            oa, *_ = a.step([5.0, -7.0, 2**63])  # an int beyond int64 is a real number too
            ob, *_ = b.step([1.0, -1.0, 1.0])
        assert np.array_equal(oa["odom"], ob["odom"])
    finally:
        a.close()
        b.close()


@pytest.mark.slow  # 12 s; 60-step rollouts are pinned to fixed digests in the fast suite (test_pinned_digests)
def test_determinism_same_process():
    assert rollout_digest(7, 200) == rollout_digest(7, 200)


@pytest.mark.slow
def test_determinism_other_process():
    here = rollout_digest(11, 200)
    here_dir = os.path.dirname(__file__)
    code = f"import sys; sys.path.insert(0, {here_dir!r}); import support; print(support.rollout_digest(11, 200))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300
    )
    assert out.stdout.strip().splitlines()[-1] == here


def test_different_seeds_give_different_layouts():
    e = gym.make("LTWarehouse-v0", cameras=[])
    try:
        e.reset(seed=1)
        a = e.unwrapped.ground_truth()["objects"]
        e.reset(seed=2)
        b = e.unwrapped.ground_truth()["objects"]
        e.reset(seed=1)
        c = e.unwrapped.ground_truth()["objects"]
        assert [o["id"] for o in a] == [o["id"] for o in b], "ids are stable"
        assert a != b
        assert a == c
    finally:
        e.close()


def test_several_envs_in_one_process_and_close_idempotent():
    envs = [gym.make("LTWarehouse-v0", **SMALL) for _ in range(2)]
    clients = {e.unwrapped.client for e in envs}
    assert len(clients) == 2
    for e in envs:
        e.reset(seed=0)
    o0, *_ = envs[0].step([1, 0, 0])
    o1, *_ = envs[1].step([1, 0, 0])
    assert np.array_equal(o0["rgb_top"], o1["rgb_top"])
    envs[0].close()
    envs[0].close()  # idempotent
    o1, *_ = envs[1].step([1, 0, 0])  # the other env is unaffected
    assert o1["rgb_top"].shape == (48, 64, 3)
    envs[1].close()
    with pytest.raises(RuntimeError, match="closed"):
        envs[1].unwrapped.ground_truth()


def test_async_vector_env_two_workers():
    vec = gym.vector.AsyncVectorEnv([lambda: gym.make("LTWarehouse-v0", **SMALL)] * 2)
    try:
        obs, infos = vec.reset(seed=[0, 1])
        assert obs["rgb_top"].shape == (2, 48, 64, 3)
        for _ in range(3):
            obs, r, term, trunc, infos = vec.step(np.zeros((2, 3), dtype=np.float32))
        assert obs["odom"].shape == (2, 6) and r.shape == (2,)
    finally:
        vec.close()


def test_kwargs_override_and_errors():
    e = gym.make("LTWarehouse-v0", cameras=["top"], width=32, height=24, depth_noise=False, control_hz=10.0)
    try:
        obs, _ = e.reset(seed=0)
        assert set(obs) == {"rgb_top", "depth_top", "odom"}
        assert obs["depth_top"].shape == (24, 32)
        e.step(np.zeros(3))
        assert e.unwrapped.ground_truth()["time"] == pytest.approx(0.1)
    finally:
        e.close()
    with pytest.raises(ConfigError, match="robot.max_speed"):
        gym.make("LTWarehouse-v0", robot={"max_speed": 1.0})
    with pytest.raises(ConfigError, match="cameras"):
        gym.make("LTWarehouse-v0", cameras=["left"])
    with pytest.raises(ConfigError, match="width"):
        gym.make("LTWarehouse-v0", width=-5)


def test_shortcuts_and_nested_sections_merge():
    """``depth_noise=False`` is kept beside a ``camera={...}`` dict (either order); a key set twice fails."""
    from lt_env.config import make_config

    colour = {"colour": {"shot_noise": False}}
    for kw in ({"depth_noise": False, "camera": colour}, {"camera": colour, "depth_noise": False}):
        cfg = make_config(**kw, width=80)
        assert (cfg.camera.noise.enabled, cfg.camera.colour.shot_noise, cfg.camera.width) == (False, False, 80)
    assert colour == {"colour": {"shot_noise": False}}  # the caller's dict is not changed
    assert make_config(width=80, camera={"width": 80}).camera.width == 80
    with pytest.raises(ConfigError, match="camera.width.*set twice"):
        make_config(width=64, camera={"width": 32})


def test_depth_noise_switch():
    """The axial model's errors stay within 5 frontal sigma (the stereo model's: tests/test_d435.py)."""
    clean = gym.make("LTWarehouse-v0", cameras=["top"], depth_noise=False, **SMALL)
    noisy = gym.make("LTWarehouse-v0", cameras=["top"], depth_noise=True, sensor_model="axial", **SMALL)
    try:
        dc = clean.reset(seed=0)[0]["depth_top"]
        dn = noisy.reset(seed=0)[0]["depth_top"]
        both = (dc > 0) & (dn > 0)
        assert both.mean() > 0.3
        assert not np.array_equal(dc, dn)
        # Within 5 sigma of the D435 stereo error (sigma = z^2 s / (f B), f of the 87 deg depth imager at 640 px).
        sigma = dc[both] ** 2 * 0.1 / (320.0 / np.tan(np.radians(43.5)) * 0.05)
        assert np.all(np.abs(dc[both] - dn[both]) <= 5 * sigma + 0.002)
    finally:
        clean.close()
        noisy.close()


def test_render_modes():
    e = gym.make("LTWarehouse-v0", render_mode="rgb_array", cameras=[], render_width=80, render_height=60)
    try:
        e.reset(seed=0)
        img = e.render()
        assert img.shape == (60, 80, 3) and img.dtype == np.uint8 and img.std() > 1
    finally:
        e.close()
    if not os.environ.get("DISPLAY"):
        from lt_env.env import LTWarehouseEnv

        assert "human" not in LTWarehouseEnv.metadata["render_modes"]
        with pytest.raises(RuntimeError, match="display"):
            LTWarehouseEnv(render_mode="human")


def test_collision_with_rack_is_reported_and_blocks():
    # Aisle between rows C and D (rack D spans y in [-0.5, 0.5]); face +y and drive into it.
    e = gym.make("LTWarehouse-v0", cameras=[])
    try:
        e.reset(seed=0, options={"robot_pose": (-9.0, -2.0, np.pi / 2)})
        hit = False
        for _ in range(150):
            _, _, _, _, info = e.step([1.0, 0.0, 0.0])
            hit |= info["collision"]
        pose = e.unwrapped.ground_truth()["robot"]["pose"]
        assert hit, "driving into a rack must be reported"
        cats = {o["id"]: o["category"] for o in e.unwrapped.ground_truth()["objects"]}
        assert info["collision_ids"] and {cats[i] for i in info["collision_ids"]} <= {"rack", "box"}
        radius = e.unwrapped.config.robot.base_radius
        assert pose[1] < -0.5 - radius + 0.05, f"the base went into the rack: y = {pose[1]:.3f}"
        assert pose[1] > -1.5, "the robot should have driven up to the rack"
    finally:
        e.close()


def test_free_driving_has_no_collision_and_odometry_drifts_only_with_noise():
    def drive(noise: bool):
        e = gym.make("LTWarehouse-v0", cameras=[], odometry_noise=noise)
        try:
            obs, _ = e.reset(seed=3)
            collisions = 0
            for k in range(240):
                a = [1.0, 0.0, 0.0] if k < 120 else ([0.0, 0.0, 0.5] if k < 180 else [0.0, 0.4, 0.0])
                obs, _, _, _, info = e.step(a)
                collisions += info["collision"]
            gt = np.array(info["ground_truth"]["robot"]["pose"])
            x0, y0, yaw0 = e.unwrapped.scenario.spawn
            c, s = np.cos(yaw0), np.sin(yaw0)
            odom_map = np.array(
                [x0 + c * obs["odom"][0] - s * obs["odom"][1], y0 + s * obs["odom"][0] + c * obs["odom"][1]]
            )
            return (
                collisions,
                float(np.linalg.norm(gt[:2] - odom_map)),
                float(np.linalg.norm(gt[:2] - (x0, y0))),
            )
        finally:
            e.close()

    col, err_clean, dist = drive(False)
    assert col == 0
    assert dist > 3.0
    assert err_clean < 0.01 * dist, f"noise-free odometry should track ground truth, error {err_clean:.3f} m"
    _, err_noisy, _ = drive(True)
    assert err_noisy > 2 * err_clean and err_noisy > 0.005, (
        f"noisy odometry should drift, error {err_noisy:.4f} m"
    )


@pytest.mark.slow
def test_sessions_deterministic_across_processes():
    here = sessions_digest(5)
    assert sessions_digest(6) != here
    here_dir = os.path.dirname(__file__)
    code = f"import sys; sys.path.insert(0, {here_dir!r}); import support; print(support.sessions_digest(5))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    assert out.stdout.strip().splitlines()[-1] == here


def test_info_carries_session_changes_and_lighting(env):
    _, info = env.reset(seed=0)
    assert info["session"] == 0 and info["changes"] == [] and info["lighting"] == "day"
    _, info = env.reset()
    assert info["session"] == 1 and info["changes"] and info["ground_truth"]["session"] == 1
    gt = env.unwrapped.ground_truth()
    assert [c for c in gt["changes"] if c["session"] == 1] == info["changes"]
    # Session 0's timed change (8 s in) was still due when it ended: applied while the robot was away.
    assert [c["session"] for c in gt["changes"]].count(0) >= 1
    assert {"forklift", "worker_0"} <= set(gt["actors"])
    with pytest.raises(ValueError, match="unknown key"):
        env.reset(options={"sesion": 1})


@pytest.mark.parametrize("renderer", ["tiny", "egl"])
def test_world_meshes_follow_the_renderer(renderer):
    """TinyRenderer gets MAX_EDGE mesh cells; EGL (which pays per vertex) unsubdivided meshes."""
    e = gym.make("LTWarehouse-v0", **{**SMALL, "renderer": renderer})
    try:
        u = e.unwrapped
        if u.renderer != renderer:
            pytest.skip(f"{renderer} is not available here")
        assert u.world.max_edge == (math.inf if renderer == "egl" else MAX_EDGE)
    finally:
        e.close()
