"""lt-warehouse: a Gymnasium/PyBullet warehouse for long-term visual SLAM.

``import lt_env`` registers ``LTWarehouse-v0``; ``gymnasium.make("lt_env:LTWarehouse-v0")`` works too.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from lt_env.config import ConfigError, EnvConfig, make_config

__all__ = ["ConfigError", "EnvConfig", "make_config", "ENV_ID"]
__version__ = "0.1.0"

ENV_ID = "LTWarehouse-v0"
MAX_EPISODE_STEPS = 1000

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="lt_env.env:LTWarehouseEnv", max_episode_steps=MAX_EPISODE_STEPS)
