"""Baselines: plane removal + Euclidean clusters, and region growing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.segmentation import PlaneClusterSegmenter, RegionGrowingSegmenter
from perception.segmentation.synthetic import two_boxes_scene


@pytest.fixture(scope="module")
def boxes():
    return two_boxes_scene(np.random.default_rng(1))


def _factories():
    return [lambda: PlaneClusterSegmenter(rng=np.random.default_rng(0)), lambda: RegionGrowingSegmenter()]


@pytest.mark.parametrize("make", _factories())
def test_separates_two_boxes_from_each_other_and_the_plane(boxes, make) -> None:
    pts, cols, gt = boxes
    labels = make().segment(pts, cols)
    assert labels.shape == gt.shape
    major = []
    for g in (0, 1, 2):
        lab = labels[(gt == g) & (labels >= 0)]
        v, c = np.unique(lab, return_counts=True)
        major.append(v[c.argmax()])
        assert np.mean(gt[labels == v[c.argmax()]] == g) >= 0.95  # contact rows may join the plane
    assert len(set(major)) == 3


def test_plane_cluster_is_deterministic_for_a_seed(boxes) -> None:
    pts, cols, _ = boxes
    a = PlaneClusterSegmenter(rng=np.random.default_rng(5)).segment(pts, cols)
    b = PlaneClusterSegmenter(rng=np.random.default_rng(5)).segment(pts, cols)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("make", _factories())
@pytest.mark.parametrize("n", [0, 1, 3])
def test_tiny_and_empty(make, n: int) -> None:
    pts = np.random.default_rng(n).normal(size=(n, 3))
    labels = make().segment(pts, np.zeros((n, 3), np.uint8))
    assert labels.shape == (n,)


@pytest.mark.parametrize("make", _factories())
def test_nan_inputs(boxes, make) -> None:
    pts, cols, _ = boxes
    p = pts.copy()
    p[::5] = np.nan
    labels = make().segment(p, cols)
    assert np.all(labels[::5] == -1)
    assert np.all(make().segment(np.full((10, 3), np.nan), np.zeros((10, 3), np.uint8)) == -1)


@pytest.mark.parametrize("make", _factories())
def test_bad_arguments(make) -> None:
    with pytest.raises(ValueError, match="points"):
        make().segment(np.zeros((3, 4)), np.zeros((3, 3), np.uint8))
    with pytest.raises(ValueError, match="colors"):
        make().segment(np.zeros((3, 3)), np.zeros((3,), np.uint8))


@pytest.mark.parametrize("cls,kw,name", [
    (PlaneClusterSegmenter, dict(voxel_size=0), "voxel_size"),
    (PlaneClusterSegmenter, dict(max_planes=-1), "max_planes"),
    (PlaneClusterSegmenter, dict(min_plane_fraction=0), "min_plane_fraction"),
    (RegionGrowingSegmenter, dict(k_neighbours=2), "k_neighbours"),
    (RegionGrowingSegmenter, dict(smoothness_threshold_deg=95), "smoothness_threshold_deg"),
    (RegionGrowingSegmenter, dict(curvature_threshold=-1), "curvature_threshold"),
])
def test_parameter_validation(cls, kw, name) -> None:
    with pytest.raises(ValueError, match=name):
        cls(**kw)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 200), st.integers(0, 2**31 - 1))
def test_random_clouds(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1, 1, size=(n, 3))
    cols = rng.integers(0, 256, size=(n, 3)).astype(np.uint8)
    for seg in (PlaneClusterSegmenter(rng=np.random.default_rng(seed)), RegionGrowingSegmenter()):
        labels = seg.segment(pts, cols)
        assert labels.shape == (n,) and labels.min(initial=-1) >= -1
