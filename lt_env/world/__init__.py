"""The warehouse world: scenario layout (pure geometry) and its PyBullet builder."""

from __future__ import annotations

from lt_env.world.builder import World
from lt_env.world.layout import (
    CATEGORIES,
    CLASS_OF,
    Layout,
    ObjectSpec,
    Slot,
    WorldSpec,
    sample_layout,
    world_spec,
)

__all__ = [
    "CATEGORIES",
    "CLASS_OF",
    "Layout",
    "ObjectSpec",
    "Slot",
    "World",
    "WorldSpec",
    "sample_layout",
    "world_spec",
]
