"""Named ``SupervoxelSegmenter`` parameter sets, each with where it was chosen (the rest: the defaults).

- ``thesis``: the defaults, the thesis's Table 4.4 with the booleans of Table 4.5's variation 1;
- ``tuned``: chosen for re-identification on the reference experiment's tuning frame pairs
  (``scripts/reference_experiment.py``); the perception wrapper's default;
- ``equal_tuning``: the choice of ``scripts/quality_protocol.py`` (highest mean weighted overlap on its 8
  held-out frames with depth noise), the grid that PCL's LCCP was given too;
- ``equal_tuning_seed_075``: the same with the seed held at the thesis's 0.75 m.
"""

from __future__ import annotations

__all__ = ["PRESET_NAMES", "segmenter_preset"]

_PRESETS: dict[str, dict[str, object]] = {
    "thesis": {},
    "tuned": {"seed_resolution": 0.2, "threshold": 0.1},
    "equal_tuning": {"seed_resolution": 0.25, "threshold": 0.1, "convexity_criterion": True},
    "equal_tuning_seed_075": {"threshold": 0.1, "rgb_color_space": True, "adapt_lambda": False},
}
PRESET_NAMES = tuple(_PRESETS)


def segmenter_preset(name: str) -> dict[str, object]:
    """A new dict of the preset's keyword arguments: ``SupervoxelSegmenter(**segmenter_preset("tuned"))``."""
    if name not in _PRESETS:
        raise ValueError(f"unknown segmenter preset {name!r}; known: {', '.join(PRESET_NAMES)}")
    return dict(_PRESETS[name])
