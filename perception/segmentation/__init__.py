"""Point-cloud segmentation: VCCS supervoxels + Verdoja et al. merging, and two baselines.

``SupervoxelSegmenter(**params).segment(points, colors) -> labels`` (one int per point, -1 = none);
colours are uint8 RGB (0..255) or floats in [0, 1]. ``segment(..., return_info=True)`` also returns the
supervoxel label of each point and per-stage timings (also kept in ``last_timings``). The baselines
``PlaneClusterSegmenter`` and ``RegionGrowingSegmenter`` share the ``segment(points, colors)`` call.
``segmenter_preset(name)`` gives the named parameter sets (``PRESET_NAMES``) and says where each was chosen;
``baseline_preset(name)`` the baselines' (``BASELINE_PRESET_NAMES``).
"""

from __future__ import annotations

from .baselines import PlaneClusterSegmenter, RegionGrowingSegmenter
from .colour import ciede2000, rgb_to_lab
from .merging import MergeResult, RegionMerger
from .presets import BASELINE_PRESET_NAMES, PRESET_NAMES, baseline_preset, segmenter_preset
from .supervoxel_segmenter import SegmentationInfo, SupervoxelSegmenter
from .vccs import VCCSResult, supervoxel_clustering

__all__ = [
    "BASELINE_PRESET_NAMES",
    "MergeResult",
    "PRESET_NAMES",
    "PlaneClusterSegmenter",
    "RegionGrowingSegmenter",
    "RegionMerger",
    "SegmentationInfo",
    "SupervoxelSegmenter",
    "VCCSResult",
    "baseline_preset",
    "ciede2000",
    "rgb_to_lab",
    "segmenter_preset",
    "supervoxel_clustering",
]
