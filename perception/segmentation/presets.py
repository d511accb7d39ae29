"""Named ``SupervoxelSegmenter`` parameter sets, each with where it was chosen (the rest: the defaults).

- ``thesis``: the defaults, the thesis's Table 4.4 with the booleans of Table 4.5's variation 1;
- ``tuned``: chosen for re-identification on the reference experiment's tuning frame pairs
  (``scripts/reference_experiment.py``); the perception wrapper's default;
- ``equal_tuning``: the choice of ``scripts/quality_protocol.py`` (highest mean weighted overlap on its 8
  held-out frames with depth noise), the grid that PCL's LCCP was given too;
- ``equal_tuning_seed_075``: the same with the seed held at the thesis's 0.75 m.

``baseline_preset(name)`` does the same for the baselines: ``region_growing_equal_tuning`` and
``plane_cluster_equal_tuning`` (``RegionGrowingSegmenter``, ``PlaneClusterSegmenter``) are the choices of
``scripts/quality_protocol.py --baselines`` on the same 8 frames; their defaults were set on noise-free frames.
"""

from __future__ import annotations

__all__ = ["BASELINE_PRESET_NAMES", "PRESET_NAMES", "baseline_preset", "segmenter_preset"]

_PRESETS: dict[str, dict[str, object]] = {
    "thesis": {},
    "tuned": {"seed_resolution": 0.2, "threshold": 0.1},
    "equal_tuning": {"seed_resolution": 0.25, "threshold": 0.1, "convexity_criterion": True},
    "equal_tuning_seed_075": {"threshold": 0.1, "rgb_color_space": True, "adapt_lambda": False},
}
PRESET_NAMES = tuple(_PRESETS)
_BASELINE_PRESETS: dict[str, dict[str, object]] = {
    "region_growing_equal_tuning": {"voxel_size": 0.04, "k_neighbours": 30, "smoothness_threshold_deg": 12.0,
                                    "curvature_threshold": 0.2},
    "plane_cluster_equal_tuning": {"voxel_size": 0.04, "distance_threshold": 0.04, "cluster_tolerance": 0.04,
                                   "max_planes": 4, "iterations": 1000},
}
BASELINE_PRESET_NAMES = tuple(_BASELINE_PRESETS)


def segmenter_preset(name: str) -> dict[str, object]:
    """A new dict of the preset's keyword arguments: ``SupervoxelSegmenter(**segmenter_preset("tuned"))``."""
    if name not in _PRESETS:
        raise ValueError(f"unknown segmenter preset {name!r}; known: {', '.join(PRESET_NAMES)}")
    return dict(_PRESETS[name])


def baseline_preset(name: str) -> dict[str, object]:
    """A new dict of a baseline preset's keyword arguments: ``RegionGrowingSegmenter(**baseline_preset(
    "region_growing_equal_tuning"))``."""
    if name not in _BASELINE_PRESETS:
        raise ValueError(f"unknown baseline preset {name!r}; known: {', '.join(BASELINE_PRESET_NAMES)}")
    return dict(_BASELINE_PRESETS[name])
