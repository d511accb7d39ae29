"""Seeded rollouts, long-term runs and wrapped envs give pinned digests, bit for bit, per renderer and sensor model.

The ``axial`` digests were taken at commit 2c31258 with the same calls, before the D435 stereo model existed:
``sensor_model="axial"`` keeps that model's frames exactly. The ``d435`` ones pin the default sensor model.
A change that is meant to alter what a seed gives updates them in the same commit and says why; any other
change must leave them as they are.
"""

from __future__ import annotations

import functools
import hashlib

import gymnasium as gym
import numpy as np
import pytest
from support import SMALL, digest, rollout_digest, sessions_digest

from lt_env.wrappers import RLObservation
from lt_env.wrappers.perception import PerceptionObservation

PINNED = {
    "rollout_tiny": "2871ba85f049613601f9ede799f36207ddd0737d0cc28f7fa52d828feb701af3",
    "rollout_tiny_aged_raster": "78343a362ec6a64b6536e3c36f8e04ee891daccef3e9f3c7e7767df1bd30b902",
    "rollout_egl": "d4780e20ffdfeef88fd8f570677bea24b19aaada381c547373c68f2e61c161a6",
    "rollout_egl_aged_raster": "3990b81b132663ddfa26bad25b2806332958bc9d71122fa9766346a6774dd3b3",
    "sessions_tiny": "410e8f835c385cb61dd62ede1269057e8c39933f85d8b1cb31416027f5d372a9",
    "sessions_egl": "9fa474650fa45ba8c119e3effae753e428786328856533a5acd2b68b34df1f22",
    "perception_tiny": "9a86c44ba6b3ea3b3f78c07d77006afa9f10b6eb35ec1901aa691575d531338d",
    "rl_tiny": "3dda3e88df8ef86416cc46256032a5cb8f5ca1440dec420b65191c9c8aacd37f",
    "perception_egl": "281b64a49f14b71bc7e483ebf8e4e5c4fab683ed4ae5dc98ad18f7b9571ec462",
    "rl_egl": "48a33044f0a4d2f2ec0918129b9d0c2dcf5e9e18c4b0e5fb8fd2e784f4ddfcfa",
}
PINNED_D435 = {
    "rollout_tiny": "44f8a3de3990634aea2a869d26d210068e38e8ffe9c7cb70c2676cf6b3983b07",
    "rollout_tiny_aged_raster": "f7e51bc3c8500f27180daae8f854999908d9e172dc04047f41e026734eb9dad2",
    "sessions_tiny": "7859659b2c8aed04a0f10e41ce29a341a618dd631d9f47cf8fb658e80f50de3c",
    "perception_tiny": "b8ae8698b6041391bbd06045f1a273accddcbaf6524fa9ab644bdc586cd252ea",
    "rl_tiny": "20f4310750f1df2cc4c20a4f04b9a58949918b4fd5276cc0e26a5b4faef5211b",
    "rollout_egl": "42250eccdce4fdafddfe9af0f36dec0d51ef6b4caaa96c7bc016f209ff4e651d",
    "rollout_egl_aged_raster": "21e4e4cf766f8da3ecda2715089131f1c1e5981fb5116f3f6ce499e0c9bbc8da",
    "sessions_egl": "3f737ad2b61c0095eca932942324bfa9d63b8b0ab537a2b09035a7416de7d173",
    "perception_egl": "ffe7f7918dae00c2fadf1f9850190fd1129c492d52e946d0d70c1692ce5fd1f8",
    "rl_egl": "e02a558b476a1ebb9429d93c533e18ff0fb603f2ae72d7824e5e8161bc8a9bfb",
}


@functools.cache
def egl_renders() -> bool:
    """Whether ``renderer="egl"`` gets EGL here (without it the env falls back to TinyRenderer)."""
    env = gym.make("LTWarehouse-v0", **SMALL, cameras=["top"], renderer="egl")
    try:
        return env.unwrapped.renderer == "egl"
    finally:
        env.close()


@pytest.fixture(params=["tiny", "egl"])
def renderer(request) -> str:
    if request.param == "egl" and not egl_renders():
        pytest.skip('EGL is unavailable here: renderer="egl" falls back to TinyRenderer, so the egl digests '
                    "cannot be checked")
    return request.param


@pytest.fixture(params=["axial", "d435"])
def model(request) -> str:
    return request.param


def pinned(model: str, key: str) -> str:
    return (PINNED if model == "axial" else PINNED_D435)[key]


def test_rollout(renderer, model):
    assert rollout_digest(11, 60, renderer=renderer, sensor_model=model) == pinned(model, f"rollout_{renderer}")


def _wrapped_digest(env, seed: int, steps: int, rng: np.random.Generator) -> str:
    try:
        h = hashlib.sha256()
        digest(env.reset(seed=seed), h)
        for _ in range(steps):
            digest(env.step(rng.uniform(-1, 1, 3).astype(np.float32)), h)
        return h.hexdigest()
    finally:
        env.close()


def test_rollout_in_the_warehouse_with_raster_masks_and_depth_noise(renderer, model):
    got = rollout_digest(3, 40, renderer=renderer, mask_source="raster", scenario="warehouse", depth_noise=True,
                         sensor_model=model)
    assert got == pinned(model, f"rollout_{renderer}_aged_raster")


def test_sessions(renderer, model):
    got = sessions_digest(5, action_seed=5, renderer=renderer, sensor_model=model)
    assert got == pinned(model, f"sessions_{renderer}")


def test_perception_and_rl_wrappers(renderer, model):
    """The perception wrapper's steps and then the RL wrapper's draw their actions from one generator."""
    rng = np.random.default_rng(0)
    cam = gym.make("LTWarehouse-v0", width=96, height=72, renderer=renderer, cameras=["top"], sensor_model=model)
    perception = _wrapped_digest(PerceptionObservation(cam), 2, 6, rng)
    rl_env = gym.make("LTWarehouse-v0", width=64, height=48, renderer=renderer, sensor_model=model)
    rl = _wrapped_digest(RLObservation(rl_env), 4, 10, rng)
    assert (perception, rl) == (pinned(model, f"perception_{renderer}"), pinned(model, f"rl_{renderer}"))
