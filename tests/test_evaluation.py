"""Tests of perception.evaluation: thesis Hausdorff score, OSD metrics, re-identification scores."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.spatial.distance import cdist

from perception.evaluation import hausdorff_score, reid_precision_recall, segmentation_metrics

GT = np.array([0, 0, 0, 0, 1, 1, 1, -1, 2, 2])
SEG = np.array([5, 5, 5, 6, 6, 6, 6, 5, -1, 7])


def _brute_hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    d = cdist(a, b)
    return max(d.min(axis=1).max(), d.min(axis=0).max())


def _vi_reference(gt: np.ndarray, seg: np.ndarray) -> float:
    """VI from the dense joint distribution (natural log), H(G|S) + H(S|G)."""
    _, gi = np.unique(gt, return_inverse=True)
    _, si = np.unique(seg, return_inverse=True)
    joint = np.zeros((gi.max() + 1, si.max() + 1))
    np.add.at(joint, (gi, si), 1.0)
    joint /= joint.sum()
    pg, ps = joint.sum(axis=1), joint.sum(axis=0)
    nz = joint > 0
    h_g_s = -np.sum(joint[nz] * np.log(joint[nz] / ps[np.nonzero(nz)[1]]))
    h_s_g = -np.sum(joint[nz] * np.log(joint[nz] / pg[np.nonzero(nz)[0]]))
    return float(h_g_s + h_s_g)


def test_osd_metrics_by_hand():
    m = segmentation_metrics(GT, SEG)
    # domain: 9 labelled points; segments 5 = {0,1,2}, 6 = {3,4,5,6}, 7 = {9}; point 8 unsegmented
    assert m.matches == {0: 5, 1: 6, 2: 7}
    assert m.precision == pytest.approx((3 * 4 / 3 + 3 * 3 / 4 + 1 * 2 / 1) / 9)
    assert m.recall == pytest.approx(7 / 9)
    assert m.fscore == pytest.approx(2 * m.precision * m.recall / (m.precision + m.recall))
    assert m.wov == pytest.approx((4 * 3 / 4 + 3 * 3 / 4 + 2 * 1 / 2) / 9)
    singles = np.where(SEG[GT >= 0] >= 0, SEG[GT >= 0], 100 + np.arange(9))
    assert m.voi == pytest.approx(_vi_reference(GT[GT >= 0], singles))
    assert m.n_points == 9


def test_perfect_and_worst_segmentations():
    rng = np.random.default_rng(0)
    gt = rng.integers(0, 6, 500)
    perfect = segmentation_metrics(gt, gt * 3 + 7)  # relabelled: still perfect
    assert (perfect.precision, perfect.recall, perfect.fscore, perfect.wov, perfect.voi) == (1, 1, 1, 1, 0)
    none = segmentation_metrics(gt, np.full(500, -1))
    assert (none.precision, none.recall, none.fscore, none.wov) == (0, 0, 0, 0)
    merged = segmentation_metrics(gt, np.zeros(500, np.int64))
    assert merged.recall < 0.5 and merged.voi == pytest.approx(_vi_reference(gt, np.zeros(500)))


def test_greedy_matching_largest_first_and_wov_variants():
    gt = np.array([0] * 6 + [1] * 4)
    seg = np.array([9] * 4 + [8] * 2 + [9] * 4)  # segment 9 overlaps both; the larger object takes it
    m = segmentation_metrics(gt, seg)
    assert m.matches == {0: 9, 1: -1}
    assert m.recall == pytest.approx(4 / 10)
    assert m.wov_matched == pytest.approx(6 * (4 / 10) / 10)  # IoU(object 0, segment 9) = 4 / 10
    assert m.wov == pytest.approx((6 * 4 / 10 + 4 * 4 / 8) / 10)  # best IoU for each object, no exclusivity


def test_unlabelled_points_are_ignored():
    rng = np.random.default_rng(1)
    gt = rng.integers(0, 4, 200)
    seg = rng.integers(0, 5, 200)
    extra_gt = np.r_[gt, np.full(50, -1)]
    extra_seg = np.r_[seg, rng.integers(-1, 9, 50)]
    assert segmentation_metrics(extra_gt, extra_seg) == segmentation_metrics(gt, seg)
    pts = rng.normal(size=(250, 3))
    a = hausdorff_score(pts, extra_gt, extra_seg)
    b = hausdorff_score(pts[:200], gt, seg)
    assert a.score == b.score and np.array_equal(a.seg_labels, b.seg_labels)


def test_hausdorff_score_against_brute_force():
    rng = np.random.default_rng(2)
    pts = rng.uniform(0, 3, (400, 3))
    gt = (pts[:, 0] // 1).astype(np.int64)  # three slabs
    seg = (pts[:, 0] // 0.7).astype(np.int64)
    seg[rng.random(400) < 0.05] = -1
    r = hausdorff_score(pts, gt, seg)
    for g, s, h, ov in zip(r.gt_labels, r.seg_labels, r.hausdorff, r.overlap, strict=True):
        region = pts[gt == g]
        dists = {t: _brute_hausdorff(region, pts[seg == t]) for t in np.unique(seg[seg >= 0])}
        best = min(dists.values())
        assert h == pytest.approx(best)
        assert s == min(t for t, d in dists.items() if d == best)
        assert ov == np.count_nonzero((gt == g) & (seg == s))
    assert r.score == r.overlap.sum()
    same = hausdorff_score(pts, gt, gt)
    assert same.score == 400 and np.all(same.hausdorff == 0)


def test_hausdorff_score_edge_cases():
    pts = np.array([[0, 0, 0], [1, 0, 0], [np.nan, 0, 0], [5, 5, 5.0]])
    r = hausdorff_score(pts, np.array([0, 0, 0, 1]), np.full(4, -1))
    np.testing.assert_array_equal(r.seg_labels, [-1, -1])
    assert r.score == 0 and np.all(np.isinf(r.hausdorff))
    r = hausdorff_score(pts, np.array([0, 0, 1, 1]), np.array([3, 3, 4, 4]))  # NaN point left out
    assert r.score == 3 and np.all(np.isfinite(r.hausdorff))
    empty = hausdorff_score(np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64))
    assert empty.score == 0 and empty.gt_labels.size == 0
    with pytest.raises(ValueError, match="points"):
        hausdorff_score(np.zeros((3, 2)), np.zeros(3, np.int64), np.zeros(3, np.int64))
    with pytest.raises(ValueError, match="seg_labels"):
        hausdorff_score(np.zeros((3, 3)), np.zeros(3, np.int64), np.zeros(2, np.int64))


def test_reid_precision_recall():
    matched, query_gt, stored_gt = np.array([0, 1, -1, 2, 0]), np.array([3, 4, 5, -1, 9]), np.array([3, 5, 4])
    r = reid_precision_recall(matched, query_gt, stored_gt)
    # query 0 right, 1 wrong, 2 missed (5 is stored), 3 unlabelled, 4 wrong (9 absent)
    assert (r.correct, r.matches_made, r.reidentifiable) == (1, 3, 3)
    assert r.precision == pytest.approx(1 / 3) and r.recall == pytest.approx(1 / 3)
    z = reid_precision_recall(np.full(3, -1), np.array([1, 2, 3]), np.array([7]))
    assert (z.precision, z.recall) == (0.0, 0.0)  # 0 / 0 is defined as 0
    e = reid_precision_recall(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))
    assert (e.precision, e.recall, e.matches_made) == (0.0, 0.0, 0)
    # matches to unlabelled stored segments are made but never correct
    u = reid_precision_recall(np.array([0]), np.array([2]), np.array([-1]))
    assert (u.precision, u.matches_made, u.reidentifiable) == (0.0, 1, 0)


@pytest.mark.parametrize(
    ("args", "word"),
    [
        ((np.array([0, 5]), np.array([1, 2]), np.array([1, 2])), "matched"),
        ((np.array([0]), np.array([1, 2]), np.array([1, 2])), "matched"),
        ((np.array([0.5]), np.array([1]), np.array([1])), "matched"),
        ((np.array([0]), np.array([-3]), np.array([1])), "query_gt"),
        ((np.array([0]), np.array([1]), np.array([[1]])), "stored_gt"),
    ],
)
def test_reid_validation(args, word):
    with pytest.raises(ValueError, match=word):
        reid_precision_recall(*args)


def test_segmentation_validation_and_empty():
    with pytest.raises(ValueError, match="gt_labels"):
        segmentation_metrics(np.zeros(3), np.zeros(3, np.int64))
    with pytest.raises(ValueError, match="seg_labels"):
        segmentation_metrics(np.zeros(3, np.int64), np.zeros(4, np.int64))
    e = segmentation_metrics(np.full(4, -1), np.arange(4))
    assert (e.precision, e.recall, e.fscore, e.wov, e.voi, e.n_points) == (0, 0, 0, 0, 0, 0)


labels = hnp.arrays(np.int64, st.integers(0, 60), elements=st.integers(-1, 5))


@settings(max_examples=80, deadline=None)
@given(gt=labels, data=st.data())
def test_property_metrics_defined_and_bounded(gt, data):
    seg = data.draw(hnp.arrays(np.int64, gt.size, elements=st.integers(-1, 6)))
    m = segmentation_metrics(gt, seg)
    values = (m.precision, m.recall, m.fscore, m.wov, m.wov_matched, m.voi)
    assert all(math.isfinite(v) for v in values)
    assert all(0.0 <= v <= 1.0 + 1e-12 for v in values[:5])
    assert m.wov_matched <= m.wov + 1e-12 and m.voi >= 0.0
    dom = gt >= 0
    if dom.any():
        singles = np.where(seg[dom] >= 0, seg[dom], 1000 + np.arange(dom.sum()))
        assert m.voi == pytest.approx(_vi_reference(gt[dom], singles), abs=1e-9)
    pts = data.draw(hnp.arrays(np.float64, (gt.size, 3), elements=st.floats(-5, 5) | st.just(np.nan)))
    h = hausdorff_score(pts, gt, seg)
    assert 0 <= h.score <= int(np.count_nonzero(dom)) and not np.any(np.isnan(h.hausdorff))
    q = data.draw(hnp.arrays(np.int64, gt.size, elements=st.integers(-1, max(gt.size - 1, -1))))
    r = reid_precision_recall(q, gt, seg)
    assert 0.0 <= r.precision <= 1.0 and 0.0 <= r.recall <= 1.0 and r.correct <= r.matches_made
