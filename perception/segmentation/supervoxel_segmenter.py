"""The thesis's segmentation: VCCS supervoxels, then colour + geometry merging, behind one interface."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from perception.checks import check_flag, check_number

from .merging import MergeResult, RegionMerger
from .vccs import VCCSResult, supervoxel_clustering
from .workspace import Workspace

__all__ = ["SegmentationInfo", "SupervoxelSegmenter", "prepare_inputs"]


def prepare_inputs(points: object, colors: object) -> tuple[np.ndarray, np.ndarray]:
    """Check (N, 3) points and colours; return float32 points (NaN rows where the point or its colour
    is not finite) and float32 colours in 0..255.

    Colours are uint8 RGB (0..255) or floats in [0, 1].
    """
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    if not np.issubdtype(pts.dtype, np.floating):
        raise ValueError(f"points must be a float array, got dtype {pts.dtype}")
    cols = np.asarray(colors)
    if cols.ndim != 2 or cols.shape[1] != 3 or cols.shape[0] != pts.shape[0]:
        raise ValueError(f"colors must have shape ({pts.shape[0]}, 3), got {cols.shape}")
    if cols.dtype == np.uint8:  # nothing to mask: no copy of float32 C-contiguous points
        return np.ascontiguousarray(pts, dtype=np.float32), cols.astype(np.float32)
    p32 = np.array(pts, dtype=np.float32, order="C")
    if not np.issubdtype(cols.dtype, np.floating):
        raise ValueError(f"colors must be uint8 (0..255) or float in [0, 1], got dtype {cols.dtype}")
    c32 = cols.astype(np.float32)
    bad = ~np.isfinite(c32).all(axis=1)
    if bad.any():
        p32[bad] = np.nan
        c32[bad] = 0.0
    if c32.size and (c32.min() < 0 or c32.max() > 1):
        raise ValueError("colors as floats must lie in [0, 1] (use uint8 for 0..255)")
    return p32, c32 * np.float32(255.0)


@dataclass
class SegmentationInfo:
    """Intermediate results of one ``segment`` call."""

    supervoxel_labels: np.ndarray  # (N,) supervoxel of each input point, -1 = none
    n_supervoxels: int
    n_segments: int
    timings: dict[str, float] = field(default_factory=dict)  # seconds per stage
    vccs: VCCSResult | None = None
    merge: MergeResult | None = None


class SupervoxelSegmenter:
    """VCCS + Verdoja et al. merging. Defaults: the ``tuned`` preset (seed 0.2 m, threshold 0.1; the rest the
    thesis's values), chosen on this world's frames; the thesis's best values (Tables 4.4, 4.5 var. 1) are
    ``SupervoxelSegmenter(**segmenter_preset("thesis"))``.

    Points should be in the camera frame (z forward) like PCL assumes: normals are flipped towards
    ``viewpoint`` and ``use_single_camera_transform`` voxelises in (x/z, y/z, log z) (PCL's default for
    organised clouds and the Verdoja et al. tool's default; off here because clouds arrive as (N, 3)).
    ``lambda_`` is the manual lambda, used when both ``adapt_lambda`` and ``equalization`` are False.
    ``supervoxel_normals``: "vccs" (the supervoxels' VCCS normals, as the Verdoja et al. code) or "pca"
    (each supervoxel's PCA normal of its voxels, as merged regions get; unbiased under depth noise).
    ``convexity_tolerance`` (degrees, 0: the thesis's test): with ``convexity_criterion``, adjacent supervoxels
    whose normals lie within it count as convex, as in PCL's LCCP (noise makes the strict test a coin toss on a
    plane).
    A point gets -1 when it or its colour is not finite, or when its voxel joined no supervoxel (PCL's
    label 0: voxels no seed reached). There is no minimum number of points per voxel.
    """

    def __init__(self, voxel_resolution: float = 0.015, seed_resolution: float = 0.2,
                 color_importance: float = 0.2, spatial_importance: float = 0.4,
                 normal_importance: float = 1.0, threshold: float = 0.1,
                 rgb_color_space: bool = False, convexity_criterion: bool = False,
                 adapt_lambda: bool = True, equalization: bool = False, lambda_: float = 0.5,
                 use_single_camera_transform: bool = False,
                 viewpoint: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 supervoxel_normals: str = "vccs", convexity_tolerance: float = 0.0) -> None:
        self.voxel_resolution = check_number("voxel_resolution", voxel_resolution)
        self.seed_resolution = check_number("seed_resolution", seed_resolution)
        if self.seed_resolution < self.voxel_resolution:
            raise ValueError(f"seed_resolution ({seed_resolution}) must be >= voxel_resolution "
                             f"({voxel_resolution})")
        self.color_importance = check_number("color_importance", color_importance, allow_zero=True)
        self.spatial_importance = check_number("spatial_importance", spatial_importance, allow_zero=True)
        self.normal_importance = check_number("normal_importance", normal_importance, allow_zero=True)
        self.threshold = check_number("threshold", threshold, allow_zero=True)
        self.rgb_color_space = check_flag("rgb_color_space", rgb_color_space)
        self.convexity_criterion = check_flag("convexity_criterion", convexity_criterion)
        self.adapt_lambda = check_flag("adapt_lambda", adapt_lambda)
        self.equalization = check_flag("equalization", equalization)
        self.use_single_camera_transform = check_flag("use_single_camera_transform",
                                                       use_single_camera_transform)
        lam = check_number("lambda_", lambda_, allow_zero=True)
        if lam > 1:
            raise ValueError(f"lambda_ must lie in [0, 1], got {lambda_!r}")
        vp = np.asarray(viewpoint, dtype=np.float64)
        if vp.shape != (3,) or not np.isfinite(vp).all():
            raise ValueError(f"viewpoint must be 3 finite numbers, got {viewpoint!r}")
        self.viewpoint = vp
        self.convexity_tolerance = check_number("convexity_tolerance", convexity_tolerance, allow_zero=True)
        self.merger = RegionMerger(self.threshold, self.rgb_color_space, self.convexity_criterion,
                                   self.adapt_lambda, self.equalization, lam, tuple(vp), supervoxel_normals,
                                   self.convexity_tolerance)
        self.supervoxel_normals = supervoxel_normals
        self.last_timings: dict[str, float] = {}
        self.last_info: SegmentationInfo | None = None
        self._workspace = Workspace()  # scratch kept from frame to frame

    def supervoxels(self, points: object, colors: object) -> VCCSResult:
        """Stage 1 only: VCCS; ``point_labels`` has one entry per input point (-1 = no supervoxel)."""
        p, c = prepare_inputs(points, colors)
        with self._workspace.lock:
            return supervoxel_clustering(p, c, self.voxel_resolution, self.seed_resolution,
                        self.color_importance, self.spatial_importance, self.normal_importance,
                        self.use_single_camera_transform, self.viewpoint, self._workspace)

    def segment(self, points: object, colors: object, return_info: bool = False
                ) -> np.ndarray | tuple[np.ndarray, SegmentationInfo]:
        """Label each point with a segment id (0..M-1), -1 where it belongs to no supervoxel."""
        t0 = time.perf_counter()
        sv = self.supervoxels(points, colors)
        t1 = time.perf_counter()
        labels, merge = self.merge_supervoxels(sv)
        t2 = time.perf_counter()
        timings = dict(sv.timings)
        timings["merging"] = t2 - t1
        timings["total"] = t2 - t0
        self.last_timings = timings
        info = SegmentationInfo(supervoxel_labels=sv.point_labels, n_supervoxels=sv.centroid_xyz.shape[0],
                                n_segments=merge.n_regions, timings=timings, vccs=sv, merge=merge)
        self.last_info = info
        return (labels, info) if return_info else labels

    def merge_supervoxels(self, sv: VCCSResult) -> tuple[np.ndarray, MergeResult]:
        """Stage 2 only, on the result of ``supervoxels`` (which need not come from this segmenter: one VCCS
        run can be merged with several parameter sets): each point's segment (-1 = none) and the merge."""
        merge = self.merger.merge(sv.voxel_labels, sv.grid.xyz, sv.grid.rgb, sv.centroid_xyz,
                                  sv.centroid_normal, sv.adjacency)
        if not sv.centroid_xyz.shape[0]:
            return np.full(sv.point_labels.shape[0], -1, np.int64), merge
        return np.append(merge.region_of, -1)[sv.point_labels], merge  # point label -1 -> -1
