"""Each EGL env renders in its own GL context, into a surface of its image size (lt_env.sensors.egl_context)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest

import lt_env  # noqa: F401
from lt_env.sensors import egl_context

KW = {"width": 64, "height": 48, "renderer": "egl", "cameras": ["top"], "depth_noise": False}


def _make(**kw):
    env = gym.make("LTWarehouse-v0", **{**KW, **kw})
    if env.unwrapped.renderer != "egl":
        env.close()
        pytest.skip("the EGL renderer does not load here")
    return env


def _frames(env, n: int = 3) -> list[np.ndarray]:
    obs, _ = env.reset(seed=0)
    out = [obs["rgb_top"].copy()]
    for _ in range(n):
        obs, *_ = env.step(np.array([0.5, 0.0, 0.2], np.float32))
        out.append(obs["rgb_top"].copy())
    return out


def test_a_second_egl_env_does_not_change_the_first_ones_images():
    """PyBullet's plugin leaves the newest client's context current: without rebinding, env a would
    render env b's scene (a different scenario here)."""
    a = _make()
    try:
        alone = _frames(a)
        b = _make(scenario="small")
        try:
            b_frames = _frames(b)
            for x, y in zip(_frames(a), alone, strict=True):
                np.testing.assert_array_equal(x, y)
            assert not np.array_equal(b_frames[0], alone[0])  # sanity: b sees another world
        finally:
            b.close()
        for x, y in zip(_frames(a), alone, strict=True):  # and after b is gone
            np.testing.assert_array_equal(x, y)
    finally:
        a.close()


def test_pictures_between_steps_leave_camera_images_unchanged_and_users_get_the_plugin_surface():
    plain, shown = _make(), _make(render_mode="rgb_array")
    try:
        ref = _frames(plain)
        obs, _ = shown.reset(seed=0)
        got = [obs["rgb_top"].copy()]
        for _ in range(3):
            assert shown.render().shape == (480, 640, 3)
            obs, *_ = shown.step(np.array([0.5, 0.0, 0.2], np.float32))
            got.append(obs["rgb_top"].copy())
        for x, y in zip(got, ref, strict=True):
            np.testing.assert_array_equal(x, y)
        # After the env's renders the plugin's own 1024x768 surface is current again: a user's
        # getCameraImage of any size up to it renders the whole image.
        c = shown.unwrapped.client
        view = p.computeViewMatrix((-10.0, -2.0, 1.5), (-8.0, -2.0, 1.0), (0.0, 0.0, 1.0))
        proj = p.computeProjectionMatrixFOV(60.0, 4 / 3, 0.05, 30.0)
        rgba = np.asarray(p.getCameraImage(800, 600, view, proj, physicsClientId=c)[2], np.uint8).reshape(600, 800, 4)
        assert rgba[:40].std() > 0 and rgba[-40:].std() > 0 and rgba[:, -40:].std() > 0
    finally:
        plain.close()
        shown.close()


def test_close_releases_the_context_record():
    env = _make()
    c = env.unwrapped.client
    env.reset(seed=0)
    assert c in egl_context._TARGETS and egl_context._TARGETS[c].surfaces
    env.close()
    assert c not in egl_context._TARGETS
    egl_context.bind(c, 64, 48)  # unknown clients are left alone
    egl_context.unbind(c)


def _renderer_in_child(queue) -> None:
    env = gym.make("LTWarehouse-v0", **KW)
    obs, _ = env.reset(seed=0)
    queue.put((env.unwrapped.renderer, obs["rgb_top"].shape))
    env.close()


def test_a_process_forked_after_egl_falls_back_to_tinyrenderer_instead_of_hanging():
    """Mesa's EGL state does not survive a fork (AsyncVectorEnv's default on Linux, after its dummy env):
    the forked env warns and renders with TinyRenderer; spawn / forkserver workers keep EGL."""
    import multiprocessing as mp

    env = _make()
    env.reset(seed=0)
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_renderer_in_child, args=(queue,))
    proc.start()
    try:
        renderer, shape = queue.get(timeout=120)
    finally:
        proc.join(timeout=30)
        if proc.is_alive():
            proc.kill()
        env.close()
    assert renderer == "tiny" and shape == (48, 64, 3)
    assert proc.exitcode == 0
