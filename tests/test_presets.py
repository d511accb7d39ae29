"""Named segmenter parameter sets."""

from __future__ import annotations

import pytest

from perception.segmentation import PRESET_NAMES, SupervoxelSegmenter, segmenter_preset


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_every_preset_builds_a_segmenter(name: str) -> None:
    kw = segmenter_preset(name)
    seg = SupervoxelSegmenter(**kw)
    for key, value in kw.items():
        assert getattr(seg, key) == value


def test_thesis_preset_is_the_defaults_and_presets_are_copies() -> None:
    assert segmenter_preset("thesis") == {}
    a = segmenter_preset("tuned")
    a["threshold"] = 0.9
    assert segmenter_preset("tuned") == {"seed_resolution": 0.2, "threshold": 0.1}


def test_unknown_preset_names_the_known_ones() -> None:
    with pytest.raises(ValueError, match="unknown segmenter preset 'tunde'; known: thesis, tuned"):
        segmenter_preset("tunde")
